// A minimal deterministic parallel loop and the process-wide interrupt flag.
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

// Set by the apps' signal handler; long loops poll it between units of work.
std::atomic<bool>& interrupt_flag();
// Throws InterruptedError when the flag is set.
void check_interrupt();

}  // namespace superpose
