#include "superpose/mesh/parallel.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

using namespace superpose;

TEST(Parallel, EveryIndexRunsOnceAndTheFirstErrorIsRethrown) {
  std::vector<std::atomic<int>> runs(1000);
  parallel_for(1000, 3, [&](int i) { runs[static_cast<size_t>(i)].fetch_add(1); });
  for (const auto& r : runs) EXPECT_EQ(r.load(), 1);
  EXPECT_THROW(parallel_for(100, 2, [](int i) { if (i == 37) throw std::runtime_error("task 37"); }), std::runtime_error);
}

TEST(Parallel, AShareDividesThePoolAmongTheUnfinishedTasks) {
  ThreadShare share(4, 3);
  EXPECT_EQ(share.now(), 1);  // three tasks on four threads: one each, none oversubscribed
  share.finished();
  EXPECT_EQ(share.now(), 2);
  share.finished();
  EXPECT_EQ(share.now(), 4);  // the last one alone takes every thread
  ThreadShare many(2, 20);
  EXPECT_EQ(many.now(), 1);
}

TEST(Parallel, TheLastTaskTakesOverTheThreadsTheFinishedOnesLeave) {
  // Task 0 waits for the other four to return, then must see both threads; each of the others,
  // running while task 0 is unfinished beside it, must see one.
  std::atomic<int> returned{0};
  std::atomic<int> others_share_max{0};
  int last_share = 0;
  parallel_shared(5, 2, [&](int i, const ThreadShare& share) {
    if (i != 0) {
      int seen = share.now();
      int prev = others_share_max.load();
      while (seen > prev && !others_share_max.compare_exchange_weak(prev, seen)) {
      }
      returned.fetch_add(1);
      return;
    }
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < give_up && (returned.load() < 4 || share.now() < 2)) std::this_thread::yield();
    last_share = share.now();
  });
  EXPECT_EQ(returned.load(), 4);
  EXPECT_EQ(others_share_max.load(), 1);
  EXPECT_EQ(last_share, 2);
}
