// The refinement's driver: the initial lattice, the levels and their sizing rounds (TooBig,
// paper §3.2.1 and §4), then the green closure.
#include "refine/refine.hpp"

#include <cmath>
#include <stdexcept>

#include "refine/closability.hpp"
#include "refine/refiner.hpp"
#include "refine/roughness.hpp"

namespace bcc {
namespace refinement {

void Refiner::evaluate_new_nodes() {
  const std::size_t N = nkey_.size(), b0 = n_evaluated_;
  if (N == b0) return;
  const auto t0 = Clock::now();
  npos_.resize(3 * N);
  nval_.resize(N);
  // one value() per node on this loop's tasks: the indicators' batched values() run parallel
  // loops of their own, which inside a task of this one would start threads of their own
  dynamic_for(N - b0, threads_, 16384, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t i = b0 + b; i < b0 + e; ++i) {
      const Vec3 p = frame_.point(nkey_[i]);
      npos_[3 * i] = p.x;
      npos_[3 * i + 1] = p.y;
      npos_[3 * i + 2] = p.z;
      nval_[i] = obj_.value(p);
    }
  });
  n_evaluated_ = N;
  t_indicator_ += seconds_since(t0);
}

void Refiner::refine_level(int l) {
  // TooBig judges the tets of diameter a/2^(l-1); the 2:1 rule and closability may red-refine
  // coarser tets into new ones of that diameter, which are judged in a further round.
  for (int round = 0; size_round(l, round); ++round) {
  }
}

bool Refiner::size_round(int l, int round) {
  const int jf = l - 1;
  const double D = diameter(jf);
  evaluate_new_nodes();
  const auto t0 = Clock::now();
  std::vector<uint32_t> F;
  std::size_t n_new = 0;
  for (uint32_t ti = 0; ti < T_.size(); ++ti)
    if (L_[ti] == jf) {
      F.push_back(ti);
      n_new += !sized_[ti];
    }
  if (n_new == 0) return false;
  const double reach = sz_.reach(D);
  const bool big = D > sz_.h_max * (1 + Sizing::kTol);
  const bool rough = sz_.roughness > 0 && D > sz_.h_min * (1 + Sizing::kTol);
  std::vector<uint8_t> flag(F.size(), 0);  // 1 meets box, 2 sign crossing, 4 classify Mixed, 8 refine
  if (big || reach >= 0 || rough) {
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
    if (big || (reach >= 0 && std::isinf(reach))) {
      for (auto& f : flag)
        if (f & 1) f |= 8;
    } else if (reach >= 0) {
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
    if (rough) {
      // Surface tets not refined for size: refine where the local roughness is large (§4).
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
  }
  t_sizing_ += seconds_since(t0);
  report(l, round == 0 ? 0.4 : 0.95);
  const auto t1 = Clock::now();
  ++stamp_;
  std::vector<uint32_t> R;  // the tets to red-refine, in order
  for (std::size_t k = 0; k < F.size(); ++k) {
    if (sized_[F[k]]) continue;
    sized_[F[k]] = 1;
    if (flag[k] & 8) R.push_back(F[k]);
  }
  std::vector<uint8_t>().swap(flag);
  std::vector<uint32_t>().swap(F);
  const std::size_t grow = T_.size() + 7 * R.size();
  if (max_tets_ > 0 && int64_t(grow) > max_tets_)
    throw LimitError("the template mesh would have more than " + std::to_string(grow) + " tets at level " +
                     std::to_string(l) + ", more than max_tets = " + std::to_string(max_tets_) +
                     "; raise h_min or h_surface, or max_tets");
  // Grow the tet arrays rarely and far ahead (capacity never written is never resident), so the
  // rules' red refinements append without copying the arrays each round.
  if (T_.capacity() < grow + grow / 8) {
    const std::size_t cap = 2 * grow;
    T_.reserve(cap);
    L_.reserve(cap);
    sized_.reserve(cap);
    hmask_.reserve(cap);
    checked_.reserve(cap);
  }
  // Every red refinement adds six midpoints, most of them shared with a neighbour: about 1.3 new
  // nodes per tet on the blob and Berea volumes; the table grows by itself beyond the estimate.
  V_.reserve(nkey_.size() + 2 * R.size());
  // The midpoints in the order of R (the node numbering of one refinement at a time), looked up
  // and inserted on this thread; then the children written on all threads, tet R[k]'s seven at
  // T_.size() + 7 k as one refinement at a time would append them.
  const std::size_t first_node = nkey_.size(), at = T_.size();
  std::vector<std::array<uint32_t, 6>> mid(R.size());
  constexpr std::size_t kB = 8, kC = 4;
  for (std::size_t k = 0; k < R.size(); ++k) {
    if (k + kB < R.size())
      for (uint32_t v : T_[R[k + kB]]) __builtin_prefetch(&nkey_[v]);
    if (k + kC < R.size()) {
      const Tet& t = T_[R[k + kC]];
      for (int e = 0; e < 6; ++e) V_.prefetch(morton::mid(nkey_[t[kTetEdges[e][0]]], nkey_[t[kTetEdges[e][1]]]));
    }
    const Tet& t = T_[R[k]];
    for (int e = 0; e < 6; ++e) mid[k][e] = insert_node(morton::mid(nkey_[t[kTetEdges[e][0]]], nkey_[t[kTetEdges[e][1]]]));
  }
  touch_new(first_node);
  resize_tets(at + 7 * R.size());
  parallel_for(R.size(), threads_, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) write_red(R[k], mid[k].data(), at + 7 * k);
  });
  n_toobig_ += double(R.size());
  check_limit();
  report(l, round == 0 ? 0.5 : 0.95);
  // After the first round, a round that refined nothing leaves V and the coarser tets as the last
  // closure loop left them, which had converged: a sweep would find nothing to do.
  if (round == 0 || !R.empty()) closure_loop(l, round == 0 ? 0.5 : 0.95);
  t_rules_ += seconds_since(t1);
  check_limit();
  return true;
}

