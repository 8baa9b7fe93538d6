// Local surface roughness sigma (paper §4), the integral surface property that lets TooBig refine
// where the surface has structure, without any derivative of the input.
//
// For a surface-crossing tet t with centre P and diameter D:
//  1. Q = the surface point nearest P among the crossing points found by bisection of the
//     indicator on t's crossing edges and on the segments from P to the vertices of the other
//     sign (each about 24 halvings);
//  2. the surface inside the sphere of diameter D around Q is sampled on a grid of spacing v
//     (aligned to grid_origin): the sample points are the surface crossings on the grid edges,
//     placed by linear interpolation of the indicator between the two grid nodes;
//  3. sigma = sqrt(lambda_min / n) of the scatter matrix of the n points (closed-form 3x3
//     symmetric eigenvalues), i.e. their RMS distance from the best-fitting plane.
// Why edge crossings and not the paper's voxel centres: voxel centres are a staircase, so a
// planar surface tilted against the grid gets sigma of order 0.3 v that depends on its angle to
// the grid; the edge crossings lie exactly on a planar surface (sigma = 0) and on curved ones to
// O(v^2), so equal tets anywhere on a sphere get the same sigma. For voxel inputs with the grid
// on the voxel centres the crossings lie exactly on the trilinear iso-surface.
#pragma once
#include <vector>

#include "base/common.hpp"
#include "indicator/indicator.hpp"

namespace bcc {

struct RoughnessSample {
  double sigma = 0;   // 0 when t does not cross the surface or fewer than 3 points were found
  Vec3 q;             // sphere centre on the surface
  double radius = 0;  // D / 2
  long n = 0;         // number of surface sample points
  bool crossing = false;
};

// vertex values: the indicator at p[0..3] (already known to the caller).
// scratch: per-thread buffer, reused between calls.
RoughnessSample surface_roughness(const Indicator& obj, const Vec3 p[4], const double value[4], double voxel,
                                  const Vec3& grid_origin, std::vector<double>& scratch);

// Smallest eigenvalue of the symmetric matrix [[a, d, f], [d, b, e], [f, e, c]] (closed form).
double min_eigenvalue_sym3(double a, double b, double c, double d, double e, double f);

}  // namespace bcc
