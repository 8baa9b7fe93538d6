#include "refine/roughness.hpp"
#include "base/tet.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace bcc {

double min_eigenvalue_sym3(double a, double b, double c, double d, double e, double f) {
  const double p1 = d * d + e * e + f * f;
  const double q = (a + b + c) / 3;
  const double p2 = (a - q) * (a - q) + (b - q) * (b - q) + (c - q) * (c - q) + 2 * p1;
  if (!(p2 > 0)) return q;  // a multiple of the identity (any p2 > 0 is safe: B is bounded)
  const double p = std::sqrt(p2 / 6);
  const double ba = (a - q) / p, bb = (b - q) / p, bc = (c - q) / p, bd = d / p, be = e / p, bf = f / p;
  // det of B = (A - qI)/p
  const double det = ba * (bb * bc - be * be) - bd * (bd * bc - be * bf) + bf * (bd * be - bb * bf);
  const double r = std::clamp(det / 2, -1.0, 1.0);
  const double phi = std::acos(r) / 3;
  return q + 2 * p * std::cos(phi + 2.0943951023931954923);  // + 2 pi / 3: the smallest
}

namespace {
// Crossing point on segment [a, b] with sign(va) != sign(vb), by bisection.
Vec3 bisect(const Indicator& obj, Vec3 a, double va, Vec3 b, int steps) {
  const bool a_in = va < 0;
  for (int s = 0; s < steps; ++s) {
    const Vec3 m = 0.5 * (a + b);
    const double vm = obj.value(m);
    if (vm == 0) return m;
    if ((vm < 0) == a_in) a = m; else b = m;
  }
  return 0.5 * (a + b);
}
}  // namespace

RoughnessSample surface_roughness(const Indicator& obj, const Vec3 p[4], const double value[4], double voxel,
                                  const Vec3& grid_origin, std::vector<double>& scratch) {
  RoughnessSample out;
  double D = 0;
  for (const auto& e : kTetEdges) D = std::max(D, norm(p[e[0]] - p[e[1]]));
  out.radius = D / 2;
  const Vec3 P = 0.25 * (p[0] + p[1] + p[2] + p[3]);
  const int steps = 24;
  // 1. Q: nearest surface point to P among bisection points.
  double best = std::numeric_limits<double>::infinity();
  auto consider = [&](const Vec3& x) {
    const double dd = norm(x - P);
    if (dd < best) {
      best = dd;
      out.q = x;
    }
  };
  for (int i = 0; i < 4; ++i)
    if (value[i] == 0) consider(p[i]);
  for (const auto& e : kTetEdges) {
    const double va = value[e[0]], vb = value[e[1]];
    if ((va < 0 && vb > 0) || (va > 0 && vb < 0)) consider(bisect(obj, p[e[0]], va, p[e[1]], steps));
  }
  if (!std::isfinite(best)) return out;  // not crossing
  out.crossing = true;
  const double vP = obj.value(P);
  if (vP == 0) {
    consider(P);
  } else {
    for (int i = 0; i < 4; ++i)
      if ((vP < 0) != (value[i] < 0) && value[i] != 0) consider(bisect(obj, P, vP, p[i], steps));
  }
  // 2. Sample grid over the sphere's bounding cube.
  const double R = out.radius, v = voxel;
  long lo[3], cnt[3];
  for (int d = 0; d < 3; ++d) {
    lo[d] = long(std::ceil((out.q[d] - R - grid_origin[d]) / v));
    const long hi = long(std::floor((out.q[d] + R - grid_origin[d]) / v));
    cnt[d] = std::max(0L, hi - lo[d] + 1);
  }
  const std::size_t n = std::size_t(cnt[0]) * cnt[1] * cnt[2];
  if (n == 0) return out;
  scratch.resize(4 * n);
  double* pts = scratch.data();
  double* val = scratch.data() + 3 * n;
  std::size_t m = 0;
  for (long k = 0; k < cnt[2]; ++k)
    for (long j = 0; j < cnt[1]; ++j)
      for (long i = 0; i < cnt[0]; ++i, ++m) {
        pts[3 * m] = grid_origin.x + double(lo[0] + i) * v;
        pts[3 * m + 1] = grid_origin.y + double(lo[1] + j) * v;
        pts[3 * m + 2] = grid_origin.z + double(lo[2] + k) * v;
      }
  // one value() per point: this runs inside the refinement's parallel loop, and the batched
  // values() would start a parallel loop of its own there
  for (std::size_t i = 0; i < n; ++i) val[i] = obj.value(Vec3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]));
  // 3. Moments of the crossing points inside the sphere (relative to Q for accuracy).
  double s[3] = {0, 0, 0}, ss[6] = {0, 0, 0, 0, 0, 0};
  long count = 0;
  const double R2 = R * R;
  const std::size_t stride[3] = {1, std::size_t(cnt[0]), std::size_t(cnt[0]) * cnt[1]};
  for (long k = 0; k < cnt[2]; ++k)
    for (long j = 0; j < cnt[1]; ++j)
      for (long i = 0; i < cnt[0]; ++i) {
        const std::size_t a = i + stride[1] * j + stride[2] * k;
        const long idx[3] = {i, j, k};
        for (int d = 0; d < 3; ++d) {
          if (idx[d] + 1 >= cnt[d]) continue;
          const std::size_t b = a + stride[d];
          const double va = val[a], vb = val[b];
          if ((va < 0) == (vb < 0)) continue;
          double t = va / (va - vb);
          if (!(t >= 0)) t = 0;
          if (t > 1) t = 1;
          double x[3] = {pts[3 * a] - out.q.x, pts[3 * a + 1] - out.q.y, pts[3 * a + 2] - out.q.z};
          x[d] += t * v;
          if (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] > R2) continue;
          ++count;
          s[0] += x[0];
          s[1] += x[1];
          s[2] += x[2];
          ss[0] += x[0] * x[0];
          ss[1] += x[1] * x[1];
          ss[2] += x[2] * x[2];
          ss[3] += x[0] * x[1];
          ss[4] += x[1] * x[2];
          ss[5] += x[0] * x[2];
        }
      }
  out.n = count;
  if (count < 3) return out;
  const double c = double(count);
  const double ca = ss[0] - s[0] * s[0] / c, cb = ss[1] - s[1] * s[1] / c, cc = ss[2] - s[2] * s[2] / c;
  const double cd = ss[3] - s[0] * s[1] / c, ce = ss[4] - s[1] * s[2] / c, cf = ss[5] - s[0] * s[2] / c;
  const double lmin = min_eigenvalue_sym3(ca, cb, cc, cd, ce, cf);
  out.sigma = std::sqrt(std::max(0.0, lmin) / c);
  return out;
}

}  // namespace bcc
