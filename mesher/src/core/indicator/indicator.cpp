#include "indicator/indicator.hpp"

#include "indicator/root.hpp"

namespace bcc {

void Indicator::values(const double* pts, std::size_t n, double* out) const {
  for (std::size_t i = 0; i < n; ++i) out[i] = value(Vec3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]));
}

double Indicator::segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const {
  const Vec3 d = b - a;
  return segment_root([&](double u) { return value(a + u * d); }, fa, fb);
}

}  // namespace bcc
