// Red refinement (paper §3.2, Fig. 5): a tet split at its six edge midpoints into eight BCC tets.
#include "refine/refiner.hpp"

#include <cmath>
#include <stdexcept>

#include "refine/closability.hpp"

namespace bcc {
namespace refinement {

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


// Red-refines the tets R (a sizing round's, in order) together: the midpoints in the order of R
// (the node numbering of one refinement at a time), looked up and inserted on this thread; then
// the children written on all threads, tet R[k]'s seven at T_.size() + 7 k as one refinement at a
// time would append them. l: the level, for the message of max_tets.
void Refiner::red_refine(const std::vector<uint32_t>& R, int l) {
  const std::size_t grow = T_.size() + 7 * R.size();
  if (max_tets_ > 0 && int64_t(grow) > max_tets_)
    throw LimitError("the template mesh would have more than " + std::to_string(grow) + " tets at level " +
                     std::to_string(l) + ", more than max_tets = " + std::to_string(max_tets_) +
                     "; raise h_min or h_surface, or max_tets",
                     "max_tets", double(max_tets_));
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
}

}  // namespace refinement
}  // namespace bcc
