#include "superpose/mesh/parallel.hpp"

#include "superpose/mesh/errors.hpp"

#include <algorithm>
#include <cstdlib>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace superpose {

int resolve_threads(int requested) {
  if (requested > 0) return requested;
  if (const char* env = std::getenv("SUPERPOSE_THREADS")) {
    const int t = std::atoi(env);
    if (t > 0) return t;
  }
  const unsigned hw = std::thread::hardware_concurrency();
  return hw > 0 ? static_cast<int>(hw) : 1;
}

void parallel_for(int n, int threads, const std::function<void(int)>& fn) {
  if (n <= 0) return;
  const int t = std::min(resolve_threads(threads), n);
  if (t <= 1) {
    for (int i = 0; i < n; ++i) fn(i);
    return;
  }
  const int chunk = std::max(1, n / (t * 8));
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&] {
    for (;;) {
      const int b = next.fetch_add(chunk);
      if (b >= n) return;
      {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (error) return;
      }
      const int e = std::min(n, b + chunk);
      try {
        for (int i = b; i < e; ++i) fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(t - 1));
  for (int i = 0; i < t - 1; ++i) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

int ThreadShare::now() const { return std::max(1, threads_ / std::max(1, unfinished_.load())); }

void parallel_shared(int n, int threads, const std::function<void(int, const ThreadShare&)>& task) {
  ThreadShare share(threads, std::max(n, 0));
  parallel_for(n, threads, [&](int i) {
    task(i, share);
    share.finished();
  });
}

std::atomic<bool>& interrupt_flag() {
  static std::atomic<bool> flag{false};
  return flag;
}

void check_interrupt() {
  if (interrupt_flag().load()) throw InterruptedError("interrupted");
}

}  // namespace superpose
