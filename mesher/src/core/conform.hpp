// Boundary conformity (paper §3.3): pass 1 shifts nodes onto the boundary, pass 2 splits the
// tetrahedra still crossing it (Fig. 7; our table of its cases in DESIGN §2 item 4).
//
// The boundary of the meshed region is (object surface) ∪ (box faces): the template is clipped
// by the six box planes first (exact analytic crossing points), then by the object's indicator
// (crossing points by bisection, never a derivative). Each clip runs both passes.
#pragma once
#include <algorithm>
#include <cstdint>
#include <vector>

#include "common.hpp"
#include "indicator.hpp"
#include "mesh.hpp"
#include "options.hpp"

namespace bcc {

// Node constraint bits used by conform and smooth: bits 0..5 = the node lies exactly on box face
// f (0 xmin, 1 xmax, 2 ymin, 3 ymax, 4 zmin, 5 zmax, as TemplateMesh.node_box), bit 6 = on the
// object surface (NIO for the indicator).
constexpr uint8_t NODE_BOX_BITS = 0x3F;
constexpr uint8_t NODE_SURFACE = 0x40;

// Tolerance of the root finding on the indicator along a segment: 2^-BISECTION_STEPS of the
// segment, the precision of that many halvings.
constexpr int BISECTION_STEPS = 20;

// The zero of f on [0, 1] given f(0) = f0 < 0 < f(1) = f1, by regula falsi with the Illinois
// modification until the bracket is narrower than 2^-BISECTION_STEPS: the parameter of the last
// point evaluated (within the bracket, so within the tolerance of the zero), or of a point where f
// is 0. After two steps in a row that do not halve the bracket a halving follows, so the bracket
// shrinks at least as fast as every third halving. Along a segment the indicators are smooth or
// piecewise polynomial (a voxel indicator is piecewise cubic), where this needs fewer
// evaluations than the halvings (the smoothing's re-projections on Berea 64³: less than half).
// The crossing points of the clips keep their fixed halvings (Clipper::crossing); falsi_root
// would take 12.5 evaluations per crossing edge instead of 20 on the 10 000-sphere pack, for
// other meshes.
template <class F>
double falsi_root(F&& f, double f0, double f1) {
  constexpr double TOL = 1.0 / double(1 << BISECTION_STEPS);
  double lo = 0, hi = 1, flo = f0, fhi = f1, t = 0.5;
  int side = 0, slow = 0;
  for (int k = 0; k < 4 * BISECTION_STEPS && hi - lo > TOL; ++k) {
    const double w = hi - lo;
    t = lo - flo * w / (fhi - flo);
    if (slow >= 2 || !(t > lo && t < hi)) t = 0.5 * (lo + hi);
    const double v = f(t);
    if (v < 0) {
      lo = t;
      flo = v;
      if (side < 0) fhi *= 0.5;
      side = -1;
    } else if (v > 0) {
      hi = t;
      fhi = v;
      if (side > 0) flo *= 0.5;
      side = 1;
    } else {
      break;
    }
    slow = hi - lo > 0.5 * w ? slow + 1 : 0;
  }
  return t;
}

// The final, boundary-conforming mesh of (object ∩ box) for opt.material: points (compacted,
// only used nodes), positively oriented tets, region per tet (0 inside, 1 outside), boundary
// triangles with patch tags, outward for their region (the interface of material both appears
// once, face_region 0). info: counters (nodes_shifted, nodes_forced, tets_split, steiner_points,
// centre_points, crossing_edges). Consumes the template.
TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress);

// Runs fn(begin, end) over [0, n) split into contiguous chunks on `threads` threads (run_tasks)
// (inline below a grain size). Used by conform and smooth for independent per-item work.
template <class Fn>
void parallel_for(std::size_t n, int threads, Fn&& fn, std::size_t grain = 2048) {
  const std::size_t nt = std::min<std::size_t>(std::max(1, threads), (n + grain - 1) / std::max<std::size_t>(grain, 1));
  if (nt <= 1) {
    if (n) fn(std::size_t(0), n);
    return;
  }
  run_tasks(int(nt), [&](int k) { fn(n * std::size_t(k) / nt, n * std::size_t(k + 1) / nt); });
}

}  // namespace bcc
