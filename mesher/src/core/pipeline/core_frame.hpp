// The frame the pipeline meshes in (docs/design.md §6): x = box.lo + unit * x', with unit the
// coarse cell edge a = h_max. In it the box starts at 0, a is 1 and every lattice node has the
// same coordinates whatever the length unit of the input, so that scaling the input scales the
// mesh and nothing else; the tolerances of the stages are then relative to the cell size by
// construction, and those that compare lengths say so in their own terms as well.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "base/common.hpp"
#include "base/options.hpp"
#include "indicator/indicator.hpp"

namespace bcc {

// x on the grid of 2^-20 when within 1e-12 of it (relative, at least 1e-12): the rounding of a
// unit conversion (a few ulps) undone, as mesher.domain.unit_grid does on the Python side.
double unit_grid(double x);

class CoreFrame {
 public:
  CoreFrame(const Box& box, double unit)
      : lo_(box.lo), unit_(unit), physical_box_(box), box_{Vec3(0, 0, 0), scaled(box.extent())} {}
  const Box& box() const { return box_; }           // the box in frame units: [0, extent / unit]
  double unit() const { return unit_; }
  double length(double x) const { return x > 0 ? unit_grid(x / unit_) : x; }  // 0: "default" stays 0
  Vec3 physical(const Vec3& p) const { return lo_ + unit_ * p; }
  MeshOptions options(const MeshOptions& opt) const;  // the length options in frame units
  void to_physical(std::vector<double>& xyz) const;   // n by 3 points, in place; box faces exact
  void to_physical(std::map<std::string, double>& info) const;  // the resolved sizes

 private:
  Vec3 scaled(const Vec3& e) const { return {unit_grid(e.x / unit_), unit_grid(e.y / unit_), unit_grid(e.z / unit_)}; }
  Vec3 lo_;
  double unit_;
  Box physical_box_;
  Box box_;
};

// An indicator seen in frame units: evaluated at the physical point of each frame point.
class FramedIndicator final : public Indicator {
 public:
  FramedIndicator(const Indicator& obj, const CoreFrame& frame) : obj_(obj), f_(frame) {}
  double value(const Vec3& p) const override { return obj_.value(f_.physical(p)); }
  void values(const double* pts, std::size_t n, double* out) const override;
  double segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const override {
    return obj_.segment_zero(f_.physical(a), f_.physical(b), fa, fb);  // t is unit-free
  }
  BoxClass classify_box(const Vec3& lo, const Vec3& hi) const override;
  double voxel_size() const override { return obj_.voxel_size() / f_.unit(); }

 private:
  const Indicator& obj_;
  const CoreFrame& f_;
};

}  // namespace bcc
