// Pass 1 of a clip (paper §3.3.1): nodes shifted onto the boundary in order of ascending
// distance to their crossing point, and the forced shifts.
#include "conform/clipper.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "parallel/incidence.hpp"
#include "parallel/parallel.hpp"
#include "parallel/sort_by_key.hpp"

namespace bcc {
namespace conformity {

namespace {

// A crossing point closer than this fraction of its edge to a vertex makes that vertex NIO
// (forced shift): splitting there would leave slivers of numerically zero volume.
constexpr double FORCE_EPS = 1e-3;

// Pass 1 against the object: a shift whose tets fall below shift_quality, but not below this
// fraction of it, is still taken when the pieces pass 2 would otherwise make at the node are
// worse than the shifted node's pieces by more than SHIFT_OVER_SPLIT. Near a box face the
// surface often crosses the face edges a fifth of an edge from a face node: the shift onto the
// surface there leaves q of about 0.17, the split a face triangle with an angle near 160 degrees
// and a tet of q 0.0004.
constexpr double SHIFT_FLOOR = 0.5;
constexpr double SHIFT_OVER_SPLIT = 2.0;
// Pass 1 against a box plane: the same rule down to this q. The plane clips run one after
// another, so a cut point of one plane often lies a few thousandths of an edge from the next
// plane, where the shift leaves q of a few hundredths and the split a sliver: the slivers at the
// box edges and corners (0.07 degrees on a torus cut by the box; 14 degrees with this rule).
// (Taking the shift whenever it merely beats the split lowered mean q on the Berea crop at
// h_min 2 from 0.753 to 0.742.)
constexpr double PLANE_SHIFT_FLOOR = 1e-3;

}  // namespace

double Clipper::min_q_with(int32_t x, int32_t ci, const Vec3& p, double limit) const {
  // memory bound (random reads of the tets' vertices): issue the reads of all the candidate's
  // tets, then of their vertices, before the first quality
  for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1]; ++k) __builtin_prefetch(&w_.T[4 * std::size_t(inc_.items[k])]);
  for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1]; ++k) {
    const int32_t* v = &w_.T[4 * std::size_t(inc_.items[k])];
    for (int j = 0; j < 4; ++j) __builtin_prefetch(&w_.P[3 * std::size_t(v[j])]);
  }
  // in batches of tets (the qualities vectorise), taken in order as one at a time
  double qmin = 1e300;
  double X[4][3][kQualityBatch], q[kQualityBatch];
  for (int64_t k0 = inc_.off[ci]; k0 < inc_.off[ci + 1]; k0 += kQualityBatch) {
    const int n = int(std::min<int64_t>(kQualityBatch, inc_.off[ci + 1] - k0));
    for (int i = 0; i < kQualityBatch; ++i) {
      const int32_t* v = &w_.T[4 * std::size_t(inc_.items[k0 + (i < n ? i : 0)])];
      for (int j = 0; j < 4; ++j) {
        const Vec3 c = v[j] == x ? p : w_.p(v[j]);
        X[j][0][i] = c.x;
        X[j][1][i] = c.y;
        X[j][2][i] = c.z;
      }
    }
    tet_quality_batch(X, q);
    for (int i = 0; i < n; ++i) {
      qmin = std::min(qmin, q[i]);
      if (qmin <= 0) return 0;
      if (qmin < limit) return qmin;
    }
  }
  return qmin;
}

