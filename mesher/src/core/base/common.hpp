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

// Patch tags of boundary triangles (docs/design.md §2 item 6). Python maps them to names.
enum Patch : int8_t {
  PATCH_INTERFACE = 0,
  PATCH_XMIN = 1, PATCH_XMAX = 2, PATCH_YMIN = 3, PATCH_YMAX = 4, PATCH_ZMIN = 5, PATCH_ZMAX = 6,
};

// Errors the core raises; each maps one-to-one onto a Python exception in mesher.errors.
struct InputError : std::runtime_error {        // the input or options cannot be meshed
  using std::runtime_error::runtime_error;
};
// A size limit would be exceeded. ``limit`` names it as the user meets it (an option such as
// max_tets, or a fixed bound of the core such as max_levels) and ``value`` is its value; both
// travel through the binding to mesher.LimitError, the CLI message and the HTTP problem.
struct LimitError : std::runtime_error {
  LimitError(const std::string& message, std::string limit_name, double limit_value)
      : std::runtime_error(message), limit(std::move(limit_name)), value(limit_value) {}
  std::string limit;
  double value;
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

}  // namespace bcc
