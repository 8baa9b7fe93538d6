// The tet's edge and face numbering of the refinement, and the green closability of a pattern of
// edge midpoints with the repertoire {(a) one edge midpoint, (d) the three midpoints of one face}.
#pragma once
#include <cstdint>
#include <utility>

#include "base/tet.hpp"

namespace bcc {
namespace refinement {

// Faces by vertex triple, by their edges (ids of kTetEdges, the bits of a half-point mask) and as
// masks of those bits.
constexpr int kFaceVerts[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
constexpr int kFaceEdges[4][3] = {{0, 1, 3}, {0, 2, 4}, {1, 2, 5}, {3, 4, 5}};
constexpr uint8_t kFaceMask[4] = {0x0B, 0x15, 0x26, 0x38};
constexpr double kSqrt3Half = 0.86602540378443864676;

inline int edge_id(int a, int b) {
  if (a > b) std::swap(a, b);
  for (int e = 0; e < 6; ++e)
    if (kTetEdges[e][0] == a && kTetEdges[e][1] == b) return e;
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
inline const ClosabilityTable kClose;

}  // namespace refinement
}  // namespace bcc
