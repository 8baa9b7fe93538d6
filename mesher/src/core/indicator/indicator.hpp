// The indicator function (paper §1): every input formalism converts into it.
// Convention: value(p) < 0 inside the object, > 0 outside, == 0 exactly on the surface.
// Only the sign is ever used by the mesher (bisection, IN/OUT flags); no derivatives of it.
#pragma once
#include <cstddef>

#include "base/common.hpp"

namespace bcc {

// What an indicator knows about an axis-aligned box without sampling it: used by the
// refinement to find surface features smaller than the tets (a pore between lattice nodes).
enum class BoxClass : int {
  Unknown = 0,  // no information: callers rely on the signs sampled at nodes
  Inside = 1,   // the whole box is inside (value < 0 everywhere in it)
  Outside = 2,  // the whole box is outside (value > 0 everywhere in it)
  Mixed = 3,    // the surface may cross the box (conservative: never wrong about crossing)
};

class Indicator {
 public:
  virtual ~Indicator() = default;
  // Thread-safe: may be called concurrently from several threads.
  virtual double value(const Vec3& p) const = 0;
  // Batched evaluation: pts is n by 3 (x, y, z), out is n. Default loops over value().
  virtual void values(const double* pts, std::size_t n, double* out) const;
  // A zero on the segment a + t (b - a), given value(a) < 0 < value(b) (fa and fb: those values,
  // or -1 and 1 when only their signs are known): its parameter t in [0, 1], within
  // 2^-BISECTION_STEPS of the segment of a zero. The default searches with segment_root (root.hpp);
  // an indicator that knows its zero in closed form returns that.
  virtual double segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const;
  // Conservative classification of the box [lo, hi]; the default knows nothing.
  virtual BoxClass classify_box(const Vec3& lo, const Vec3& hi) const { return BoxClass::Unknown; }
  // Natural sampling size of the input (voxel size for scans), 0 when it has none (CSG).
  virtual double voxel_size() const { return 0.0; }
};

}  // namespace bcc
