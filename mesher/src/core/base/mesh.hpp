// Arrays that the core returns: an indexed tetrahedral mesh with regions and boundary patches.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "base/common.hpp"
#include "parallel/fill_vector.hpp"

namespace bcc {

struct TetMesh {
  std::vector<double> points;   // #nodes by 3, physical units
  FillVector<int32_t> tets;     // #tets by 4 node ids, positively oriented (signed volume > 0)
  std::vector<int8_t> region;   // #tets: 0 = inside the object, 1 = outside (material both/outside)
  std::vector<int32_t> faces;   // #boundary triangles by 3 node ids, outward for their region
  std::vector<int8_t> face_patch;   // #boundary triangles: a Patch tag (common.hpp)
  std::vector<int8_t> face_region;  // #boundary triangles: region whose boundary it is (interface: 0)
  // labelled volumes only (labels/label_conform.hpp), else empty: the material index of every
  // tet, of the side each boundary triangle bounds and of its other side (-1: none)
  std::vector<int32_t> material, face_material, face_other;
  std::map<std::string, double> timings_s;  // seconds per stage
  std::map<std::string, double> info;       // counters (e.g. nodes shifted, tets split)

  std::size_t n_points() const { return points.size() / 3; }
  std::size_t n_tets() const { return tets.size() / 4; }
};

}  // namespace bcc

namespace bcc {

// The template mesh (paper §1 step 2): the red-green refined BCC lattice, not yet boundary
// conforming. Produced by build_template (refine.hpp), consumed by conform (conform.hpp).
struct TemplateMesh {
  std::vector<double> points;      // #nodes by 3, physical units
  FillVector<int32_t> tets;        // #tets by 4 node ids, positively oriented (written in parallel)
  std::vector<double> node_value;  // #nodes: the object's indicator at the node (evaluated once)
  std::vector<uint8_t> node_box;   // #nodes: bit f set when the node lies exactly on box face f
                                   // (bit 0 xmin, 1 xmax, 2 ymin, 3 ymax, 4 zmin, 5 zmax)
  std::vector<int8_t> tet_level;   // #tets: red refinement level (0 = initial BCC tet)
  double a = 0;                    // cell edge of the initial lattice
  int levels = 0;                  // number n of refinement levels
  std::map<std::string, double> timings_s;
  std::map<std::string, double> info;

  std::size_t n_points() const { return points.size() / 3; }
  std::size_t n_tets() const { return tets.size() / 4; }
};

}  // namespace bcc
