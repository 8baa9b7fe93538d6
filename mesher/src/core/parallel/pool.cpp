#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"

#include <pthread.h>
#if defined(__unix__)
#include <sys/mman.h>
#include <unistd.h>
#endif

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace bcc {

void release_pages(void* begin, void* end) {
#if defined(__unix__)
  static const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
  const uintptr_t b = (uintptr_t(begin) + page - 1) & ~(page - 1), e = uintptr_t(end) & ~(page - 1);
  // MADV_DONTNEED on private anonymous memory: the pages are dropped, and read as zeros after
  if (e > b) madvise(reinterpret_cast<void*>(b), e - b, MADV_DONTNEED);
#else
  (void)begin;
  (void)end;
#endif
}

int thread_count(int requested) {
  if (requested > 0) return requested;
  // read once: glibc counts the CPUs by reading /sys on every call (about 6 µs), and a parallel
  // loop asks for every small batch an indicator evaluates
  static const int all = int(std::max(1u, std::thread::hardware_concurrency()));
  return all;
}

namespace {

// Whether this thread is running a task of run_tasks (the caller's share included).
thread_local bool in_task = false;

// The tasks of one run_tasks call, claimed through an atomic counter by the caller and by the
// pool threads that wake up for it; the first exception is kept.
struct Batch {
  const std::function<void(int)>* task = nullptr;
  int n = 0;
  std::atomic<int> next{0};
  std::mutex error_mutex;
  std::exception_ptr error;

  void work() {
    const bool outer = in_task;
    in_task = true;
    for (int k; (k = next.fetch_add(1)) < n;) {
      try {
        (*task)(k);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    }
    in_task = outer;
  }
};

class Pool {
 public:
  std::mutex busy;  // held by the call that uses the pool

  // Runs the batch on the caller and up to b.n - 1 pool threads; the caller holds `busy`.
  void run(Batch& b) {
    {
      std::unique_lock<std::mutex> lock(m_);
      while (int(threads_.size()) < b.n - 1) threads_.emplace_back([this] { loop(); });
      batch_ = &b;
      wanted_ = b.n - 1;
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    b.work();
    // every thread that joined the batch has left it before the batch goes out of scope
    spin_until([&] { return in_flight_.load(std::memory_order_acquire) == 0; });
    std::unique_lock<std::mutex> lock(m_);
    done_.wait(lock, [&] { return in_flight_.load(std::memory_order_relaxed) == 0; });
    batch_ = nullptr;
    wanted_ = 0;
  }

 private:
  // Waiting spins for up to kSpin before it sleeps on a condition variable, as OpenMP runtimes
  // do: a mesh of 30 k tets runs about a hundred parallel loops with serial work between them,
  // and waking a sleeping thread takes tens of microseconds each time (about 45 µs measured
  // here), often longer than the helper's share of the loop. 0.3 ms gains as much as 1 ms on
  // that mesh and wastes less of a core shared with other work during long serial stretches.
  static constexpr std::chrono::microseconds kSpin{300};
  template <class Pred>
  static void spin_until(Pred&& done) {
    const auto until = std::chrono::steady_clock::now() + kSpin;
    for (unsigned k = 1; !done(); ++k) {
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#elif defined(__aarch64__)
      __asm__ __volatile__("yield");
#endif
      if (k % 64 == 0 && std::chrono::steady_clock::now() > until) return;
    }
  }

  std::mutex m_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;  // never joined: the pool lives as long as the process
  Batch* batch_ = nullptr;
  int wanted_ = 0;      // pool threads the batch can still use
  std::atomic<int> in_flight_{0};  // pool threads working on the batch
  std::atomic<unsigned long long> generation_{0};  // batches started; written under m_

  void loop() {
    unsigned long long seen = 0;
    for (;;) {
      spin_until([&] { return generation_.load(std::memory_order_acquire) != seen; });
      std::unique_lock<std::mutex> lock(m_);
      wake_.wait(lock, [&] { return generation_.load(std::memory_order_relaxed) != seen; });
      seen = generation_.load(std::memory_order_relaxed);
      if (!batch_ || wanted_ == 0) continue;  // that batch is over, or has all the threads it can use
      --wanted_;
      in_flight_.fetch_add(1, std::memory_order_relaxed);
      Batch* b = batch_;
      lock.unlock();
      b->work();
      lock.lock();
      if (in_flight_.fetch_sub(1, std::memory_order_acq_rel) == 1) done_.notify_all();
    }
  }
};

std::atomic<Pool*> g_pool{nullptr};
std::mutex g_pool_mutex;

// After fork only the forking thread exists in the child: the parent's pool (its threads and
// perhaps a held lock) is left behind, and the child starts a pool of its own when it needs one.
void forget_pool_in_child() { g_pool.store(nullptr); }

Pool& pool() {
  Pool* p = g_pool.load(std::memory_order_acquire);
  if (p) return *p;
  std::lock_guard<std::mutex> lock(g_pool_mutex);
  p = g_pool.load(std::memory_order_relaxed);
  if (!p) {
    static std::once_flag at_fork;
    std::call_once(at_fork, [] { pthread_atfork(nullptr, nullptr, forget_pool_in_child); });
    p = new Pool();  // intentionally never deleted (its threads wait for work until exit)
    g_pool.store(p, std::memory_order_release);
  }
  return *p;
}

}  // namespace

void run_tasks(int n, const std::function<void(int)>& task) {
  if (n <= 0) return;
  // A call from inside a task runs its tasks in order on this thread: the threads are busy with
  // the outer loop already, and threads of its own would only share the same cores.
  if (n == 1 || in_task) {
    for (int k = 0; k < n; ++k) task(k);
    return;
  }
  Batch b;
  b.task = &task;
  b.n = n;
  Pool& p = pool();
  std::unique_lock<std::mutex> own(p.busy, std::try_to_lock);
  if (own.owns_lock()) {
    p.run(b);
  } else {
    std::vector<std::thread> extra;
    extra.reserve(std::size_t(n - 1));
    for (int k = 1; k < n; ++k) extra.emplace_back([&b] { b.work(); });
    b.work();
    for (auto& t : extra) t.join();
  }
  if (b.error) std::rethrow_exception(b.error);
}

}  // namespace bcc
