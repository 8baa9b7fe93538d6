#include "indicator.hpp"

namespace bcc {

void Indicator::values(const double* pts, std::size_t n, double* out) const {
  for (std::size_t i = 0; i < n; ++i) out[i] = value(Vec3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]));
}

}  // namespace bcc
