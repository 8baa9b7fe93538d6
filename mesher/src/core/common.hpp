// Shared vocabulary of the bccmesh core: vectors, boxes, errors, progress.
// The core knows nothing of files, HTTP or Python; it takes arrays and options and returns arrays.
#pragma once
#include <algorithm>
#include <array>
#include <atomic>
#include <cstddef>
#include <cmath>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

namespace bcc {

struct Vec3 {
  double x = 0, y = 0, z = 0;
  Vec3() = default;
  constexpr Vec3(double x_, double y_, double z_) : x(x_), y(y_), z(z_) {}
  double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  double& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline Vec3 operator*(Vec3 a, double s) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }

// Axis-aligned domain box in physical units. The box is part of the boundary:
// the meshed region is (object ∩ box).
struct Box {
  Vec3 lo, hi;
  Vec3 extent() const { return hi - lo; }
};

// Patch tags of boundary triangles (DESIGN §2 item 6). Python maps them to names.
enum Patch : int8_t {
  PATCH_INTERFACE = 0,
  PATCH_XMIN = 1, PATCH_XMAX = 2, PATCH_YMIN = 3, PATCH_YMAX = 4, PATCH_ZMIN = 5, PATCH_ZMAX = 6,
};

// Errors the core raises; each maps one-to-one onto a Python exception in mesher.errors.
struct InputError : std::runtime_error {        // the input or options cannot be meshed
  using std::runtime_error::runtime_error;
};
struct LimitError : std::runtime_error {        // a size limit (e.g. max_tets) would be exceeded
  using std::runtime_error::runtime_error;
};
struct Cancelled : std::runtime_error {         // the progress callback asked to stop
  using std::runtime_error::runtime_error;
};

// Progress reporting: stage name and fraction in [0, 1] of that stage. The callback returns
// false to cancel; then the core throws Cancelled. Calls may come often; the receiver throttles.
// Call only from the thread that called into the core.
using ProgressFn = std::function<bool(const char* stage, double fraction)>;

class Progress {
 public:
  Progress() = default;
  explicit Progress(ProgressFn fn) : fn_(std::move(fn)) {}
  void operator()(const char* stage, double fraction) const {
    if (fn_ && !fn_(stage, fraction)) throw Cancelled("canceled");
  }
 private:
  ProgressFn fn_;
};

// Before a function whose loops the vectoriser handles: compiled for AVX2 and for the baseline,
// the one the CPU runs chosen when the module loads (GCC function multiversioning). Neither
// contracts to FMA, so both give the same values.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define BCC_SIMD_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define BCC_SIMD_CLONES
#endif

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

// An allocator whose value-initialisation (vector::resize) leaves plain data uninitialised, for
// arrays that a parallel pass fills completely: the pages are then first touched by the threads
// that fill them, not zeroed beforehand by one.
template <class T>
struct UninitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = UninitAllocator<U>;
  };
  UninitAllocator() = default;
  template <class U>
  UninitAllocator(const UninitAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
template <class T>
using FillVector = std::vector<T, UninitAllocator<T>>;

// Gives the whole pages of v's capacity beyond its size back to the system, without the copy (and
// the second resident array) of shrink_to_fit: they read as zeros if the vector grows into them.
void release_pages(void* begin, void* end);
template <class T, class A>
void release_tail(std::vector<T, A>& v) {
  static_assert(std::is_trivially_copyable<T>::value, "release_tail: plain data only");
  release_pages(v.data() + v.size(), v.data() + v.capacity());
}

}  // namespace bcc
