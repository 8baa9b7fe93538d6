// The 2:1 rule and green closability (paper §3.2): sweeps to the one smallest closed node set V.
#include "refine/refiner.hpp"

#include <cmath>
#include <stdexcept>

#include "refine/closability.hpp"

namespace bcc {
namespace refinement {

uint8_t Refiner::half_mask(const Tet& t, uint64_t m[6]) const {
  const uint64_t k[4] = {nkey_[t[0]], nkey_[t[1]], nkey_[t[2]], nkey_[t[3]]};
  uint8_t h = 0;
  for (int e = 0; e < 6; ++e) {
    m[e] = morton::mid(k[kTetEdges[e][0]], k[kTetEdges[e][1]]);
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
    if (V_.contains(morton::mid(nkey_[t[kTetEdges[e][0]]], m[e]))) return true;
    if (V_.contains(morton::mid(nkey_[t[kTetEdges[e][1]]], m[e]))) return true;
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
  for (int e = 0; e < 6; ++e) m[e] = morton::mid(nkey_[t[kTetEdges[e][0]]], nkey_[t[kTetEdges[e][1]]]);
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

namespace {

// Candidates of the closure loop: the tet's index (low word) with the stamp cells of its bounding
// box (high word; kAny: not known yet), so that a tet judged again in a later sweep is judged
// without decoding its keys.
constexpr uint32_t kAny = StampGrid::kAny;
constexpr uint64_t kDead = ~uint64_t(0);  // a candidate refined to level l: no longer one
inline uint64_t entry(uint32_t ti, uint32_t code) { return uint64_t(code) << 32 | ti; }

}  // namespace

// Each sweep judges every candidate that needs a check on V as the sweep found it, in blocks
// on all threads (judge() only reads V and writes the candidate's own entries), then applies
// the blocks' decisions in candidate order on this thread. The rules are monotone (a pattern
// that needs a midpoint or a red refinement needs it in every larger V), so the sweeps reach
// the one closure of V whatever the order, and the template does not depend on the threads.
void Refiner::closure_loop(int l, double f0) {
  std::vector<uint64_t> C;
  for (uint32_t ti = 0; ti < T_.size(); ++ti)
    if (L_[ti] <= l - 1) C.push_back(entry(ti, kAny));
  std::vector<std::vector<uint64_t>> acts;  // per block: (candidate position << 8 | action)
  for (int sweep = 0;; ++sweep) {
    ++stamp_;
    judge_sweep(C, l, acts);
    const bool changed = apply_sweep(C, l, acts);
    ++n_sweeps_;
    report(l, f0 + (0.95 - f0) * (1.0 - 1.0 / (sweep + 2)));
    if (!changed) break;
  }
}

// One sweep's judgements, in blocks of candidates on all threads (judge() only reads V and writes
// the candidate's own entries): acts[k] the actions of block k, in candidate order.
void Refiner::judge_sweep(std::vector<uint64_t>& C, int l, std::vector<std::vector<uint64_t>>& acts) {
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
  // software pipeline within a block: the memory latency of the tet, its keys and the hash
  // probes of its midpoints is hidden behind the work on the candidates before it
  constexpr std::size_t kA = 12, kB = 6, kC = 3;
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
            for (int ed = 0; ed < 6; ++ed) V_.prefetch(morton::mid(nkey_[t[kTetEdges[ed][0]]], nkey_[t[kTetEdges[ed][1]]]));
          }
        }
        if (!ring[c & 7]) continue;
        const uint8_t action = judge(uint32_t(C[c]), l);
        if (action != kKeep) out.push_back(uint64_t(c) << 8 | action);
      }
    }
  });
}

// The sweep's decisions applied in candidate order on this thread; whether any changed V.
bool Refiner::apply_sweep(std::vector<uint64_t>& C, int l, const std::vector<std::vector<uint64_t>>& acts) {
  const std::size_t nblk = (C.size() + kBlock - 1) / kBlock;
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
  return changed;
}

}  // namespace refinement
}  // namespace bcc
