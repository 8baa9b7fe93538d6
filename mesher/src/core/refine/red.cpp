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


}  // namespace refinement
}  // namespace bcc
