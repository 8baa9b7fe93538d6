// Boundary conformity (paper §3.3): pass 1 shifts nodes onto the boundary, pass 2 splits the
// tetrahedra still crossing it (Fig. 7; our table of its cases in DESIGN §2 item 4).
//
// The boundary of the meshed region is (object surface) ∪ (box faces): the template is clipped
// by the six box planes first (exact analytic crossing points), then by the object's indicator
// (crossing points by bisection, never a derivative). Each clip runs both passes. A mesh of one
// material that stays clear of the box (every tet with a node on or beyond a box plane lies
// wholly in the other material, by Indicator::classify_box) has no box faces: those tets are
// dropped instead of clipped (info box_clear = 1): the same mesh, except that a node shift next
// to such a tet no longer weighs the quality of its pieces, which the selection drops anyway.
#pragma once
#include <algorithm>
#include <cmath>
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

// A zero of f on [0, 1] given f(0) = f0 < 0 < f(1) = f1: the midpoint of a bracket [lo, hi],
// f(lo) < 0 < f(hi), narrower than 2^-BISECTION_STEPS (so within half that of a zero, as after
// BISECTION_STEPS halvings), or a point where f is 0. When only the signs of f0 and f1 are known,
// -1 and 1 do. The points tried:
// - regula falsi with the Anderson-Bjorck modification (when the zero stays on one side of two
//   points in a row, the value kept at the far end is scaled down by 1 - f(new) / f(old), or
//   halved), which converges superlinearly on smooth and piecewise polynomial functions (a voxel
//   indicator is piecewise cubic along a segment, a sphere's distance smooth);
// - kept at least a half tolerance inside the bracket (the tolerance step of Dekker and Brent):
//   once the points close in on the zero from one side, the next lands just past it and closes
//   the bracket, instead of the far end staying where it is;
// - a halving after two steps in a row that neither halved the bracket nor reduced |f| to a
//   quarter (a step function, a kink), and only halvings after 2 BISECTION_STEPS points, so that
//   it never takes more than 3 BISECTION_STEPS evaluations.
// On crossing edges of spheres, cubics and steep sigmoids: 5 to 7 evaluations instead of 20.
template <class F>
double segment_root(F&& f, double f0, double f1) {
  constexpr double TOL = 1.0 / double(1 << BISECTION_STEPS);
  double lo = 0, hi = 1, flo = f0, fhi = f1, last = std::max(-f0, f1);
  int side = 0, slow = 0;
  for (int k = 0; hi - lo > TOL; ++k) {
    const double w = hi - lo;
    double t = lo - flo * w / (fhi - flo);
    if (slow >= 2 || k >= 2 * BISECTION_STEPS || !(t > lo && t < hi)) t = 0.5 * (lo + hi);
    t = std::min(std::max(t, lo + 0.5 * TOL), hi - 0.5 * TOL);
    const double v = f(t);
    if (v < 0) {
      if (side < 0) {
        const double m = 1 - v / flo;
        fhi *= m > 0 ? m : 0.5;
      }
      lo = t;
      flo = v;
      side = -1;
    } else if (v > 0) {
      if (side > 0) {
        const double m = 1 - v / fhi;
        flo *= m > 0 ? m : 0.5;
      }
      hi = t;
      fhi = v;
      side = 1;
    } else {
      return t;
    }
    const double av = std::fabs(v);
    slow = hi - lo > 0.5 * w && !(av < 0.25 * last) ? slow + 1 : 0;
    last = av;
  }
  return 0.5 * (lo + hi);
}

// The final, boundary-conforming mesh of (object ∩ box) for opt.material: points (compacted,
// only used nodes), positively oriented tets, region per tet (0 inside, 1 outside), boundary
// triangles with patch tags, outward for their region (the interface of material both appears
// once, face_region 0). info: counters (nodes_shifted, nodes_forced, tets_split, steiner_points,
// centre_points, crossing_edges). Consumes the template.
TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress);

}  // namespace bcc