TemplateMesh Refiner::run() {
  const auto t_start = Clock::now();
  progress_("refine", 0.0);
  std::vector<KeyTet> init = frame_.initial_tets();
  if (max_tets_ > 0 && int64_t(init.size()) > max_tets_)
    throw LimitError("the initial lattice has " + std::to_string(init.size()) + " tets, more than max_tets = " +
                     std::to_string(max_tets_) + "; raise h_max");
  {
    int64_t ext[3];
    for (int d = 0; d < 3; ++d) ext[d] = frame_.raw_extent(d);
    grids_.resize(std::size_t(frame_.levels()));
    for (int j = 0; j < frame_.levels(); ++j) grids_[j].init(ext, frame_.levels() - j + 1);
  }
  V_.reserve(init.size() / 2 + 1024);
  T_.reserve(init.size() * 2);
  L_.reserve(init.size() * 2);
  for (const KeyTet& k : init) {
    // positive orientation (swapping v2, v3 keeps the long-edge pairs)
    const auto c0 = frame_.coords(k[0]), c1 = frame_.coords(k[1]), c2 = frame_.coords(k[2]), c3 = frame_.coords(k[3]);
    int64_t e[3][3];
    for (int d = 0; d < 3; ++d) {
      e[0][d] = c1[d] - c0[d];
      e[1][d] = c2[d] - c0[d];
      e[2][d] = c3[d] - c0[d];
    }
    const int64_t det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1]) - e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0]) +
                        e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
    if (det == 0) throw std::logic_error("internal: flat lattice tet");
    if (det > 0)
      T_.push_back({node(k[0]), node(k[1]), node(k[2]), node(k[3])});
    else
      T_.push_back({node(k[0]), node(k[1]), node(k[3]), node(k[2])});
    L_.push_back(0);
    sized_.push_back(0);
    hmask_.push_back(0);
    checked_.push_back(kNever);
  }
  std::vector<KeyTet>().swap(init);
  const double t_lattice = seconds_since(t_start);
  for (int l = 1; l <= frame_.levels(); ++l) refine_level(l);
  TemplateMesh M = output();
  M.timings_s["refine_lattice"] = t_lattice;
  M.timings_s["refine_indicator"] = t_indicator_;
  M.timings_s["refine_sizing"] = t_sizing_;
  M.timings_s["refine_rules"] = t_rules_;
  M.timings_s["refine"] = seconds_since(t_start);
  progress_("refine", 1.0);
  return M;
}

}  // namespace refinement


TemplateMesh build_template(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress) {
  refinement::Refiner r(obj, box, opt, progress);
  return r.run();
}

}  // namespace bcc
