// TooBig (paper §3.2.1 and §4): which tets of one level the sizing round red-refines, by their
// size, their distance from the surface along tet edges, and the local roughness of the surface.
#include "refine/refiner.hpp"

#include <cmath>
#include <limits>

#include "refine/closability.hpp"
#include "refine/roughness.hpp"

namespace bcc {
namespace refinement {

std::vector<uint8_t> Refiner::too_big_flags(const std::vector<uint32_t>& F, double D) {
  const double reach = sz_.reach(D);
  const bool big = D > sz_.h_max * (1 + Sizing::kTol);
  const bool rough = sz_.roughness > 0 && D > sz_.h_min * (1 + Sizing::kTol);
  const bool thin = sz_.thin_features(D);
  std::vector<uint8_t> flag(F.size(), 0);  // 1 meets box, 2 sign crossing, 4 classify Mixed, 8 refine
  if (!(big || reach >= 0 || rough || thin)) return flag;
  classify_for_size(F, flag);
  if (big || (reach >= 0 && std::isinf(reach))) {
    for (auto& f : flag)
      if (f & 1) f |= 8;
  } else if (reach >= 0) {
    mark_near_surface(F, D, reach, flag);
  }
  if (thin) mark_thin(F, D, flag);
  if (rough) mark_rough(F, D, flag);
  return flag;
}

// Bits 1 (meets the box), 2 (a sign change or a zero at its nodes) and 4 (classify_box finds the
// surface may cross it) of each tet of F.
void Refiner::classify_for_size(const std::vector<uint32_t>& F, std::vector<uint8_t>& flag) const {
  const Box& box = frame_.box();
  dynamic_for(F.size(), threads_, 1024, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t k = b; k < e; ++k) {
      const Tet& t = T_[F[k]];
      Vec3 p[4], lo, hi;
      bool neg = false, pos = false, zero = false;
      for (int i = 0; i < 4; ++i) {
        p[i] = Vec3(npos_[3 * t[i]], npos_[3 * t[i] + 1], npos_[3 * t[i] + 2]);
        const double v = nval_[t[i]];
        neg |= v < 0;
        pos |= v > 0;
        zero |= v == 0;
      }
      lo = hi = p[0];
      for (int i = 1; i < 4; ++i)
        for (int d = 0; d < 3; ++d) {
          lo[d] = std::min(lo[d], p[i][d]);
          hi[d] = std::max(hi[d], p[i][d]);
        }
      bool inside_box = true, overlap = true;
      for (int d = 0; d < 3; ++d) {
        inside_box &= lo[d] >= box.lo[d] && hi[d] <= box.hi[d];
        overlap &= lo[d] < box.hi[d] && hi[d] > box.lo[d];
      }
      if (!overlap || (!inside_box && !frame_.tet_meets_box(p))) continue;
      uint8_t f = 1;
      if ((neg && pos) || zero) f |= 2;
      else if (!sized_[F[k]] && obj_.classify_box(lo, hi) == BoxClass::Mixed) f |= 4;
      flag[k] = f;
    }
  });
}

// Bit 8 for the tets of F that meet the box and whose diameter D exceeds the target size at their
// distance from the surface (the shortest path along tet edges from a crossing edge).
void Refiner::mark_near_surface(const std::vector<uint32_t>& F, double D, double reach, std::vector<uint8_t>& flag) {
  const float inf = std::numeric_limits<float>::infinity();
  dist_.assign(nkey_.size(), inf);
  // Sources: the ends of crossing edges, at their distance along the edge to the crossing
  // (linear in the indicator values). Tets that only classify_box finds mixed (a feature
  // between the nodes, or just a bounding box grazing the surface) are refined themselves
  // but are no sources: their bounding boxes are much larger than they are.
  for (std::size_t k = 0; k < F.size(); ++k) {
    const Tet& t = T_[F[k]];
    if (flag[k] & 2) {
      for (int e = 0; e < 6; ++e) {
        const uint32_t a = t[kTetEdges[e][0]], b = t[kTetEdges[e][1]];
        const double va = nval_[a], vb = nval_[b];
        const double len = e == 0 || e == 5 ? D : D * kSqrt3Half;
        if (va == 0) dist_[a] = 0;
        if (vb == 0) dist_[b] = 0;
        if ((va < 0 && vb > 0) || (va > 0 && vb < 0)) {
          const double s = va / (va - vb);  // position of the crossing from a, in (0, 1)
          dist_[a] = std::min(dist_[a], float(s * len));
          dist_[b] = std::min(dist_[b], float((1 - s) * len));
        }
      }
    }
  }
  edge_path_distance(T_.data(), F, D, D * kSqrt3Half, reach, dist_);
  for (std::size_t k = 0; k < F.size(); ++k) {
    if (!(flag[k] & 1)) continue;
    const Tet& t = T_[F[k]];
    const double d = (flag[k] & 6) ? 0.0 : std::min(std::min(dist_[t[0]], dist_[t[1]]), std::min(dist_[t[2]], dist_[t[3]]));
    if (sz_.too_big(D, d)) flag[k] |= 8;
  }
}

