#include "refine.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "hashset.hpp"
#include "lattice.hpp"
#include "quality.hpp"
#include "roughness.hpp"
#include "sizing.hpp"

namespace bcc {
namespace {

using Tet = std::array<uint32_t, 4>;
using Clock = std::chrono::steady_clock;

// Edges by id (bit e of a half-point mask) and faces by vertex triple.
constexpr int kEdge[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
constexpr int kFaceVerts[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
constexpr int kFaceEdges[4][3] = {{0, 1, 3}, {0, 2, 4}, {1, 2, 5}, {3, 4, 5}};
constexpr uint8_t kFaceMask[4] = {0x0B, 0x15, 0x26, 0x38};
constexpr double kSqrt3Half = 0.86602540378443864676;

int edge_id(int a, int b) {
  if (a > b) std::swap(a, b);
  for (int e = 0; e < 6; ++e)
    if (kEdge[e][0] == a && kEdge[e][1] == b) return e;
  return -1;
}

// Green closability of a half-point pattern H (6 bits) with the repertoire {(a), (d)}.
enum : uint8_t { kKeep = 0, kExtend = 1, kRed = 2 };
struct ClosabilityTable {
  uint8_t action[64];
  uint8_t add[64];
  int8_t face[64];  // for patterns (d): the face
  ClosabilityTable() {
    for (int h = 0; h < 64; ++h) {
      const int pc = __builtin_popcount(h);
      action[h] = kRed;
      add[h] = 0;
      face[h] = -1;
      if (pc <= 1) {
        action[h] = kKeep;
        continue;
      }
      for (int f = 0; f < 4; ++f) {
        if (h == kFaceMask[f]) {
          action[h] = kKeep;
          face[h] = int8_t(f);
        } else if (pc == 2 && (h & ~kFaceMask[f]) == 0) {
          action[h] = kExtend;  // two midpoints of one face: add the third
          add[h] = uint8_t(kFaceMask[f] & ~h);
        }
      }
    }
  }
};
const ClosabilityTable kClose;

// Change stamps on a coarse grid, one grid per tet level: the 2:1 / closability check of a tet
// depends only on which of its half and quarter points are in V, all inside its bounding box,
// so a tet needs a new check only when a node was added to a cell its box touches after the
// tet's last check. Cells are at least as large as the tets of that level (<= 2 per axis).
class StampGrid {
 public:
  void init(const int64_t extent[3], int shift_min) {
    shift_ = shift_min;
    for (;;) {
      std::size_t cells = 1;
      for (int d = 0; d < 3; ++d) {
        dim_[d] = std::size_t((extent[d] >> shift_) + 1);
        cells *= dim_[d];
      }
      if (cells <= (std::size_t(1) << 24) || shift_ >= 20) {
        stamp_.assign(cells, 0);
        return;
      }
      ++shift_;
    }
  }
  void touch(const std::array<int64_t, 3>& raw, uint32_t stamp) {
    stamp_[index(raw[0] >> shift_, raw[1] >> shift_, raw[2] >> shift_)] = stamp;
  }
  // The cells of a box in 32 bits: the first cell's index and whether the box reaches into the
  // next cell along x, y, z (a tet of the grid's level meets at most two per axis); kAny when
  // that does not fit.
  static constexpr uint32_t kAny = ~uint32_t(0);
  uint32_t code(const int64_t lo[3], const int64_t hi[3]) const {
    uint32_t span = 0;
    for (int d = 0; d < 3; ++d) {
      const int64_t a = lo[d] >> shift_, b = hi[d] >> shift_;
      if (b > a + 1) return kAny;
      span |= uint32_t(b - a) << d;
    }
    const std::size_t i = index(lo[0] >> shift_, lo[1] >> shift_, lo[2] >> shift_);
    if (i >= (std::size_t(1) << 28)) return kAny;
    return uint32_t(i) << 3 | span;
  }
  uint32_t latest(uint32_t code) const {
    const std::size_t i0 = code >> 3, sy = dim_[0], sz = dim_[0] * dim_[1];
    uint32_t m = 0;
    for (std::size_t z = 0; z <= ((code >> 2) & 1); ++z)
      for (std::size_t y = 0; y <= ((code >> 1) & 1); ++y)
        for (std::size_t x = 0; x <= (code & 1); ++x) m = std::max(m, stamp_[i0 + z * sz + y * sy + x]);
    return m;
  }
  void prefetch(uint32_t code) const { __builtin_prefetch(&stamp_[code >> 3]); }
  // Latest stamp over the cells meeting the box [lo, hi] (raw coordinates).
  uint32_t latest(const int64_t lo[3], const int64_t hi[3]) const {
    uint32_t m = 0;
    for (int64_t z = lo[2] >> shift_; z <= (hi[2] >> shift_); ++z)
      for (int64_t y = lo[1] >> shift_; y <= (hi[1] >> shift_); ++y)
        for (int64_t x = lo[0] >> shift_; x <= (hi[0] >> shift_); ++x) m = std::max(m, stamp_[index(x, y, z)]);
    return m;
  }

 private:
  std::size_t index(int64_t x, int64_t y, int64_t z) const { return (std::size_t(z) * dim_[1] + y) * dim_[0] + x; }
  int shift_ = 0;
  std::size_t dim_[3] = {1, 1, 1};
  std::vector<uint32_t> stamp_;
};

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

class Refiner {
 public:
  Refiner(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress)
      : obj_(obj),
        progress_(progress),
        sz_(resolve_sizing(opt, obj, box)),
        frame_(box, sz_.h_max, sz_.levels(sz_.h_max), opt.orientation),
        threads_(thread_count(opt.threads)),
        max_tets_(opt.max_tets) {}

  TemplateMesh run();

 private:
  // The node of a key, added to V when new (without touching the stamp grids: touch_new does).
  uint32_t insert_node(uint64_t key) {
    const auto r = V_.insert(key, uint32_t(nkey_.size()));
    if (r.second) {
      if (nkey_.size() >= std::size_t(std::numeric_limits<int32_t>::max()))
        throw LimitError("the template mesh exceeds 2^31 nodes");
      nkey_.push_back(key);
    }
    return r.first;
  }
  uint32_t node(uint64_t key) {
    const std::size_t n = nkey_.size();
    const uint32_t i = insert_node(key);
    if (nkey_.size() > n) {
      const auto raw = morton::decode(key);
      for (auto& g : grids_) g.touch(raw, stamp_ + 1);
    }
    return i;
  }
  // Stamps the cells of the nodes from index `first` on as changed now (stamp_ + 1), one task per
  // grid.
  void touch_new(std::size_t first) {
    const std::size_t n = nkey_.size();
    if (n == first) return;
    dynamic_for(grids_.size(), threads_, 1, [&](std::size_t g0, std::size_t g1, int) {
      for (std::size_t g = g0; g < g1; ++g)
        for (std::size_t i = first; i < n; ++i) grids_[g].touch(morton::decode(nkey_[i]), stamp_ + 1);
    });
  }
  double diameter(int level) const { return frame_.a() / double(int64_t(1) << level); }
  void evaluate_new_nodes();
  void red(uint32_t ti, const uint64_t m[6]);
  void write_red(uint32_t ti, const uint32_t m[6], std::size_t at);
  // The tet arrays at n entries (new ones uninitialised: write_red fills them).
  void resize_tets(std::size_t n) {
    T_.resize(n);
    L_.resize(n);
    sized_.resize(n);
    hmask_.resize(n);
    checked_.resize(n);
  }
  uint8_t half_mask(const Tet& t, uint64_t m[6]) const;
  bool has_quarter_point(const Tet& t, uint8_t h, const uint64_t m[6]) const;
  uint8_t judge(uint32_t ti, int l);
  void apply(uint32_t ti, uint8_t action);
  void refine_level(int l);
  bool size_round(int l, int round);
  void closure_loop(int l, double f0);
  void check_limit() const {
    if (max_tets_ > 0 && int64_t(T_.size()) > max_tets_)
      throw LimitError("the template mesh has " + std::to_string(T_.size()) + " tets, more than max_tets = " +
                       std::to_string(max_tets_) + "; raise h_min or h_surface, or max_tets");
  }
  void report(int l, double f) const {
    const int n = std::max(1, frame_.levels());
    progress_("refine", std::min(1.0, (double(l - 1) + f) / double(n + 1)));
  }
  TemplateMesh output();

  const Indicator& obj_;
  const Progress& progress_;
  Sizing sz_;
  LatticeFrame frame_;
  int threads_;
  int64_t max_tets_;

  KeyIndexMap V_;                // node key -> node index
  std::vector<uint64_t> nkey_;   // node index -> key
  std::vector<double> npos_;     // 3 per evaluated node, physical
  std::vector<double> nval_;     // indicator per evaluated node
  std::size_t n_evaluated_ = 0;
  // (FillVector: the red refinements write every new entry, on all threads)
  FillVector<Tet> T_;            // red tets (node indices), long edges (0,1) and (2,3)
  FillVector<int8_t> L_;         // their levels
  FillVector<uint8_t> sized_;    // 1 once TooBig has judged the tet (at its level)
  FillVector<uint8_t> hmask_;    // half points in V at the tet's last 2:1 / closability check
  FillVector<uint32_t> checked_;  // stamp of that check (kNever: not yet)
  std::vector<StampGrid> grids_;   // per tet level below n
  uint32_t stamp_ = 1;             // nodes added now get stamp_ + 1; checks now get stamp_
  static constexpr uint32_t kNever = 0;
  std::vector<float> dist_;
  double t_indicator_ = 0, t_sizing_ = 0, t_rules_ = 0;
  double n_toobig_ = 0, n_rule_red_ = 0, n_extended_ = 0, n_sweeps_ = 0, n_sigma_ = 0;
};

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

void Refiner::red(uint32_t ti, const uint64_t mk[6]) {
  uint32_t m[6];
  for (int e = 0; e < 6; ++e) m[e] = node(mk[e]);
  const std::size_t at = T_.size();
  resize_tets(at + 7);
  write_red(ti, m, at);
}

// The red refinement of tet ti with edge midpoints m (by edge id): ti becomes its first child,
// the other seven are written at [at, at + 7).
void Refiner::write_red(uint32_t ti, const uint32_t m[6], std::size_t at) {
  const Tet t = T_[ti];
  const int8_t lev = int8_t(L_[ti] + 1);
  // Corner tets and the inner octahedron split along m01-m23 (the long-edge midpoints), so every
  // child is a BCC tet again with its long edges first: (v, m_long, m, m) and (m01, m23, m, m).
  T_[ti] = {t[0], m[0], m[1], m[2]};
  L_[ti] = lev;
  sized_[ti] = 0;
  hmask_[ti] = 0;
  checked_[ti] = kNever;
  // Vertex orders chosen so that the children of a positive tet are positive (the children's
  // signed volumes are fixed multiples of the parent's: affine invariance).
  const Tet kids[7] = {{t[1], m[0], m[4], m[3]}, {t[2], m[5], m[1], m[3]}, {t[3], m[5], m[4], m[2]},
                       {m[0], m[5], m[3], m[1]}, {m[0], m[5], m[4], m[3]}, {m[0], m[5], m[2], m[4]},
                       {m[0], m[5], m[1], m[2]}};
  for (int k = 0; k < 7; ++k) {
    T_[at + k] = kids[k];
    L_[at + k] = lev;
    sized_[at + k] = 0;
    hmask_[at + k] = 0;
    checked_[at + k] = kNever;
  }
}

uint8_t Refiner::half_mask(const Tet& t, uint64_t m[6]) const {
  const uint64_t k[4] = {nkey_[t[0]], nkey_[t[1]], nkey_[t[2]], nkey_[t[3]]};
  uint8_t h = 0;
  for (int e = 0; e < 6; ++e) {
    m[e] = morton::mid(k[kEdge[e][0]], k[kEdge[e][1]]);
    if (V_.contains(m[e])) h |= uint8_t(1u << e);
  }
  return h;
}

// Whether a quarter point of the tet is in V, given its half points h (in V) and their keys m.
// A quarter point is the midpoint of an edge of the next level's lattice from a vertex to a half
// point, or between two half points of a face, and every lattice point is the midpoint of only
// one lattice edge of its level: it can be in V only as the midpoint of that edge, of a red tet,
// whose ends are then in V. So only the segments of half points in h are looked at.
bool Refiner::has_quarter_point(const Tet& t, uint8_t h, const uint64_t m[6]) const {
  for (int e = 0; e < 6; ++e) {
    if (!(h & (1u << e))) continue;
    if (V_.contains(morton::mid(nkey_[t[kEdge[e][0]]], m[e]))) return true;
    if (V_.contains(morton::mid(nkey_[t[kEdge[e][1]]], m[e]))) return true;
  }
  for (const auto& fe : kFaceEdges) {
    const bool b0 = h & (1u << fe[0]), b1 = h & (1u << fe[1]), b2 = h & (1u << fe[2]);
    if (b0 && b1 && V_.contains(morton::mid(m[fe[0]], m[fe[1]]))) return true;
    if (b0 && b2 && V_.contains(morton::mid(m[fe[0]], m[fe[2]]))) return true;
    if (b1 && b2 && V_.contains(morton::mid(m[fe[1]], m[fe[2]]))) return true;
  }
  return false;
}

// One tet in the 2:1 / closability iteration of level l, judged on V as it is (read only, so
// that the tets of a sweep are judged on all threads): kKeep, kExtend (the third midpoint of a
// face is missing) or kRed. Records the check (its stamp and the half points found).
uint8_t Refiner::judge(uint32_t ti, int l) {
  uint64_t m[6];
  const uint8_t h = half_mask(T_[ti], m);
  checked_[ti] = stamp_;
  hmask_[ti] = h;
  // No midpoint in V means nothing finer touches the tet, so no quarter point either.
  if (h == 0) return kKeep;
  const uint8_t act = kClose.action[h];
  // Quarter points exist only at granularity of level l+1 or coarser: tets of level <= l-2.
  if (act != kRed && L_[ti] <= l - 2 && has_quarter_point(T_[ti], h, m)) return kRed;
  return act;
}

// What judge() decided for tet ti, done: the missing face midpoint added, or the red refinement
// (its children appended to the tet arrays).
void Refiner::apply(uint32_t ti, uint8_t action) {
  const Tet& t = T_[ti];
  uint64_t m[6];
  for (int e = 0; e < 6; ++e) m[e] = morton::mid(nkey_[t[kEdge[e][0]]], nkey_[t[kEdge[e][1]]]);
  if (action == kExtend) {
    const uint8_t add = kClose.add[hmask_[ti]];
    const std::size_t n0 = nkey_.size();
    for (int e = 0; e < 6; ++e)
      if (add & (1u << e)) node(m[e]);
    hmask_[ti] = uint8_t(hmask_[ti] | add);
    // (a neighbour's decision in the same sweep may have added the midpoint already)
    n_extended_ += nkey_.size() > n0;
  } else {
    red(ti, m);
    ++n_rule_red_;
  }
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
            const uint32_t a = t[kEdge[e][0]], b = t[kEdge[e][1]];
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
      for (int e = 0; e < 6; ++e) V_.prefetch(morton::mid(nkey_[t[kEdge[e][0]]], nkey_[t[kEdge[e][1]]]));
    }
    const Tet& t = T_[R[k]];
    for (int e = 0; e < 6; ++e) mid[k][e] = insert_node(morton::mid(nkey_[t[kEdge[e][0]]], nkey_[t[kEdge[e][1]]]));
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

void Refiner::closure_loop(int l, double f0) {
  // Candidates with the stamp cells of their bounding box (high word; kAny: not known yet), so
  // that a tet judged again in a later sweep is judged without decoding its keys.
  constexpr uint32_t kAny = StampGrid::kAny;
  constexpr uint64_t kDead = ~uint64_t(0);  // a candidate refined to level l: no longer one
  auto entry = [](uint32_t ti, uint32_t code) { return uint64_t(code) << 32 | ti; };
  std::vector<uint64_t> C;
  for (uint32_t ti = 0; ti < T_.size(); ++ti)
    if (L_[ti] <= l - 1) C.push_back(entry(ti, kAny));
  // Whether a candidate needs a check: new, or a node was added in its bounding box since its
  // check. Fills in the candidate's cells.
  auto needs_check = [&](uint64_t& c) {
    if (c == kDead) return false;
    const uint32_t ti = uint32_t(c);
    if (checked_[ti] == kNever) return true;
    const StampGrid& g = grids_[L_[ti]];
    uint32_t code = uint32_t(c >> 32);
    if (code == kAny) {
      int64_t lo[3], hi[3];
      for (int d = 0; d < 3; ++d) {
        lo[d] = std::numeric_limits<int64_t>::max();
        hi[d] = 0;
      }
      for (uint32_t v : T_[ti]) {
        const auto raw = morton::decode(nkey_[v]);
        for (int d = 0; d < 3; ++d) {
          lo[d] = std::min(lo[d], raw[d]);
          hi[d] = std::max(hi[d], raw[d]);
        }
      }
      code = g.code(lo, hi);
      if (code == kAny) return g.latest(lo, hi) > checked_[ti];
      c = entry(ti, code);
    }
    return g.latest(code) > checked_[ti];
  };
  // Each sweep judges every candidate that needs a check on V as the sweep found it, in blocks
  // on all threads (judge() only reads V and writes the candidate's own entries), then applies
  // the blocks' decisions in candidate order on this thread. The rules are monotone (a pattern
  // that needs a midpoint or a red refinement needs it in every larger V), so the sweeps reach
  // the one closure of V whatever the order, and the template does not depend on the threads.
  // (blocks of 1 024: the sphere's 13 602 candidates at its finest level make 14 blocks, which two
  // threads share about evenly, where blocks of 4 096 split them 8 192 to 5 410)
  constexpr std::size_t kBlock = 1024;
  std::vector<std::vector<uint64_t>> acts;  // per block: (candidate position << 8 | action)
  // software pipeline within a block: the memory latency of the tet, its keys and the hash
  // probes of its midpoints is hidden behind the work on the candidates before it
  constexpr std::size_t kA = 12, kB = 6, kC = 3;
  for (int sweep = 0;; ++sweep) {
    ++stamp_;
    const std::size_t nC = C.size(), nblk = (nC + kBlock - 1) / kBlock;
    acts.resize(std::max(acts.size(), nblk));
    for (std::size_t k = 0; k < nblk; ++k) acts[k].clear();
    dynamic_for(nblk, threads_, 1, [&](std::size_t k0, std::size_t k1, int) {
      for (std::size_t k = k0; k < k1; ++k) {
        const std::size_t b = k * kBlock, e = std::min(nC, b + kBlock);
        std::vector<uint64_t>& out = acts[k];
        uint8_t ring[8] = {0};
        for (std::size_t c = b; c < std::min(e, b + kC); ++c) ring[c & 7] = needs_check(C[c]);
        for (std::size_t c = b; c < e; ++c) {
          if (c + kB < e && C[c + kB] != kDead) {
            const uint64_t cb = C[c + kB];
            if ((cb >> 32) == kAny) {
              for (uint32_t v : T_[uint32_t(cb)]) __builtin_prefetch(&nkey_[v]);
            } else {
              __builtin_prefetch(&checked_[uint32_t(cb)]);
              grids_[L_[uint32_t(cb)]].prefetch(uint32_t(cb >> 32));
            }
          }
          if (c + kA < e && C[c + kA] != kDead) {
            const uint64_t ca = C[c + kA];
            __builtin_prefetch(&L_[uint32_t(ca)]);
            if ((ca >> 32) == kAny) __builtin_prefetch(&T_[uint32_t(ca)]);
          }
          if (c + kC < e) {
            const bool need = needs_check(C[c + kC]);
            ring[(c + kC) & 7] = need;
            if (need) {
              const Tet& t = T_[uint32_t(C[c + kC])];
              for (int ed = 0; ed < 6; ++ed) V_.prefetch(morton::mid(nkey_[t[kEdge[ed][0]]], nkey_[t[kEdge[ed][1]]]));
            }
          }
          if (!ring[c & 7]) continue;
          const uint8_t action = judge(uint32_t(C[c]), l);
          if (action != kKeep) out.push_back(uint64_t(c) << 8 | action);
        }
      }
    });
    bool changed = false;
    for (std::size_t k = 0; k < nblk; ++k) {
      const std::vector<uint64_t>& a = acts[k];
      for (std::size_t i = 0; i < a.size(); ++i) {
        if (i + 4 < a.size()) {
          const Tet& t = T_[uint32_t(C[a[i + 4] >> 8])];
          for (uint32_t v : t) __builtin_prefetch(&nkey_[v]);
        }
        const std::size_t c = std::size_t(a[i] >> 8);
        const uint32_t ti = uint32_t(C[c]);
        const uint8_t action = uint8_t(a[i] & 0xff);
        changed = true;
        apply(ti, action);
        if (action == kRed) {
          // its box and level changed, its children are new (all of level L_[ti])
          if (L_[ti] <= l - 1) {
            C[c] = entry(ti, kAny);
            for (uint32_t ch = uint32_t(T_.size() - 7); ch < T_.size(); ++ch) C.push_back(entry(ch, kAny));
          } else {
            C[c] = kDead;
          }
        }
      }
    }
    ++n_sweeps_;
    report(l, f0 + (0.95 - f0) * (1.0 - 1.0 / (sweep + 2)));
    if (!changed) break;
  }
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
  const int n = frame_.levels();
  // the bookkeeping of the rules is done with: free it before the output arrays grow
  FillVector<uint8_t>().swap(sized_);
  FillVector<uint32_t>().swap(checked_);
  std::vector<StampGrid>().swap(grids_);
  std::vector<float>().swap(dist_);
  // Output size, and the node ids of the green midpoints in tet order (one for (a), the face's
  // three for (d)), so that the node hash is freed before the output arrays are written. In
  // blocks of tets on all threads: per-block counts, their prefix sums, then each block writes
  // its own range (the same arrays as a serial pass).
  const std::size_t nT = T_.size();
  constexpr std::size_t kOutBlock = 1 << 16;
  const std::size_t nblk = (nT + kOutBlock - 1) / kOutBlock;
  std::vector<std::size_t> out_at(nblk + 1, 0), mid_at(nblk + 1, 0);
  std::vector<double> blk_a(nblk, 0), blk_d(nblk, 0);
  auto pattern = [&](std::size_t ti) -> uint8_t { return L_[ti] < n ? hmask_[ti] : 0; };
  dynamic_for(nblk, threads_, 1, [&](std::size_t b0, std::size_t b1, int) {
    for (std::size_t b = b0; b < b1; ++b) {
      std::size_t no = 0, nm = 0;
      for (std::size_t ti = b * kOutBlock; ti < std::min(nT, (b + 1) * kOutBlock); ++ti) {
        const uint8_t h = pattern(ti);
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
  const std::size_t n_out = out_at[nblk];
  std::vector<uint32_t> green_mid(mid_at[nblk]);
  dynamic_for(nblk, threads_, 1, [&](std::size_t b0, std::size_t b1, int) {
    uint64_t mk[6];
    for (std::size_t b = b0; b < b1; ++b) {
      std::size_t gm = mid_at[b];
      for (std::size_t ti = b * kOutBlock; ti < std::min(nT, (b + 1) * kOutBlock); ++ti) {
        const uint8_t h = pattern(ti);
        if (h == 0) continue;
        const Tet& t = T_[ti];
        for (int e = 0; e < 6; ++e)
          if (h & (1u << e)) mk[e] = morton::mid(nkey_[t[kEdge[e][0]]], nkey_[t[kEdge[e][1]]]);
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
  const double hash_bytes = double(V_.memory_bytes());
  V_ = KeyIndexMap();
  // a quarter more capacity than the template needs, for the pieces conformity adds: pages of
  // it that are never written are never resident, and conform appends without reallocating
  M.tets.reserve(4 * (n_out + n_out / 4));
  M.tets.resize(4 * n_out);
  M.tet_level.resize(n_out);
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
        const uint8_t h = pattern(ti);
        if (h == 0) {
          emit(t[0], t[1], t[2], t[3], lev);
        } else if (__builtin_popcount(h) == 1) {  // (a): bisect one edge
          const int e = __builtin_ctz(h);
          const uint32_t mi = green_mid[gm++];
          Tet c1 = t, c2 = t;
          c1[kEdge[e][0]] = mi;
          c2[kEdge[e][1]] = mi;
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
  M.points = std::move(npos_);
  M.node_value = std::move(nval_);
  M.info["n_nodes"] = double(N);
  M.info["n_tets"] = double(M.n_tets());
  M.info["n_red_tets"] = double(T_.size());
  M.info["n_green_a"] = n_green_a;
  M.info["n_green_d"] = n_green_d;
  M.info["n_refined_toobig"] = n_toobig_;
  M.info["n_refined_rules"] = n_rule_red_;
  M.info["n_closability_extensions"] = n_extended_;
  M.info["n_rule_sweeps"] = n_sweeps_;
  M.info["n_sigma_evaluations"] = n_sigma_;
  M.info["h_max"] = sz_.h_max;
  M.info["h_min"] = sz_.h_min;
  M.info["h_surface"] = sz_.h_surface;
  M.info["roughness_voxel"] = sz_.roughness_voxel;
  M.info["hash_bytes"] = hash_bytes;
  M.timings_s["refine_closure"] = seconds_since(t0);
  return M;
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

}  // namespace

TemplateMesh build_template(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress) {
  Refiner r(obj, box, opt, progress);
  return r.run();
}

}  // namespace bcc
