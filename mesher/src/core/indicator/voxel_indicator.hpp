// Voxel indicator (docs/design.md §3): a 3-D array indexed [z, y, x] with a spacing (sx, sy, sz) and an
// origin. Voxel (i, j, k) is the cube [origin + (k, j, i) s, origin + (k+1, j+1, i+1) s]; its
// value sits at the cube centre; between centres the value is interpolated trilinearly, and in
// the outer half voxel it is clamped (nearest centre). An inside rule turns the interpolated value
// into the indicator (< 0 inside). The array is not copied: the caller keeps it alive.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "indicator/indicator.hpp"

namespace bcc {

enum class VoxelDtype : int { U8, I8, U16, I16, U32, I32, U64, I64, F32, F64 };

enum class VoxelRuleKind : int {
  Above = 0,     // inside where v >= t        value = t - v (interpolated v)
  Below = 1,     // inside where v <= t        value = v - t (level set: t = 0)
  Interval = 2,  // inside where lo <= v <= hi value = max(lo - v, v - hi)
  Labels = 3,    // inside where the nearest voxel's label is in the set: value -1 / +1
};

struct VoxelRule {
  VoxelRuleKind kind = VoxelRuleKind::Above;
  double threshold = 0.5;
  double lo = 0, hi = 0;
  std::vector<double> labels;  // Labels: the set (exact values)
};

struct VoxelGrid {
  const void* data = nullptr;
  VoxelDtype dtype = VoxelDtype::U8;
  int64_t shape[3] = {0, 0, 0};    // nz, ny, nx
  int64_t strides[3] = {0, 0, 0};  // in elements, for z, y, x
  double spacing[3] = {1, 1, 1};   // sx, sy, sz
  double origin[3] = {0, 0, 0};    // x, y, z of the corner of voxel (0, 0, 0)
};

class VoxelField;  // the dtype-specific sampler (voxel_indicator.cpp)

class VoxelIndicator : public Indicator {
 public:
  // Builds the min/max pyramid for classify_box; throws InputError on NaN in a float array.
  VoxelIndicator(const VoxelGrid& grid, VoxelRule rule, int threads = 0);
  ~VoxelIndicator() override;
  double value(const Vec3& p) const override;
  void values(const double* pts, std::size_t n, double* out) const override;
  // Conservative for the trilinear interpolant (labels: for the voxels the box touches), from a
  // min/max pyramid over 4^3 blocks and coarser levels.
  BoxClass classify_box(const Vec3& lo, const Vec3& hi) const override;
  double voxel_size() const override;
  // Interpolated raw value (before the rule), for tests.
  double sample(const Vec3& p) const;

 private:
  std::unique_ptr<VoxelField> f_;
  int threads_ = 0;
};

}  // namespace bcc
