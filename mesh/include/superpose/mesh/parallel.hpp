// A minimal deterministic parallel loop, its variant for tasks that share the threads, and the
// process-wide interrupt flag.
#pragma once
#include <atomic>
#include <functional>

namespace superpose {

// Number of worker threads to use: `requested` if > 0, else SUPERPOSE_THREADS from the
// environment if set, else the hardware concurrency.
int resolve_threads(int requested);

// Calls fn(i) for i in [0, n) on up to `threads` threads (0: resolve_threads(0)). Work is split in
// contiguous chunks handed out dynamically; each index is processed exactly once, so results written
// to fn's own slot are deterministic. The first exception thrown by fn is rethrown after all
// threads stop.
void parallel_for(int n, int threads, const std::function<void(int)>& fn);

// The threads that tasks run side by side by parallel_shared share, each task reading its share
// when it next splits its own work: the pool divided among the tasks not yet finished. While more
// tasks wait than there are threads each runs on one; the last ones take over the threads the
// finished ones leave idle (a lone task uses them all).
class ThreadShare {
 public:
  ThreadShare(int threads, int tasks) : threads_(resolve_threads(threads)), unfinished_(tasks) {}
  int now() const;
  void finished() { unfinished_.fetch_sub(1); }

 private:
  const int threads_;
  std::atomic<int> unfinished_;
};

// parallel_for over tasks that split their own work: task(i, share) for i in [0, n) on up to
// `threads` threads, each task asking share.now() how many threads its inner loops may use.
void parallel_shared(int n, int threads, const std::function<void(int, const ThreadShare&)>& task);

// Set by the apps' signal handler; long loops poll it between units of work.
std::atomic<bool>& interrupt_flag();
// Throws InterruptedError when the flag is set.
void check_interrupt();

}  // namespace superpose
