// A union of many spheres (the CSG pack primitive) with a uniform grid for its nearest sphere.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "base/common.hpp"

namespace bcc {

// Where the segment a + t d, t in [0, 1], leaves the sphere of centre c and radius r, for a inside
// it: the larger root of |a + t d - c|^2 = r^2, in the form without cancellation. NaN when there
// is none in [0, 1] (a not inside after all, or the exit beyond b).
double sphere_exit(const Vec3& a, const Vec3& d, const Vec3& c, double r);

// A union of many spheres with a uniform grid. Each cell keeps the spheres that can be the
// nearest for some point of the cell (those within the cell's upper bound U of the distance), so
// a query is one short list, exact. Cells whose list would be long (sparse packs) and points
// outside the grid use a ring search instead: the cell of the point and rings of cells around it
// until no unvisited sphere can be nearer than the best one found.
class SpherePack {
 public:
  // centers: n by 3, radii: n (> 0); the grid is built on up to `threads` threads (0: all).
  SpherePack(const double* centers, const double* radii, std::size_t n, int threads = 0);
  // Signed distance to the union: exact when the nearest sphere is within a few rings of cells,
  // else (far outside) a positive lower bound of it.
  double value(const Vec3& p) const;
  // Indicator::segment_zero for the pack alone: where the segment leaves the sphere nearest to a,
  // when no other sphere holds that point (always, when no two spheres overlap), else
  // segment_root's search.
  double segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const;
  std::size_t size() const { return r_.size(); }
  std::size_t cells() const { return cell_start_.empty() ? 0 : cell_start_.size() - 1; }

 private:
  std::vector<double> c_;   // n by 3
  std::vector<double> r_;   // n
  Vec3 lo_;                 // grid origin
  double h_ = 1;            // cell edge
  int dim_[3] = {1, 1, 1};  // cells per axis
  std::vector<uint32_t> cell_start_;  // CSR: cells()+1 offsets into cell_items_
  std::vector<uint32_t> cell_items_;  // sphere ids per cell
  std::vector<uint32_t> near_start_;  // CSR: candidates per cell; empty list = ring search
  std::vector<uint32_t> near_items_;
  std::vector<float> near_bound_;     // per candidate: lower bound of its distance in the cell (sorted)
  bool overlap_ = true;               // some two spheres overlap (their centres nearer than r + r')
  // value(p), and the sphere it comes from when the cell's candidates give it (~0u when the ring
  // search does)
  double nearest(const Vec3& p, uint32_t& sphere) const;
  double ring_search(const Vec3& p, const int* c) const;
  // the cells [i0, i1] (per axis, clamped to the grid) that sphere i's bounding box meets, for
  // cells of edge h
  void span(std::size_t i, double h, int i0[3], int i1[3]) const;
  void build_candidates(int threads);
  void find_overlap(int threads);
};

}  // namespace bcc
