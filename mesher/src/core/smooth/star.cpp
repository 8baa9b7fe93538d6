#include "smooth/star.hpp"

#include <cmath>

namespace bcc {
namespace smoothing {

// q of every tet of the star at x into f[Q]: q = 9 (r/R)^2 = 144 (6V)^4 / ((2A)^2 s), A the total
// face area, s the product formula of the circumradius (24 V R = sqrt(s)); 0 when degenerate or
// inverted.
BCC_SIMD_CLONES void star_q(Star& S, const Vec3& x) {
  const std::size_t n = S.n;
  const double* __restrict ux = S.f[Star::UX]; const double* __restrict uy = S.f[Star::UY]; const double* __restrict uz = S.f[Star::UZ];
  const double* __restrict vx = S.f[Star::VX]; const double* __restrict vy = S.f[Star::VY]; const double* __restrict vz = S.f[Star::VZ];
  const double* __restrict wx = S.f[Star::WX]; const double* __restrict wy = S.f[Star::WY]; const double* __restrict wz = S.f[Star::WZ];
  const double* __restrict nx = S.f[Star::NX]; const double* __restrict ny = S.f[Star::NY]; const double* __restrict nz = S.f[Star::NZ];
  const double* __restrict a0 = S.f[Star::A0];
  const double* __restrict Lu = S.f[Star::LU]; const double* __restrict Lv = S.f[Star::LV]; const double* __restrict Lw = S.f[Star::LW];
  double* __restrict q = S.f[Star::Q];
  const double X = x.x, Y = x.y, Z = x.z;
  NO_ALIAS_LOOP
  for (std::size_t i = 0; i < n; ++i) {
    const double aux = ux[i] - X, auy = uy[i] - Y, auz = uz[i] - Z;
    const double avx = vx[i] - X, avy = vy[i] - Y, avz = vz[i] - Z;
    const double awx = wx[i] - X, awy = wy[i] - Y, awz = wz[i] - Z;
    const double V6 = aux * nx[i] + auy * ny[i] + auz * nz[i];
    const double c1x = auy * avz - auz * avy, c1y = auz * avx - aux * avz, c1z = aux * avy - auy * avx;
    const double c2x = avy * awz - avz * awy, c2y = avz * awx - avx * awz, c2z = avx * awy - avy * awx;
    const double c3x = awy * auz - awz * auy, c3y = awz * aux - awx * auz, c3z = awx * auy - awy * aux;
    const double A2 = a0[i] + std::sqrt(c1x * c1x + c1y * c1y + c1z * c1z) + std::sqrt(c2x * c2x + c2y * c2y + c2z * c2z) +
                      std::sqrt(c3x * c3x + c3y * c3y + c3z * c3z);
    const double p1 = std::sqrt(aux * aux + auy * auy + auz * auz) * Lu[i];
    const double p2 = std::sqrt(avx * avx + avy * avy + avz * avz) * Lv[i];
    const double p3 = std::sqrt(awx * awx + awy * awy + awz * awz) * Lw[i];
    const double s = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3);
    const double V2 = V6 * V6;
    const double qq = 144.0 * V2 * V2 / (A2 * A2 * s);
    q[i] = ((V6 > 0) & (s > 0)) ? qq : 0.0;
  }
}

// q and grad(ln q) with respect to x of every tet of the star into f[Q], f[GX..GZ]; q = 0 (and
// the gradient meaningless) when degenerate or inverted.
// (Deliberately a copy of star_q's set-up and first lines: each kernel is one self-contained
// loop for the vectoriser, and q alone is the cheaper one the line search calls most.)
BCC_SIMD_CLONES void star_q_grad(Star& S, const Vec3& x) {
  const std::size_t n = S.n;
  const double* __restrict ux = S.f[Star::UX]; const double* __restrict uy = S.f[Star::UY]; const double* __restrict uz = S.f[Star::UZ];
  const double* __restrict vx = S.f[Star::VX]; const double* __restrict vy = S.f[Star::VY]; const double* __restrict vz = S.f[Star::VZ];
  const double* __restrict wx = S.f[Star::WX]; const double* __restrict wy = S.f[Star::WY]; const double* __restrict wz = S.f[Star::WZ];
  const double* __restrict nx = S.f[Star::NX]; const double* __restrict ny = S.f[Star::NY]; const double* __restrict nz = S.f[Star::NZ];
  const double* __restrict a0 = S.f[Star::A0];
  const double* __restrict Lu = S.f[Star::LU]; const double* __restrict Lv = S.f[Star::LV]; const double* __restrict Lw = S.f[Star::LW];
  double* __restrict q = S.f[Star::Q];
  double* __restrict gx = S.f[Star::GX]; double* __restrict gy = S.f[Star::GY]; double* __restrict gz = S.f[Star::GZ];
  const double X = x.x, Y = x.y, Z = x.z;
  NO_ALIAS_LOOP
  for (std::size_t i = 0; i < n; ++i) {
    const double aux = ux[i] - X, auy = uy[i] - Y, auz = uz[i] - Z;
    const double avx = vx[i] - X, avy = vy[i] - Y, avz = vz[i] - Z;
    const double awx = wx[i] - X, awy = wy[i] - Y, awz = wz[i] - Z;
    const double V6 = aux * nx[i] + auy * ny[i] + auz * nz[i];
    const double c1x = auy * avz - auz * avy, c1y = auz * avx - aux * avz, c1z = aux * avy - auy * avx;
    const double c2x = avy * awz - avz * awy, c2y = avz * awx - avx * awz, c2z = avx * awy - avy * awx;
    const double c3x = awy * auz - awz * auy, c3y = awz * aux - awx * auz, c3z = awx * auy - awy * aux;
    const double a1 = std::sqrt(c1x * c1x + c1y * c1y + c1z * c1z);
    const double a2 = std::sqrt(c2x * c2x + c2y * c2y + c2z * c2z);
    const double a3 = std::sqrt(c3x * c3x + c3y * c3y + c3z * c3z);
    const double A2 = a0[i] + a1 + a2 + a3;
    const double eu = std::sqrt(aux * aux + auy * auy + auz * auz);
    const double ev = std::sqrt(avx * avx + avy * avy + avz * avz);
    const double ew = std::sqrt(awx * awx + awy * awy + awz * awz);
    const double p1 = eu * Lu[i], p2 = ev * Lv[i], p3 = ew * Lw[i];
    const double B1 = p1 + p2 + p3, B2 = p1 + p2 - p3, B3 = p1 - p2 + p3, B4 = -p1 + p2 + p3;
    const double s = B1 * B2 * B3 * B4;
    const double V2 = V6 * V6;
    const double qq = 144.0 * V2 * V2 / (A2 * A2 * s);
    // ln q = 4 ln V6 - 2 ln A2 - ln s + const; grad V6 = -n
    // triangle (x, p, r) with N = (p - x) x (r - x): grad |N| = (p - r) x N / |N|
    // (the divisions are unconditional, on safe denominators, so that the loop has no branches)
    const double i1 = (a1 > 0 ? 1.0 : 0.0) / (a1 > 0 ? a1 : 1.0), i2 = (a2 > 0 ? 1.0 : 0.0) / (a2 > 0 ? a2 : 1.0),
                 i3 = (a3 > 0 ? 1.0 : 0.0) / (a3 > 0 ? a3 : 1.0);
    const double e1x = ux[i] - vx[i], e1y = uy[i] - vy[i], e1z = uz[i] - vz[i];
    const double e2x = vx[i] - wx[i], e2y = vy[i] - wy[i], e2z = vz[i] - wz[i];
    const double e3x = wx[i] - ux[i], e3y = wy[i] - uy[i], e3z = wz[i] - uz[i];
    const double gAx = i1 * (e1y * c1z - e1z * c1y) + i2 * (e2y * c2z - e2z * c2y) + i3 * (e3y * c3z - e3z * c3y);
    const double gAy = i1 * (e1z * c1x - e1x * c1z) + i2 * (e2z * c2x - e2x * c2z) + i3 * (e3z * c3x - e3x * c3z);
    const double gAz = i1 * (e1x * c1y - e1y * c1x) + i2 * (e2x * c2y - e2y * c2x) + i3 * (e3x * c3y - e3y * c3x);
    const double d1 = B2 * B3 * B4 + B1 * B3 * B4 + B1 * B2 * B4 - B1 * B2 * B3;
    const double d2 = B2 * B3 * B4 + B1 * B3 * B4 - B1 * B2 * B4 + B1 * B2 * B3;
    const double d3 = B2 * B3 * B4 - B1 * B3 * B4 + B1 * B2 * B4 + B1 * B2 * B3;
    const double ku = (eu > 0 ? -d1 * Lu[i] : 0.0) / (eu > 0 ? eu : 1.0),
                 kv = (ev > 0 ? -d2 * Lv[i] : 0.0) / (ev > 0 ? ev : 1.0),
                 kw = (ew > 0 ? -d3 * Lw[i] : 0.0) / (ew > 0 ? ew : 1.0);
    const double gsx = ku * aux + kv * avx + kw * awx;
    const double gsy = ku * auy + kv * avy + kw * awy;
    const double gsz = ku * auz + kv * avz + kw * awz;
    const double cV = -4.0 / V6, cA = 2.0 / A2, cs = 1.0 / s;
    gx[i] = cV * nx[i] - cA * gAx - cs * gsx;
    gy[i] = cV * ny[i] - cA * gAy - cs * gsy;
    gz[i] = cV * nz[i] - cA * gAz - cs * gsz;
    q[i] = ((V6 > 0) & (s > 0) & (A2 > 0)) ? qq : 0.0;
  }
}

// The parts of the star that do not depend on the node's position x (see Star); returns the
// squared length of the shortest edge at x.
BCC_SIMD_CLONES double star_prepare(Star& S, const Vec3& x) {
  const std::size_t n = S.n;
  const double* __restrict ux = S.f[Star::UX]; const double* __restrict uy = S.f[Star::UY]; const double* __restrict uz = S.f[Star::UZ];
  const double* __restrict vx = S.f[Star::VX]; const double* __restrict vy = S.f[Star::VY]; const double* __restrict vz = S.f[Star::VZ];
  const double* __restrict wx = S.f[Star::WX]; const double* __restrict wy = S.f[Star::WY]; const double* __restrict wz = S.f[Star::WZ];
  double* __restrict nx = S.f[Star::NX]; double* __restrict ny = S.f[Star::NY]; double* __restrict nz = S.f[Star::NZ];
  double* __restrict a0 = S.f[Star::A0];
  double* __restrict Lu = S.f[Star::LU]; double* __restrict Lv = S.f[Star::LV]; double* __restrict Lw = S.f[Star::LW];
  double* __restrict e2 = S.f[Star::FQ];
  const double X = x.x, Y = x.y, Z = x.z;
  NO_ALIAS_LOOP
  for (std::size_t i = 0; i < n; ++i) {
    const double ax = vx[i] - ux[i], ay = vy[i] - uy[i], az = vz[i] - uz[i];  // v - u
    const double bx = wx[i] - ux[i], by = wy[i] - uy[i], bz = wz[i] - uz[i];  // w - u
    const double cx = ay * bz - az * by, cy = az * bx - ax * bz, cz = ax * by - ay * bx;
    nx[i] = cx; ny[i] = cy; nz[i] = cz;
    a0[i] = std::sqrt(cx * cx + cy * cy + cz * cz);
    const double dx = wx[i] - vx[i], dy = wy[i] - vy[i], dz = wz[i] - vz[i];
    const double fx = ux[i] - wx[i], fy = uy[i] - wy[i], fz = uz[i] - wz[i];
    Lu[i] = std::sqrt(dx * dx + dy * dy + dz * dz);
    Lv[i] = std::sqrt(fx * fx + fy * fy + fz * fz);
    Lw[i] = std::sqrt(ax * ax + ay * ay + az * az);
    const double pux = ux[i] - X, puy = uy[i] - Y, puz = uz[i] - Z;
    const double pvx = vx[i] - X, pvy = vy[i] - Y, pvz = vz[i] - Z;
    const double pwx = wx[i] - X, pwy = wy[i] - Y, pwz = wz[i] - Z;
    const double du = pux * pux + puy * puy + puz * puz, dv = pvx * pvx + pvy * pvy + pvz * pvz,
                 dw = pwx * pwx + pwy * pwy + pwz * pwz;
    e2[i] = du < dv ? (du < dw ? du : dw) : (dv < dw ? dv : dw);
  }
  double L2 = 1e300;
  for (std::size_t i = 0; i < n; ++i) L2 = std::min(L2, e2[i]);
  return L2;
}

}  // namespace smoothing
}  // namespace bcc
