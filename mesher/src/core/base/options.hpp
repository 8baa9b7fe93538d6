// Meshing options of the core, mirroring the pydantic model mesher.options.MeshOptions
// (same names; lengths in physical units of the input).
#pragma once
#include <cstdint>

namespace bcc {

enum class Orientation : int { Aligned = 0, Rotated = 1 };  // paper §3.1, Fig. 3
enum class Material : int { Inside = 0, Outside = 1, Both = 2 };

struct MeshOptions {
  double h_max = 0;            // cell edge a of the initial BCC lattice = coarsest tet diameter
  double h_min = 0;            // finest tet diameter the refinement may reach
  double h_surface = 0;        // target diameter of surface-crossing tets (0: h_min)
  double grading = 1.0;        // target diameter grows as h_surface + grading * distance
  Orientation orientation = Orientation::Aligned;
  int smooth_iterations = 4;   // sweeps of optimization-based smoothing, 0 = none (paper §3.4)
  double smooth_exponent = 3;  // m in P = sum 1/q^m
  double shift_quality = 0.2;  // pass 1: a shift is refused when an incident tet's q falls below this
                               // (or below half of it when the split would be twice as bad)
  double roughness = 0;        // 0 = off; refine a surface tet when sigma > roughness * diameter (§4)
  double roughness_voxel = 0;  // voxel size v of the roughness sample (0: input's voxel or h_min/4)
  Material material = Material::Inside;
  int64_t max_tets = 0;        // 0 = unlimited; exceeded estimates raise LimitError
  int threads = 0;             // 0 = all hardware threads
};

}  // namespace bcc