void Clipper::build_candidate_incidence() {
  const std::size_t n = w_.nn();
  for (int32_t x : cand_nodes_) cand_of_[x] = -1;
  cand_of_.resize(n, -1);
  cand_nodes_.clear();
  for (uint64_t k : edges_) {
    for (int32_t x : {int32_t(k >> 32), int32_t(k & 0xffffffffu)}) {
      if (cand_of_[x] < 0) {
        cand_of_[x] = int32_t(cand_nodes_.size());
        cand_nodes_.push_back(x);
      }
    }
  }
  // the tets touching a candidate, found by one parallel scan, then the CSR over those only
  // a whole-mesh scan reads one byte per node (a candidate or not), not the 4-byte index
  std::vector<uint8_t> is_cand;
  if (!scope_) {
    is_cand.assign(n, 0);
    for (int32_t x : cand_nodes_) is_cand[x] = 1;
  }
  const std::vector<std::vector<int32_t>> near = gather_tets_lists<int32_t>([&](std::size_t t, std::vector<int32_t>& local) {
    const int32_t* v = &w_.T[4 * t];
    // (indices: the AND of four is negative only when none is a candidate)
    const bool hit = scope_ ? (cand_of_[v[0]] & cand_of_[v[1]] & cand_of_[v[2]] & cand_of_[v[3]]) >= 0
                            : (is_cand[v[0]] | is_cand[v[1]] | is_cand[v[2]] | is_cand[v[3]]) != 0;
    if (hit) local.push_back(int32_t(t));
  });
  std::vector<uint8_t>().swap(is_cand);
  // CSR by the lists of `near` (in tet order), so every candidate's tets stay in ascending order
  build_incidence(inc_, cand_nodes_.size(), near.size(), [&](std::size_t k, auto&& emit) {
    for (int32_t t : near[k]) {
      const int32_t* v = &w_.T[4 * std::size_t(t)];
      for (int j = 0; j < 4; ++j) {
        const int32_t c = cand_of_[v[j]];
        if (c >= 0) emit(c, t);
      }
    }
  });
}

FillVector<Clipper::Move> Clipper::shift_order() const {
  struct Entry { double d; int32_t node; int32_t edge; };
  const std::size_t ne = edges_.size();
  FillVector<Entry> entries(2 * ne);
  parallel_for(ne, threads_, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const int32_t u = int32_t(edges_[i] >> 32), v = int32_t(edges_[i] & 0xffffffffu);
      entries[2 * i] = {norm(ep_[i] - w_.p(u)), u, int32_t(i)};
      entries[2 * i + 1] = {norm(ep_[i] - w_.p(v)), v, int32_t(i)};
    }
  }, 1 << 14);
  // d on a grid of 2^-36 of the largest d (a power of two, so the rounding is exact): nodes at
  // distances that differ only by rounding (translated copies of one another along a plane
  // surface) are a tie broken by the node, as they are at any length unit (docs/design.md §6)
  double top = 0;
  for (std::size_t i = 0; i < entries.size(); ++i) top = std::max(top, entries[i].d);
  if (top > 0 && std::isfinite(top)) {
    int ex;
    std::frexp(top, &ex);
    const double grid = std::ldexp(1.0, ex - 36);
    parallel_for(entries.size(), threads_, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) entries[i].d = std::nearbyint(entries[i].d / grid) * grid;
    }, 1 << 14);
  }
  // ascending (d, node, edge), compared as one 128-bit integer: d >= 0, so the bits of d are
  // in the order of d, and one comparison costs no branch per field
  auto rank = [](const Entry& a) {
    uint64_t bits;
    std::memcpy(&bits, &a.d, sizeof bits);
    return static_cast<unsigned __int128>(bits) << 64 | (uint64_t(uint32_t(a.node)) << 32 | uint32_t(a.edge));
  };
  sort_by_key(entries, [](const Entry& a) { return a.d; }, [&](const Entry& a, const Entry& b) {
    return rank(a) < rank(b);
  }, threads_);
  // the moves' node, candidate and other end gathered (in parallel)
  FillVector<Move> mv(entries.size());  // (every slot written by the parallel fill)
  parallel_for(entries.size(), threads_, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const Entry& en = entries[i];
      const uint64_t k = edges_[std::size_t(en.edge)];
      const int32_t u = int32_t(k >> 32), v = int32_t(k & 0xffffffffu);
      mv[i] = {en.node, cand_of_[en.node], en.node == u ? v : u, en.edge};
    }
  }, 1 << 14);
  FillVector<Entry>().swap(entries);
  return mv;
}

