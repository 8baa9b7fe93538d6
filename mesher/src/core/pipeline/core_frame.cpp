#include "pipeline/core_frame.hpp"

#include <algorithm>
#include <cmath>

namespace bcc {

double unit_grid(double x) {
  constexpr double kGrid = double(1 << 20);
  const double r = std::nearbyint(x * kGrid) / kGrid;
  return std::fabs(r - x) <= 1e-12 * std::max(std::fabs(x), 1.0) ? r : x;
}

// (the length options: the rows of mesher/option_table.py marked length)
MeshOptions CoreFrame::options(const MeshOptions& opt) const {
  MeshOptions o = opt;
  o.h_max = length(opt.h_max);
  o.h_min = length(opt.h_min);
  o.h_surface = length(opt.h_surface);
  o.roughness_voxel = length(opt.roughness_voxel);
  return o;
}

void CoreFrame::to_physical(std::vector<double>& xyz) const {
  // a node on a box face (the stages put it there exactly) goes exactly onto the physical face:
  // lo + unit * extent' may round past it
  for (std::size_t i = 0; i + 2 < xyz.size(); i += 3)
    for (int a = 0; a < 3; ++a) {
      const double x = xyz[i + a];
      xyz[i + a] = x == box_.lo[a] ? physical_box_.lo[a] : x == box_.hi[a] ? physical_box_.hi[a] : lo_[a] + unit_ * x;
    }
}

void CoreFrame::to_physical(std::map<std::string, double>& info) const {
  for (const char* k : {"h_max", "h_min", "h_surface", "roughness_voxel"}) {
    auto it = info.find(k);
    if (it != info.end()) it->second *= unit_;
  }
}

void FramedIndicator::values(const double* pts, std::size_t n, double* out) const {
  constexpr std::size_t kChunk = 256;
  double buf[3 * kChunk];
  for (std::size_t i0 = 0; i0 < n; i0 += kChunk) {
    const std::size_t m = std::min(kChunk, n - i0);
    for (std::size_t i = 0; i < m; ++i) {
      const Vec3 p = f_.physical(Vec3(pts[3 * (i0 + i)], pts[3 * (i0 + i) + 1], pts[3 * (i0 + i) + 2]));
      buf[3 * i] = p.x;
      buf[3 * i + 1] = p.y;
      buf[3 * i + 2] = p.z;
    }
    obj_.values(buf, m, out + i0);
  }
}

BoxClass FramedIndicator::classify_box(const Vec3& lo, const Vec3& hi) const {
  // physical() is monotone on every axis (rounded products and sums are), so every frame point
  // of [lo, hi] the stages evaluate maps into the image of the corners: the answer stays
  // conservative without widening the box
  return obj_.classify_box(f_.physical(lo), f_.physical(hi));
}

}  // namespace bcc
