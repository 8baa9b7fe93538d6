#include "base/quality.hpp"

namespace bcc {

BCC_SIMD_CLONES void tet_quality_batch(const double (&X)[4][3][kQualityBatch], double (&q)[kQualityBatch]) {
  for (int k = 0; k < kQualityBatch; ++k) {
    const Vec3 a(X[0][0][k], X[0][1][k], X[0][2][k]), b(X[1][0][k], X[1][1][k], X[1][2][k]),
        c(X[2][0][k], X[2][1][k], X[2][2][k]), d(X[3][0][k], X[3][1][k], X[3][2][k]);
    q[k] = tet_quality_select(a, b, c, d);
  }
}

}  // namespace bcc