void Clipper::shift_pass() {
  build_candidate_incidence();
  const FillVector<Move> mv = shift_order();
  // The entries are committed strictly in order (the result is the sequential one). Per block
  // of entries, the quality test of each candidate's first eligible entry is evaluated first in
  // parallel on the positions at the block's start; at commit it is reused unless a vertex of
  // one of the candidate's tets moved earlier in the block, and recomputed then. A move marks
  // the candidates of its tets (`dirty`): exactly those whose tets have a vertex that moved.
  const double limit = opt_.shift_quality, floor = SHIFT_FLOOR * limit;
  std::vector<uint8_t> tried(cand_nodes_.size(), 0);
  std::vector<uint32_t> seen(cand_nodes_.size(), 0), dirty(cand_nodes_.size(), 0);
  constexpr std::size_t kBlock = 8192;
  std::vector<double> qspec;
  std::vector<uint32_t> spec;  // entry offsets within the block
  for (std::size_t b0 = 0, block = 1; b0 < mv.size(); b0 += kBlock, ++block) {
    const std::size_t b1 = std::min(mv.size(), b0 + kBlock);
    const uint32_t stamp = uint32_t(block);
    spec.clear();
    qspec.assign(b1 - b0, std::numeric_limits<double>::quiet_NaN());
    for (std::size_t i = b0; i < b1; ++i) {
      if (i + 16 < b1) {  // memory bound: the per-node and per-candidate bytes read ahead
        const Move& f = mv[i + 16];
        __builtin_prefetch(&tried[f.ci]);
        __builtin_prefetch(&seen[f.ci]);
        __builtin_prefetch(&side_[f.x]);
        __builtin_prefetch(&side_[f.y]);
        __builtin_prefetch(&w_.flag[f.x]);
        __builtin_prefetch(&w_.flag[f.y]);
      }
      const Move& e = mv[i];
      if (tried[e.ci] || seen[e.ci] == stamp || side_[e.x] == 0 || side_[e.y] == 0 || !may_move(e.x, e.y)) continue;
      seen[e.ci] = stamp;
      spec.push_back(uint32_t(i - b0));
    }
    parallel_for(spec.size(), threads_, [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k) {
        const Move& en = mv[b0 + spec[k]];
        qspec[spec[k]] = min_q_with(en.x, en.ci, ep_[en.edge], limit);
      }
    }, 256);
    for (std::size_t i = b0; i < b1; ++i) {
      if (i + 16 < b1) {
        const Move& f = mv[i + 16];
        __builtin_prefetch(&tried[f.ci]);
        __builtin_prefetch(&dirty[f.ci]);
        __builtin_prefetch(&side_[f.x]);
        __builtin_prefetch(&side_[f.y]);
      }
      // an entry whose speculative test passed will most likely move its node, and a move marks
      // the candidates of its tets: the candidate's list bounds, then the list, then the tets'
      // vertex rows, then their candidate ids are read ahead, each stage a few entries later
      if (i + 16 < b1 && qspec[i + 16 - b0] >= limit) __builtin_prefetch(&inc_.off[mv[i + 16].ci]);
      if (i + 12 < b1 && qspec[i + 12 - b0] >= limit) {
        const int32_t c = mv[i + 12].ci;
        const int32_t* l = inc_.items.data() + inc_.off[c];
        __builtin_prefetch(l);
        if (inc_.off[c + 1] - inc_.off[c] > 16) __builtin_prefetch(l + 16);
      }
      if (i + 8 < b1 && qspec[i + 8 - b0] >= limit) {
        const int32_t c = mv[i + 8].ci;
        for (int64_t k = inc_.off[c]; k < inc_.off[c + 1]; ++k) __builtin_prefetch(&w_.T[4 * std::size_t(inc_.items[k])]);
      }
      if (i + 3 < b1 && qspec[i + 3 - b0] >= limit) {
        const int32_t c = mv[i + 3].ci;
        for (int64_t k = inc_.off[c]; k < inc_.off[c + 1]; ++k) {
          const int32_t* v = &w_.T[4 * std::size_t(inc_.items[k])];
          for (int j = 0; j < 4; ++j) __builtin_prefetch(&cand_of_[v[j]]);
        }
      }
      const Move& e = mv[i];
      const int32_t x = e.x, ci = e.ci, y = e.y;
      if (tried[ci] || side_[x] == 0) continue;
      if (side_[y] == 0) continue;  // the other end moved: this edge no longer crosses
      if (!may_move(x, y)) continue;
      tried[ci] = 1;
      if (s_.box_c && !keeps_outer(x, ep_[e.edge])) continue;
      double q = qspec[i - b0];
      const bool fresh = !std::isnan(q) && dirty[ci] != stamp;
      if (!fresh) q = min_q_with(x, ci, ep_[e.edge], limit);
      const double fl = s_.is_plane ? PLANE_SHIFT_FLOOR : floor;
      const bool over_split = q < limit && q >= fl &&
                              min_q_with(x, ci, ep_[e.edge], fl) >= fl && shift_beats_split(x, ci, ep_[e.edge]);
      if (over_split) cnt_.shifted_over_split += 1;
      if (q >= limit || over_split) {
        move_to_surface(x, ep_[e.edge]);
        moved_.push_back(x);
        for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1]; ++k) {
          const int32_t* v = &w_.T[4 * inc_.items[k]];
          for (int j = 0; j < 4; ++j) {
            const int32_t c = cand_of_[v[j]];
            if (c >= 0) dirty[c] = stamp;
          }
        }
        cnt_.shifted += 1;
      }
    }
  }
}

