// The working mesh of the conformity and what its parts share: the node and tet arrays, the
// counters, the surface a clip is clipped by, and the in-order removal of tets.
#pragma once
#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "base/mesh.hpp"
#include "conform/conform.hpp"
#include "indicator/indicator.hpp"
#include "parallel/fill_vector.hpp"
#include "base/tet.hpp"

namespace bcc {
namespace conformity {

// A node inserted to undo a pinch of the surface (below): never shifted onto the surface.
constexpr uint8_t NODE_PINNED = 0x80;

// A tet's region code in the working mesh.
using RegionCode = int16_t;

// Region code of a tet removed by a clip whose array is compacted later (scoped clips).
constexpr RegionCode TET_GONE = -2;

struct Work {
  std::vector<double> P;      // #nodes by 3
  FillVector<int32_t> T;      // #tets by 4 (the template's tets array)
  // #tets region (0 inside, 1 outside; -1 not yet assigned). Two bytes: a labelled volume's clips
  // (labels/label_conform.hpp) keep material indices of up to 65 535 labels in it.
  std::vector<RegionCode> R;
  std::vector<uint8_t> flag;  // #nodes constraint bits (conform.hpp)
  std::vector<double> val;    // #nodes object indicator; NaN when stale (node moved or new)
  // node -> candidate index of the running clip, -1 elsewhere (kept between clips, so that a clip
  // touching a few nodes does not fill an array over all of them)
  std::vector<int32_t> cand_of;
  // during the box-plane clips: the mesh's boundary faces beyond the box (the template's outer
  // boundary and what the drop of the tets wholly beyond a plane left), as (node, other two)
  // for each of their nodes, sorted
  std::vector<std::array<int32_t, 3>> outer;
  // per node: 1 on a face of `outer`, or a cut of an edge between two such nodes (whose faces
  // are pieces of those faces and are not listed)
  std::vector<uint8_t> on_outer;
  Vec3 p(int32_t i) const { return {P[3 * i], P[3 * i + 1], P[3 * i + 2]}; }
  void set(int32_t i, const Vec3& v) { P[3 * i] = v.x; P[3 * i + 1] = v.y; P[3 * i + 2] = v.z; }
  int32_t add(const Vec3& v, uint8_t f, double value) {
    P.push_back(v.x); P.push_back(v.y); P.push_back(v.z);
    flag.push_back(f);
    val.push_back(value);
    return int32_t(flag.size() - 1);
  }
  std::size_t nn() const { return flag.size(); }
  std::size_t nt() const { return R.size(); }
};

struct Counters {
  double shifted = 0, shifted_over_split = 0, forced = 0, split = 0, steiner = 0, centre = 0;
  double crossing = 0, pieces = 0, degenerate = 0, pinches = 0, pinches_left = 0;
  double vertices_unpinned = 0, pinched_vertices_left = 0;
};

// A clip of a labelled volume by one label (labels/label_conform.hpp): the tets still open
// (region `open`) whose side is inside become material `in`; assigned tets keep theirs; nodes
// that only assigned tets use (`frozen`) count as on the surface without being flagged on it.
// Nodes on an earlier interface (`earlier`) shift only along an edge of that interface: an edge
// that both an open and an assigned tet contain (Clipper::may_move), never along a chord through
// a material.
struct LabelClip {
  RegionCode in = 0, open = 0;
  const std::vector<uint8_t>* frozen = nullptr;
  const std::vector<uint8_t>* earlier = nullptr;
  bool earlier_node(int32_t x) const {
    return std::size_t(x) < earlier->size() && (*earlier)[std::size_t(x)];
  }
};

// What the clip is clipped by: a box plane (axis, value, side) or the object's indicator.
struct Surface {
  bool is_plane = false;
  int face = -1;     // box face 0..5 for planes
  int axis = 0;
  double c = 0;      // plane coordinate
  bool lo = true;    // inside is x_axis > c (lo face) or x_axis < c (hi face)
  double snap = 0;   // nodes this close to the plane are moved onto it
  // planes: the six box plane coordinates (xmin, xmax, ymin, ymax, zmin, zmax), or none
  const double* box_c = nullptr;
  const Indicator* obj = nullptr;
  const LabelClip* labels = nullptr;  // a label clip (else the two-material clip)
  uint8_t bit() const { return is_plane ? uint8_t(1u << face) : NODE_SURFACE; }
};

inline uint64_t edge_key(int32_t a, int32_t b) {
  if (a > b) std::swap(a, b);
  return (uint64_t(uint32_t(a)) << 32) | uint32_t(b);
}


// The template as the conformity's working mesh (its arrays moved), checked; nodes flagged on a
// box face are put exactly on it (conform.cpp).
Work work_from_template(TemplateMesh& tmpl, const Box& box, int threads);

// The counters of the clips and of the pinch repair in the mesh's info (conform.cpp).
void write_info(const Counters& cnt, bool box_clear, TetMesh& out);

// Removes the tets marked TET_GONE, keeping the order of the others: each chunk is compacted in
// place in parallel, then the chunks are moved down in order.
void compact_gone(Work& w, int threads);

// Removes the tets of the other material than `keep` (0 inside, 1 outside), keeping the order.
void keep_material(Work& w, int8_t keep, int threads);

// The mesh on its used nodes only, in their original order (the used ones flagged, numbered by a
// prefix count over chunks of nodes, then copied and the tets renumbered, on all threads); w is
// left empty.
Work compact_nodes(Work& w, int threads);

// The object's indicator at every node whose value is stale (NaN: moved or new).
void refresh_values(Work& w, const Indicator& obj, int threads);

// Shorter diagonal of the planar quad p0 p1 p2 p3 (cyclic order); ties go to the diagonal
// through the smallest node id, so that both tets sharing the quad choose the same one. Lengths
// within 1e-12 of each other (relative) are a tie: the diagonals of a rectangle are equal only up
// to the rounding of its corners, which differs with the length unit (docs/design.md §6).
inline bool diag02(const Work& w, int32_t p0, int32_t p1, int32_t p2, int32_t p3) {
  const Vec3 d02 = w.p(p2) - w.p(p0), d13 = w.p(p3) - w.p(p1);
  const double l02 = dot(d02, d02), l13 = dot(d13, d13), tie = 1e-12 * (l02 + l13);
  if (l02 < l13 - tie) return true;
  if (l13 < l02 - tie) return false;
  const int32_t m = std::min(std::min(p0, p1), std::min(p2, p3));
  return m == p0 || m == p2;
}

}  // namespace conformity
}  // namespace bcc
