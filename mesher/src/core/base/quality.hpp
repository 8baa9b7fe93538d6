// Tetrahedral shape quality q = 9 (r/R)^2 = 9 * insphere area / circumsphere area (paper Eq. 1):
// 1 for the regular tetrahedron, 0.9 for the BCC tetrahedron. Also the signed volume.
#pragma once
#include <cmath>

#include "base/common.hpp"

namespace bcc {

inline double signed_volume(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return dot(cross(b - a, c - a), d - a) / 6.0;
}

// q of the tetrahedron (a, b, c, d); 0 for degenerate or inverted ones.
inline double tet_quality(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  const double vol = signed_volume(a, b, c, d);
  if (!(vol > 0)) return 0.0;
  auto tri = [](const Vec3& x, const Vec3& y, const Vec3& z) { return 0.5 * norm(cross(y - x, z - x)); };
  const double area = tri(b, c, d) + tri(a, c, d) + tri(a, b, d) + tri(a, b, c);
  const double r_in = 3.0 * vol / area;
  // Circumradius from the products of opposite edge lengths: 24 V R = sqrt(s).
  const double p1 = norm(b - a) * norm(d - c), p2 = norm(c - a) * norm(d - b), p3 = norm(d - a) * norm(c - b);
  const double s = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3);
  if (!(s > 0)) return 0.0;
  const double R = std::sqrt(s) / (24.0 * vol);
  const double ratio = r_in / R;
  return 9.0 * ratio * ratio;
}

// tet_quality without branches, for loops that vectorise: the same operations in the same order,
// so the same value (0 for degenerate or inverted tets, computed then discarded).
inline double tet_quality_select(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  const double vol = signed_volume(a, b, c, d);
  auto tri = [](const Vec3& x, const Vec3& y, const Vec3& z) { return 0.5 * norm(cross(y - x, z - x)); };
  const double area = tri(b, c, d) + tri(a, c, d) + tri(a, b, d) + tri(a, b, c);
  const double r_in = 3.0 * vol / area;
  const double p1 = norm(b - a) * norm(d - c), p2 = norm(c - a) * norm(d - b), p3 = norm(d - a) * norm(c - b);
  const double s = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3);
  const double R = std::sqrt(s > 0 ? s : 1.0) / (24.0 * vol);
  const double ratio = r_in / R;
  return ((vol > 0) & (s > 0)) ? 9.0 * ratio * ratio : 0.0;
}

// q of kQualityBatch tets given as a structure of arrays, X[vertex][axis][k], by
// tet_quality_select (the same values as tet_quality) in one loop that vectorises (for AVX2 too).
// Every slot must hold a tet (repeat one to fill a batch).
constexpr int kQualityBatch = 8;
void tet_quality_batch(const double (&X)[4][3][kQualityBatch], double (&q)[kQualityBatch]);

}  // namespace bcc
