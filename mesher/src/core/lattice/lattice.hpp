// The initial BCC mesh (paper §3.1) and the integer lattice frame of the refinement (docs/design.md §2).
//
// With n refinement levels every node is an integer multiple of u = a / 2^(n+1) in the lattice
// frame x'y'z'. A node is the Morton interleave of its three integer coordinates (20 bits each,
// offset to be non-negative): a 64-bit key. Edge midpoints are computed on the keys directly.
//
// Orientation aligned: x'y'z' = xyz, the lattice point 0 at the box's lo corner.
// Orientation rotated: the lattice is turned 45 degrees about the box y axis,
//   x = lo.x + (x' + z') / sqrt(2),  y = lo.y + y',  z = lo.z + (z' - x') / sqrt(2).
// Every BCC node has x' + z' and z' - x' in aZ, and no BCC tet straddles a plane x' + z' = k a or
// z' - x' = k a, so box x and z faces at whole multiples of a / sqrt(2) are lattice planes that
// no tet crosses; only the y faces cut tets (the paper's "matching deficiency" on two faces).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "base/options.hpp"

namespace bcc {

namespace morton {
constexpr uint64_t MX = 0x1249249249249249ull;  // bits of x: 0, 3, ..., 60
constexpr uint64_t MY = MX << 1;
constexpr uint64_t MZ = MX << 2;

inline uint64_t split3(uint64_t x) {
  x &= 0x1fffff;
  x = (x | x << 32) & 0x1f00000000ffffull;
  x = (x | x << 16) & 0x1f0000ff0000ffull;
  x = (x | x << 8) & 0x100f00f00f00f00full;
  x = (x | x << 4) & 0x10c30c30c30c30c3ull;
  x = (x | x << 2) & 0x1249249249249249ull;
  return x;
}
inline uint64_t compact3(uint64_t x) {
  x &= 0x1249249249249249ull;
  x = (x ^ (x >> 2)) & 0x10c30c30c30c30c3ull;
  x = (x ^ (x >> 4)) & 0x100f00f00f00f00full;
  x = (x ^ (x >> 8)) & 0x1f0000ff0000ffull;
  x = (x ^ (x >> 16)) & 0x1f00000000ffffull;
  x = (x ^ (x >> 32)) & 0x1fffffull;
  return x;
}
inline uint64_t encode(uint32_t x, uint32_t y, uint32_t z) { return split3(x) | split3(y) << 1 | split3(z) << 2; }
inline std::array<int64_t, 3> decode(uint64_t k) {
  return {int64_t(compact3(k)), int64_t(compact3(k >> 1)), int64_t(compact3(k >> 2))};
}
// Midpoint of two nodes whose coordinate sums are even (always so for tet edges above the
// finest level): dilated-integer addition per axis, then halve all three at once.
inline uint64_t mid(uint64_t a, uint64_t b) {
  const uint64_t sx = ((a | ~MX) + (b & MX)) & MX;
  const uint64_t sy = ((a | ~MY) + (b & MY)) & MY;
  const uint64_t sz = ((a | ~MZ) + (b & MZ)) & MZ;
  return (sx | sy | sz) >> 3;
}
}  // namespace morton

// A red (BCC) tetrahedron of the lattice: four keys; (v0, v1) and (v2, v3) are its two long
// edges (length a / 2^level, opposite and perpendicular), the other four edges are short.
using KeyTet = std::array<uint64_t, 4>;

class LatticeFrame {
 public:
  static constexpr int kCoordBits = 20;  // per axis; sums of two coordinates fit 21 bits

  // Frame for cell edge a, n levels, over box. Throws LimitError when the box needs more
  // integer range than the keys have.
  LatticeFrame(const Box& box, double a, int levels, Orientation orientation);

  double a() const { return a_; }
  double unit() const { return u_; }      // a / 2^(n+1)
  int levels() const { return n_; }
  Orientation orientation() const { return orient_; }
  const Box& box() const { return box_; }
  int64_t scale() const { return int64_t(1) << n_; }  // finest units per a/2

  // Integer lattice coordinates (relative to the lattice point at box.lo) <-> key.
  uint64_t key(int64_t i, int64_t j, int64_t k) const {
    return morton::encode(uint32_t(i + off_), uint32_t(j + off_), uint32_t(k + off_));
  }
  std::array<int64_t, 3> coords(uint64_t key) const {
    auto c = morton::decode(key);
    return {c[0] - off_, c[1] - off_, c[2] - off_};
  }
  // Upper bound of the raw (offset, non-negative) key coordinates along axis: every node has
  // morton::decode(key)[axis] < raw_extent(axis).
  int64_t raw_extent(int axis) const { return (hi_c_[axis] + 4) * scale() + off_ + 1; }
  // Physical position of a node; coordinates on a box face that is a lattice plane are exact.
  Vec3 point(uint64_t key) const;
  Vec3 point_of(const std::array<int64_t, 3>& c) const;
  // Bit f set when the node lies exactly on box face f (0 xmin, 1 xmax, 2 ymin, 3 ymax, 4 zmin,
  // 5 zmax): decided in integers where the face is a lattice plane, else by exact comparison.
  uint8_t box_bits(const std::array<int64_t, 3>& c, const Vec3& p) const;
  // Whether box face f is a plane of the finest lattice (then box_bits is exact integer logic).
  bool face_is_lattice_plane(int f) const { return plane_[f].lattice; }
  // Whether the interior of a tet (given by physical vertices) meets the interior of the box.
  bool tet_meets_box(const Vec3* p) const;

  // The initial BCC tets that meet the box (each with its long edges (v0,v1), (v2,v3)).
  std::vector<KeyTet> initial_tets() const;

 private:
  struct Plane {
    bool lattice = false;
    int64_t value = 0;  // of the face's integer function when lattice
  };
  int64_t face_fn(int axis, const std::array<int64_t, 3>& c) const;

  Box box_;
  double a_, u_;
  int n_;
  Orientation orient_;
  int64_t off_ = 0;
  std::array<Plane, 6> plane_;
  std::array<int64_t, 3> lo_c_{}, hi_c_{};  // range of A-grid cell corners to visit (a/2 units)
};

}  // namespace bcc
