// Arrays that the core returns: an indexed tetrahedral mesh with regions and boundary patches.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace bcc {

struct TetMesh {
  std::vector<double> points;   // #nodes by 3, physical units
  std::vector<int32_t> tets;    // #tets by 4 node ids, positively oriented (signed volume > 0)
  std::vector<int8_t> region;   // #tets: 0 = inside the object, 1 = outside (material both/outside)
  std::vector<int32_t> faces;   // #boundary triangles by 3 node ids, outward for their region
  std::vector<int8_t> face_patch;   // #boundary triangles: a Patch tag (common.hpp)
  std::vector<int8_t> face_region;  // #boundary triangles: region whose boundary it is (interface: 0)
  std::map<std::string, double> timings_s;  // seconds per stage
  std::map<std::string, double> info;       // counters (e.g. nodes shifted, tets split)

  std::size_t n_points() const { return points.size() / 3; }
  std::size_t n_tets() const { return tets.size() / 4; }
};

}  // namespace bcc