bool Clipper::shift_beats_split(int32_t x, int32_t ci, const Vec3& p) {
  const double split_q = pieces_min_q(x, ci);
  const Vec3 px = w_.p(x);
  const int8_t sx = side_[x];
  w_.set(x, p);
  side_[x] = 0;
  const double shift_q = pieces_min_q(x, ci, SHIFT_OVER_SPLIT * split_q);
  w_.set(x, px);
  side_[x] = sx;
  return shift_q > SHIFT_OVER_SPLIT * split_q;
}

double Clipper::pieces_min_q(int32_t x, int32_t ci, double stop) {
  double qmin = 1e300;
  auto q_of = [&](const int32_t* v) { return tet_quality(w_.p(v[0]), w_.p(v[1]), w_.p(v[2]), w_.p(v[3])); };
  // the tets that stay as they are first: no split is tried when one of them decides
  for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1] && qmin > stop; ++k) {
    const int32_t* v = &w_.T[4 * std::size_t(inc_.items[k])];
    if (!crosses(v)) qmin = std::min(qmin, q_of(v));
  }
  const std::size_t nn = w_.nn(), nt = out_T_.size(), nr = out_R_.size();
  const Counters saved = cnt_;
  dry_run_ = true;
  for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1] && qmin > stop; ++k) {
    const int32_t t = inc_.items[k];
    if (!crosses(&w_.T[4 * std::size_t(t)])) continue;
    const std::size_t first = out_T_.size();
    split_tet(t);
    for (std::size_t i = first; i < out_T_.size(); i += 4) {
      const int32_t* v = &out_T_[i];
      if (v[0] == x || v[1] == x || v[2] == x || v[3] == x) qmin = std::min(qmin, q_of(v));
    }
  }
  dry_run_ = false;
  out_T_.resize(nt);
  out_R_.resize(nr);
  w_.P.resize(3 * nn);
  w_.flag.resize(nn);
  w_.val.resize(nn);
  if (!w_.on_outer.empty()) w_.on_outer.resize(nn);
  for (std::size_t i : dry_cuts_) enode_[i] = -1;
  dry_cuts_.clear();
  cnt_ = saved;
  return qmin;
}

void Clipper::force_pass() {
  for (std::size_t i = 0; i < edges_.size(); ++i) {
    const int32_t u = int32_t(edges_[i] >> 32), v = int32_t(edges_[i] & 0xffffffffu);
    if (side_[u] * side_[v] >= 0) continue;
    const double t = et_[i];
    int32_t x = -1, y = -1;
    if (t < FORCE_EPS) { x = u; y = v; }
    else if (t > 1.0 - FORCE_EPS) { x = v; y = u; }
    else continue;
    const int32_t ci = cand_of_[x];
    if (may_move(x, y) && min_q_with(x, ci, ep_[i]) > 0) {
      move_to_surface(x, ep_[i]);
      moved_.push_back(x);
    } else if (s_.is_plane) {
      // must lie exactly on the plane: keep the node where it is and split normally
      continue;
    } else {
      side_[x] = 0;  // within FORCE_EPS of the surface: NIO where it stands
      w_.flag[x] |= NODE_SURFACE;
      w_.val[x] = 0.0;
    }
    cnt_.forced += 1;
  }
}

}  // namespace conformity
}  // namespace bcc
