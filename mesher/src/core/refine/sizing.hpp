// Sizing of the red-green refinement (paper §3.2.1, docs/design.md §2 item 3): TooBig(t).
//
//   target h(d) = max(h_min, h_surface + grading * d),   d = distance of t from the surface,
//   estimated as the shortest path of tet edges from t to a surface-crossing edge (paper §3.2.1).
//   TooBig(t) = D > h_max, or D > h(d); a surface-crossing tet (d = 0) with D <= h_surface is
//   still refined, down to h_min, while its roughness sigma > roughness * D (paper §4), or while
//   one of its edges misses a thin feature (too_big.cpp, mark_thin: two nodes of one sign with
//   the other sign between them).
#pragma once
#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "base/options.hpp"

namespace bcc {

struct Sizing {
  double h_max = 0, h_min = 0, h_surface = 0, grading = 1, roughness = 0, roughness_voxel = 0;

  static constexpr double kTol = 1e-9;  // relative slack in size comparisons
  double target(double d) const {
    const double h = h_surface + grading * d;
    return h > h_min ? h : h_min;
  }
  // Distance up to which a tet of diameter D is refined for distance (inf: everywhere).
  double reach(double D) const {
    if (!(D > h_surface * (1 + kTol))) return -1;
    if (grading <= 0) return std::numeric_limits<double>::infinity();
    return (D - h_surface) / grading;
  }
  bool too_big(double D, double d) const { return D > h_max * (1 + kTol) || D > target(d) * (1 + kTol); }
  // Whether the tets of diameter D near the surface are tested for thin features: those no
  // larger than h_surface (the larger ones are refined for size) and larger than h_min.
  bool thin_features(double D) const { return D > h_min * (1 + kTol) && !(D > h_surface * (1 + kTol)); }
  // Finest diameter the refinement may have to reach: h_min (roughness and thin features refine
  // surface tets from h_surface down to it).
  double finest() const { return h_min; }
  // Number n of levels so that a / 2^n <= finest().
  int levels(double a) const;
};

// Validates the sizes, which the mesher resolved from the input (mesher/sizing.py: h_max,
// h_min and, with roughness on, roughness_voxel must be set); h_surface 0 or below h_min is
// h_min. InputError names the option.
Sizing resolve_sizing(const MeshOptions& opt, const Indicator& obj, const Box& box);

// Shortest paths along tet edges: dist holds 0 at the sources and +inf elsewhere on entry;
// relaxed over the edges of tets[ids] (all of one level: long edges (0,1), (2,3) of length
// long_len, the others short_len) until stable. Distances beyond reach are not propagated.
void edge_path_distance(const std::array<uint32_t, 4>* tets, const std::vector<uint32_t>& ids,
                        double long_len, double short_len, double reach, std::vector<float>& dist);

}  // namespace bcc
