// The core's thread pool and its two parallel loops. Every parallel pass of the core is built on
// run_tasks, so that a mesh costs no thread start-ups.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <functional>

namespace bcc {

// Number of worker threads to use: 0 means all hardware threads.
int thread_count(int requested);

// Runs task(k) for k = 0 .. n-1 at the same time, task 0 on the calling thread and the others on
// the threads of a pool kept for the life of the process (started on first use, started again
// in a child after fork), and returns when all have returned; the first exception a task throws
// is rethrown here. The core's parallel loops are built on it, so that a mesh costs no thread
// start-ups; a pool thread waits for the next call spinning for up to 0.3 ms before it sleeps,
// and so does the caller for the pool threads to finish. No task may wait for another: a call
// from inside a task runs its tasks one after the other on the calling thread, and a call made
// while the pool is busy with another thread's call (a second mesh at the same time) runs its
// tasks on threads of its own.
void run_tasks(int n, const std::function<void(int)>& task);

// The core's two parallel loops over [0, n), on up to thread_count(threads) tasks of run_tasks,
// run inline on the calling thread when one task would do.
//
// parallel_for: fn(begin, end) on contiguous chunks, one per task, of at least `grain` items; for
// independent items of even cost.
template <class Fn>
void parallel_for(std::size_t n, int threads, Fn&& fn, std::size_t grain = 2048) {
  const std::size_t nt = std::min<std::size_t>(std::size_t(thread_count(threads)),
                                               (n + grain - 1) / std::max<std::size_t>(grain, 1));
  if (nt <= 1) {
    if (n) fn(std::size_t(0), n);
    return;
  }
  run_tasks(int(nt), [&](int k) { fn(n * std::size_t(k) / nt, n * std::size_t(k + 1) / nt); });
}

// dynamic_for: fn(begin, end, task) on chunks of `chunk` items handed out to the tasks as they
// become free (task in [0, tasks), for per-task scratch; inline: one call over all of [0, n)
// with task 0); for items of uneven cost. After a task throws, the others stop at their next
// chunk.
template <class Fn>
void dynamic_for(std::size_t n, int threads, std::size_t chunk, Fn&& fn) {
  if (n == 0) return;
  chunk = std::max<std::size_t>(chunk, 1);
  const int nt = int(std::min<std::size_t>(std::size_t(thread_count(threads)), (n + chunk - 1) / chunk));
  if (nt <= 1) {
    fn(std::size_t(0), n, 0);
    return;
  }
  std::atomic<std::size_t> next{0};
  run_tasks(nt, [&](int t) {
    try {
      for (;;) {
        const std::size_t b = next.fetch_add(chunk);
        if (b >= n) break;
        fn(b, std::min(n, b + chunk), t);
      }
    } catch (...) {
      next.store(n);
      throw;
    }
  });
}

}  // namespace bcc
