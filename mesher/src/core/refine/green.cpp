// Green closure (paper §3.2, Fig. 5 (a) and (d)) and the template mesh as output.
//
// The tets with midpoints in V are split by (a) into 2 or by (d) into 4, in blocks of tets on all
// threads: per-block counts and their prefix sums (green_plan), the node ids of the midpoints
// looked up while the node hash still exists (green_midpoints), then each block writes its own
// range of the output (write_green): the same arrays as a serial pass.
#include "refine/refiner.hpp"

#include <cmath>
#include <stdexcept>

#include "refine/closability.hpp"

namespace bcc {
namespace refinement {

// The midpoint pattern the green closure splits tet ti by: its half points in V at its last
// check (every tet below level n was checked in the last sweeps with nothing added since).
uint8_t Refiner::green_pattern(std::size_t ti) const { return L_[ti] < frame_.levels() ? hmask_[ti] : 0; }

Refiner::GreenPlan Refiner::green_plan() const {
  GreenPlan g;
  const std::size_t nT = T_.size();
  const std::size_t nblk = (nT + GreenPlan::kBlock - 1) / GreenPlan::kBlock;
  g.blocks = nblk;
  g.out_at.assign(nblk + 1, 0);
  g.mid_at.assign(nblk + 1, 0);
  std::vector<std::size_t>& out_at = g.out_at;
  std::vector<std::size_t>& mid_at = g.mid_at;
  std::vector<double> blk_a(nblk, 0), blk_d(nblk, 0);
  constexpr std::size_t kOutBlock = GreenPlan::kBlock;
  dynamic_for(nblk, threads_, 1, [&](std::size_t b0, std::size_t b1, int) {
    for (std::size_t b = b0; b < b1; ++b) {
      std::size_t no = 0, nm = 0;
      for (std::size_t ti = b * kOutBlock; ti < std::min(nT, (b + 1) * kOutBlock); ++ti) {
        const uint8_t h = green_pattern(ti);
        if (h == 0) {
          ++no;
        } else if (__builtin_popcount(h) == 1) {
          no += 2;
          nm += 1;
          blk_a[b] += 1;
        } else if (kClose.face[h] >= 0) {
          no += 4;
          nm += 3;
          blk_d[b] += 1;
        } else {
          throw std::logic_error("internal: a tet is left with a midpoint pattern outside the green repertoire");
        }
      }
      out_at[b + 1] = no;
      mid_at[b + 1] = nm;
    }
  });
  double n_green_a = 0, n_green_d = 0;
  for (std::size_t b = 0; b < nblk; ++b) {
    out_at[b + 1] += out_at[b];
    mid_at[b + 1] += mid_at[b];
    n_green_a += blk_a[b];
    n_green_d += blk_d[b];
  }
  g.n_green_a = n_green_a;
  g.n_green_d = n_green_d;
  return g;
}

std::vector<uint32_t> Refiner::green_midpoints(const GreenPlan& g) const {
  const std::size_t nT = T_.size(), nblk = g.blocks;
  const std::vector<std::size_t>& mid_at = g.mid_at;
  constexpr std::size_t kOutBlock = GreenPlan::kBlock;
  std::vector<uint32_t> green_mid(mid_at[nblk]);
  dynamic_for(nblk, threads_, 1, [&](std::size_t b0, std::size_t b1, int) {
    uint64_t mk[6];
    for (std::size_t b = b0; b < b1; ++b) {
      std::size_t gm = mid_at[b];
      for (std::size_t ti = b * kOutBlock; ti < std::min(nT, (b + 1) * kOutBlock); ++ti) {
        const uint8_t h = green_pattern(ti);
        if (h == 0) continue;
        const Tet& t = T_[ti];
        for (int e = 0; e < 6; ++e)
          if (h & (1u << e)) mk[e] = morton::mid(nkey_[t[kTetEdges[e][0]]], nkey_[t[kTetEdges[e][1]]]);
        if (__builtin_popcount(h) == 1) {
          green_mid[gm++] = V_.find(mk[__builtin_ctz(h)]);
        } else {
          const int f = kClose.face[h];
          const int i = kFaceVerts[f][0], j = kFaceVerts[f][1], k = kFaceVerts[f][2];
          green_mid[gm++] = V_.find(mk[edge_id(i, j)]);
          green_mid[gm++] = V_.find(mk[edge_id(i, k)]);
          green_mid[gm++] = V_.find(mk[edge_id(j, k)]);
        }
      }
    }
  });
  return green_mid;
}

void Refiner::write_green(const GreenPlan& g, const std::vector<uint32_t>& green_mid, TemplateMesh& M) const {
  const std::size_t nT = T_.size(), nblk = g.blocks;
  const std::vector<std::size_t>&out_at = g.out_at, &mid_at = g.mid_at;
  constexpr std::size_t kOutBlock = GreenPlan::kBlock;
  // All red tets are positive (initial ones made so, children by construction); green children
  // of a positive tet in these vertex orders are positive too.
  dynamic_for(nblk, threads_, 1, [&](std::size_t b0, std::size_t b1, int) {
    for (std::size_t b = b0; b < b1; ++b) {
      std::size_t o = out_at[b], gm = mid_at[b];
      auto emit = [&](uint32_t a, uint32_t b, uint32_t c, uint32_t d, int8_t lev) {
        int32_t* q = &M.tets[4 * o];
        q[0] = int32_t(a);
        q[1] = int32_t(b);
        q[2] = int32_t(c);
        q[3] = int32_t(d);
        M.tet_level[o++] = lev;
      };
      for (std::size_t ti = b * kOutBlock; ti < std::min(nT, (b + 1) * kOutBlock); ++ti) {
        const Tet& t = T_[ti];
        const int8_t lev = L_[ti];
        // Every tet below level n was checked in the last sweeps with nothing added since.
        const uint8_t h = green_pattern(ti);
        if (h == 0) {
          emit(t[0], t[1], t[2], t[3], lev);
        } else if (__builtin_popcount(h) == 1) {  // (a): bisect one edge
          const int e = __builtin_ctz(h);
          const uint32_t mi = green_mid[gm++];
          Tet c1 = t, c2 = t;
          c1[kTetEdges[e][0]] = mi;
          c2[kTetEdges[e][1]] = mi;
          emit(c1[0], c1[1], c1[2], c1[3], lev);
          emit(c2[0], c2[1], c2[2], c2[3], lev);
        } else {  // (d): the three midpoints of one face
          const int f = kClose.face[h];
          const int i = kFaceVerts[f][0], j = kFaceVerts[f][1], k = kFaceVerts[f][2], o4 = 6 - i - j - k;
          const uint32_t mij = green_mid[gm], mik = green_mid[gm + 1], mjk = green_mid[gm + 2];
          gm += 3;
          if (f == 0 || f == 2) {  // (d) children: the signs for faces 1 and 3 are opposite
            emit(t[i], mij, mik, t[o4], lev);
            emit(t[j], mjk, mij, t[o4], lev);
            emit(t[k], mik, mjk, t[o4], lev);
            emit(mij, mjk, mik, t[o4], lev);
          } else {
            emit(t[i], mik, mij, t[o4], lev);
            emit(t[j], mij, mjk, t[o4], lev);
            emit(t[k], mjk, mik, t[o4], lev);
            emit(mij, mik, mjk, t[o4], lev);
          }
        }
      }
    }
  });
}

TemplateMesh Refiner::output() {
  evaluate_new_nodes();
  const auto t0 = Clock::now();
  TemplateMesh M;
  M.a = frame_.a();
  M.levels = frame_.levels();
  const std::size_t N = nkey_.size();
  M.node_box.resize(N);
  dynamic_for(N, threads_, 16384, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t i = b; i < e; ++i) {
      const auto c = frame_.coords(nkey_[i]);
      M.node_box[i] = frame_.box_bits(c, frame_.point_of(c));
    }
  });
  // the bookkeeping of the rules is done with: free it before the output arrays grow
  FillVector<uint8_t>().swap(sized_);
  FillVector<uint32_t>().swap(checked_);
  std::vector<StampGrid>().swap(grids_);
  std::vector<float>().swap(dist_);
  // Output size, and the node ids of the green midpoints in tet order (one for (a), the face's
  // three for (d)), so that the node hash is freed before the output arrays are written.
  const GreenPlan g = green_plan();
  const std::size_t n_out = g.out_at[g.blocks];
  const std::vector<uint32_t> green_mid = green_midpoints(g);
  const double hash_bytes = double(V_.memory_bytes());
  V_ = KeyIndexMap();
  // a quarter more capacity than the template needs, for the pieces conformity adds: pages of
  // it that are never written are never resident, and conform appends without reallocating
  M.tets.reserve(4 * (n_out + n_out / 4));
  M.tets.resize(4 * n_out);
  M.tet_level.resize(n_out);
  write_green(g, green_mid, M);
  M.points = std::move(npos_);
  M.node_value = std::move(nval_);
  M.info["n_nodes"] = double(N);
  M.info["n_tets"] = double(M.n_tets());
  M.info["n_red_tets"] = double(T_.size());
  M.info["n_green_a"] = g.n_green_a;
  M.info["n_green_d"] = g.n_green_d;
  M.info["n_refined_toobig"] = n_toobig_;
  M.info["n_refined_rules"] = n_rule_red_;
  M.info["n_closability_extensions"] = n_extended_;
  M.info["n_rule_sweeps"] = n_sweeps_;
  M.info["n_sigma_evaluations"] = n_sigma_;
  M.info["n_thin_tested"] = n_thin_tested_;
  M.info["n_refined_thin"] = n_thin_;
  M.info["h_max"] = sz_.h_max;
  M.info["h_min"] = sz_.h_min;
  M.info["h_surface"] = sz_.h_surface;
  M.info["roughness_voxel"] = sz_.roughness_voxel;
  M.info["hash_bytes"] = hash_bytes;
  M.timings_s["refine_closure"] = seconds_since(t0);
  return M;
}

}  // namespace refinement
}  // namespace bcc