// Bit 8 for the tets near the surface (a sign change at their nodes, or classify_box Mixed) not
// refined for size, between h_surface and h_min (sizing.hpp, thin_features), that an edge of
// theirs shows to miss a feature: between two nodes of one sign, the indicator takes the other
// sign at one of the points sampled along the edge every half voxel (CSG: half h_min), or any
// nonzero sign between two nodes on the surface. Such a
// tet's nodes are in the material while the input between them is not (a thin gap, a thin
// wall, a narrow throat): left coarse, its tets would bridge the gap or cut the throat.
void Refiner::mark_thin(const std::vector<uint32_t>& F, double D, std::vector<uint8_t>& flag) {
  std::vector<uint32_t> S;
  for (std::size_t k = 0; k < F.size(); ++k)
    if ((flag[k] & 1) && (flag[k] & 6) && !(flag[k] & 8) && !sized_[F[k]]) S.push_back(uint32_t(k));
  n_thin_tested_ += double(S.size());
  const double step = 0.5 * (obj_.voxel_size() > 0 ? obj_.voxel_size() : sz_.h_min);
  std::vector<uint8_t> hit(S.size(), 0);
  dynamic_for(S.size(), threads_, 256, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t s = b; s < e; ++s) {
      const Tet& t = T_[F[S[s]]];
      for (int ed = 0; ed < 6 && !hit[s]; ++ed) {
        const uint32_t a = t[kTetEdges[ed][0]], c = t[kTetEdges[ed][1]];
        const double va = nval_[a], vc = nval_[c];
        if ((va < 0 && vc > 0) || (va > 0 && vc < 0)) continue;  // a crossing edge
        // the edge's side: its nonzero end's (0: both ends on the surface, where a binary
        // image's faces fall on lattice nodes, and a gap of one voxel lies between them)
        const int side = va != 0 ? (va < 0 ? -1 : 1) : (vc != 0 ? (vc < 0 ? -1 : 1) : 0);
        const Vec3 pa(npos_[3 * a], npos_[3 * a + 1], npos_[3 * a + 2]);
        const Vec3 pc(npos_[3 * c], npos_[3 * c + 1], npos_[3 * c + 2]);
        const int n = int(std::ceil((ed == 0 || ed == 5 ? D : D * kSqrt3Half) / step));
        for (int i = 1; i < n; ++i) {
          const double v = obj_.value(pa + (double(i) / n) * (pc - pa));
          if (v != 0 && (side == 0 || (v < 0) != (side < 0))) {
            hit[s] = 1;
            break;
          }
        }
      }
    }
  });
  for (std::size_t s = 0; s < S.size(); ++s)
    if (hit[s]) {
      flag[S[s]] |= 8;
      n_thin_ += 1;
    }
}

// Bit 8 for the surface tets not refined for size where the local roughness is large (§4):
// sigma > roughness * D.
void Refiner::mark_rough(const std::vector<uint32_t>& F, double D, std::vector<uint8_t>& flag) {
  std::vector<uint32_t> S;
  for (std::size_t k = 0; k < F.size(); ++k)
    if ((flag[k] & 2) && !(flag[k] & 8) && !sized_[F[k]]) S.push_back(uint32_t(k));
  n_sigma_ += double(S.size());
  const Vec3 g0 = frame_.box().lo + 0.5 * Vec3(sz_.roughness_voxel, sz_.roughness_voxel, sz_.roughness_voxel);
  std::vector<std::vector<double>> scratch(std::size_t(std::max(1, threads_)));
  dynamic_for(S.size(), threads_, 16, [&](std::size_t b, std::size_t e, int tid) {
    for (std::size_t s = b; s < e; ++s) {
      const std::size_t k = S[s];
      const Tet& t = T_[F[k]];
      Vec3 p[4];
      double v[4];
      for (int i = 0; i < 4; ++i) {
        p[i] = Vec3(npos_[3 * t[i]], npos_[3 * t[i] + 1], npos_[3 * t[i] + 2]);
        v[i] = nval_[t[i]];
      }
      const auto r = surface_roughness(obj_, p, v, sz_.roughness_voxel, g0, scratch[tid]);
      if (r.sigma > sz_.roughness * D) flag[k] |= 8;
    }
  });
}

}  // namespace refinement
}  // namespace bcc
