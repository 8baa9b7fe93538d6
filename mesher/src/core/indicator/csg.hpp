// CSG indicator (docs/design.md §3): a CSG tree compiled by mesher/csg.py into a flat postfix program
// that is evaluated per point by a small stack machine, never by recursion into Python.
//
// Values are signed distances or conservative bounds of them: |value(p)| <= distance from p to
// the surface, with the right sign (< 0 inside). min/max/negation keep that property, so
// classify_box may decide from the value at a box centre and the half diagonal.
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "indicator/indicator.hpp"
#include "indicator/sphere_pack.hpp"

namespace bcc {

// Opcodes of the flat program. Each instruction is (opcode, arg): for primitives arg is the
// offset of their parameters in the params array, for packs the pack index, for transforms
// the offset of their parameters; binary operators ignore arg.
enum CsgOp : int64_t {
  CSG_SPHERE = 1,     // params: cx cy cz r
  CSG_BOX = 2,        // params: lo(3) hi(3)
  CSG_CYLINDER = 3,   // params: p0(3) p1(3) r                (finite, capped)
  CSG_CONE = 4,       // params: p0(3) p1(3) r0 r1            (frustum, capped)
  CSG_TORUS = 5,      // params: c(3) unit axis(3) major minor
  CSG_ELLIPSOID = 6,  // params: c(3) radii(3)
  CSG_HALFSPACE = 7,  // params: point(3) unit outward normal(3); inside where (x-point).n <= 0
  CSG_SPHERES = 8,    // arg: pack index (union of many spheres, spatially indexed)
  CSG_EMPTY = 9,      // nothing (value +inf): the union of no shapes
  CSG_MIN = 20,       // pop b, a; push min(a, b)        union
  CSG_MAX = 21,       // pop b, a; push max(a, b)        intersection
  CSG_MAXNEG = 22,    // pop b, a; push max(a, -b)       difference a \ b
  CSG_NEG = 23,       // negate the top                  complement
  CSG_XFORM_PUSH = 30,  // params: M(9, row-major) t(3): point <- M (point - t); old point saved
  CSG_XFORM_POP = 31,   // params: f: top <- f * top; point restored
  // A union of many children behind a bounding volume hierarchy: params at arg are
  // n, end, then per child begin, end (instruction indices), lo(3), hi(3) (bounds of the child's
  // solid, +-1e300 for unbounded). The children's code follows; evaluation continues at end.
  CSG_UNION_GROUP = 40,
};

// The children of one CSG_UNION_GROUP and a BVH over their bounds. A child is skipped when the
// distance to its box is at least the best value so far: the result keeps the sign and stays a
// lower bound of the distance (a skipped child is farther than the value returned).
struct CsgGroup {
  struct Node {
    double lo[3], hi[3];
    uint32_t left = 0, right = 0;  // internal: children nodes
    uint32_t first = 0, count = 0;  // leaf (count > 0): items[first, first + count)
  };
  std::size_t end = 0;                       // instruction after the group's code
  std::vector<uint32_t> begin_of, end_of;    // per child: its code
  std::vector<double> box;                   // per child: lo(3) hi(3)
  std::vector<uint32_t> unbounded;           // children always evaluated
  std::vector<uint32_t> items;               // bounded children in BVH order
  std::vector<Node> nodes;                   // nodes[0] is the root (when items is not empty)
  void build();
};

class CsgIndicator : public Indicator {
 public:
  // ops: n_ops by 2 (opcode, arg); params: flat parameters; packs: sphere packs.
  CsgIndicator(std::vector<int64_t> ops, std::vector<double> params, std::vector<SpherePack> packs,
               int threads = 0);
  double value(const Vec3& p) const override;
  void values(const double* pts, std::size_t n, double* out) const override;
  // in closed form for a program of one sphere or one sphere pack, else the search
  double segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const override;
  // Inside/Outside when |value(centre)| exceeds the half diagonal, else Mixed.
  BoxClass classify_box(const Vec3& lo, const Vec3& hi) const override;
  std::size_t size() const { return ops_.size() / 2; }

 private:
  std::vector<int64_t> ops_;
  std::vector<double> params_;
  std::vector<SpherePack> packs_;
  std::vector<CsgGroup> groups_;
  int threads_ = 0;
  int check(std::size_t begin, std::size_t end, int level);
  double run(std::size_t begin, std::size_t end, const Vec3& p) const;
  double run_group(const CsgGroup& g, const Vec3& p) const;
};

}  // namespace bcc
