// Optimization-based smoothing, paper §3.4 (Eq. 2), node by node: a backtracking line search
// along the negative analytic gradient of the node's local objective, in the subspace its
// constraints allow, turned (when needed) so that to first order it also keeps the local
// minimum and the sum of q.
//
// Cost structure: per node, the incident tets are gathered once into a structure of arrays with
// the parts that do not depend on the node's position (opposite face normal and area, opposite
// edge lengths), so that a trial position costs three face areas and three edge lengths per tet,
// computed for all tets of the star in one branch-free loop that vectorises (for AVX2 too,
// BCC_SIMD_CLONES). After a rejected trial the next one is placed at the minimum of a quadratic
// model of the objective, not simply at half the step. Surface nodes are re-projected onto the
// indicator's zero (Indicator::segment_zero). A node that moves far enough stamps the nodes of its tets as
// woken; a node that failed to move sleeps until woken, and nodes whose star was already good
// (QUIET_Q) are not revisited. Each colour of nodes (no two of one colour share a tet) is handed
// out to the threads in chunks as they become free; the result does not depend on the number of
// threads.
#include "smooth.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <vector>

#include "conform.hpp"
#include "quality.hpp"

namespace bcc {
namespace {

using Clock = std::chrono::steady_clock;

// A tet with q at least this is an unsplit BCC tet (q = 0.9 exactly up to rounding).
constexpr double BCC_Q = 0.9 - 1e-9;

// After the sweeps, nodes whose worst tet is below this q get rescue sweeps (min q must rise).
constexpr double RESCUE_Q = 0.2;
constexpr int RESCUE_SWEEPS = 4;

// Moves shorter than this fraction of the node's shortest edge count as converged: they do not
// wake the neighbours, and the node itself sleeps until a neighbour moves further.
constexpr double IDLE_MOVE = 0.1;

// Largest trial step, as a fraction of the node's shortest edge; halvings of the line search.
constexpr double MAX_STEP = 0.3;
constexpr int LINE_STEPS = 10;
// Outside the rescue sweeps the line search stops below this fraction of the shortest edge: the
// moves it would still find are too short to matter (about 1 % of the accepted moves).
constexpr double MIN_STEP = MAX_STEP / 64;
// After a node's first visit, the ordinary sweeps skip it while the worst q of its star at its
// last visit was at least this: on Berea and blob volumes such nodes give about a twentieth of
// the gain in the sum of q of the later sweeps for a tenth of their trials (a lower bound, 0.5,
// costs a little of the minimum q the rescue sweeps reach).
constexpr double QUIET_Q = 0.6;
// Surface nodes: trials along a projected chord that does not descend, before giving up.
constexpr int CHORD_TRIALS = 2;

// The step direction keeps at least this cosine with the gradients of the sum of q and of the
// minimum q (steepest descent of P turned into their half-spaces when it leaves them), so that
// the line search finds moves that also keep the sum and the minimum.
constexpr double TURN_MARGIN = 0.3;

// Before a loop over the arrays of a Star: they are distinct, no dependence between iterations
// (local __restrict pointers are not enough for the compiler to vectorise without checks).
#if defined(__clang__)
#define NO_ALIAS_LOOP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define NO_ALIAS_LOOP _Pragma("GCC ivdep")
#else
#define NO_ALIAS_LOOP
#endif

// The incident tets of the node being relaxed, as (x, u, v, w), even permutations of positively
// oriented tets, stored as structure of arrays (one array per coordinate) so that the loops over
// them vectorise, with what does not depend on x: n = (v - u) x (w - u) (then 6 V = dot(u - x, n)),
// a0 = |n|, and the lengths Lu, Lv, Lw of the edges opposite to xu, xv, xw.
struct Star {
  enum { UX, UY, UZ, VX, VY, VZ, WX, WY, WZ, NX, NY, NZ, A0, LU, LV, LW, Q, FQ, GX, GY, GZ, FIELDS };
  std::vector<double> buf;
  std::size_t n = 0, cap = 0;
  double* f[FIELDS] = {};
  void resize(std::size_t k) {
    n = k;
    if (k > cap) {
      cap = std::max<std::size_t>(2 * cap, (k + 7) & ~std::size_t(7));
      buf.assign(FIELDS * cap, 0.0);
    }
    for (int i = 0; i < FIELDS; ++i) f[i] = buf.data() + i * cap;
  }
};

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

// q of the tets T[idx[k]] for k < count into q[k] (the rest of the batch repeats the first).
void batch_quality(const double* P, const int32_t* T, const std::size_t* idx, int count,
                   double (&q)[kQualityBatch]) {
  double X[4][3][kQualityBatch];
  for (int k = 0; k < kQualityBatch; ++k) {
    const int32_t* v = T + 4 * idx[k < count ? k : 0];
    for (int i = 0; i < 4; ++i)
      for (int d = 0; d < 3; ++d) X[i][d][k] = P[3 * std::size_t(v[i]) + d];
  }
  tet_quality_batch(X, q);
}

// Runs fn(t, q) for the tets t of [b, e) that keep(t) selects, with q = tet_quality of t,
// computed in batches.
template <class Keep, class Fn>
void for_quality(const TetMesh& m, std::size_t b, std::size_t e, Keep&& keep, Fn&& fn) {
  std::size_t idx[kQualityBatch];
  double q[kQualityBatch];
  int count = 0;
  auto flush = [&] {
    batch_quality(m.points.data(), m.tets.data(), idx, count, q);
    for (int k = 0; k < count; ++k) fn(idx[k], q[k]);
    count = 0;
  };
  for (std::size_t t = b; t < e; ++t) {
    if (!keep(t)) continue;
    idx[count++] = t;
    if (count == kQualityBatch) flush();
  }
  if (count) flush();
}

// even permutations bringing local vertex j to the front
constexpr int EVEN[4][4] = {{0, 1, 2, 3}, {1, 0, 3, 2}, {2, 3, 0, 1}, {3, 2, 1, 0}};

// Per-thread scratch of relax(): no allocation per node.
struct Scratch {
  Star star;
};

// Runs fn(item, scratch) for every item of [0, n): dynamic_for's chunks of 64, a Scratch per task.
// (Small chunks: on a small mesh a colour has a few hundred nodes, and 256 left one thread with
// twice the other's share; on Berea 128³, 76 000 nodes per colour, 64 or 256 makes no
// difference.)
template <class Fn>
void for_each_node(std::size_t n, int threads, Fn&& fn) {
  std::vector<Scratch> scratch(std::size_t(thread_count(threads)));
  dynamic_for(n, threads, 64, [&](std::size_t b, std::size_t e, int t) {
    for (std::size_t i = b; i < e; ++i) fn(i, scratch[std::size_t(t)]);
  });
}

struct Smoother {
  TetMesh& m;
  const Indicator& obj;
  double expo;
  std::vector<uint8_t> cons;          // constraint bits per node (conform.hpp)
  std::vector<int32_t> act;           // active nodes
  std::vector<int64_t> toff;          // CSR over act: incident tets
  FillVector<int32_t> tinc;  // (every slot written by the parallel fill)
  std::vector<int64_t> foff;          // CSR over act: incident interface faces
  std::vector<int32_t> finc;
  // per node: time stamp of the last move of a node of one of its tets (0 never), written by the
  // moving node (the nodes of one colour that write one entry all write the same stamp)
  std::vector<std::atomic<int32_t>> woken_at;
  std::vector<int32_t> idle_at;       // per active node: time stamp of its last refused relax
  std::vector<int32_t> rescue_idle_at;  // the same in the rescue sweeps (which accept otherwise)
  std::vector<double> step0;          // per active node: length of the next first trial step
  std::vector<float> qlast;           // per active node: worst q of its star at its last visit

  Vec3 p(int32_t i) const { return {m.points[3 * i], m.points[3 * i + 1], m.points[3 * i + 2]}; }

  double inv_pow(double q) const { return expo == 3.0 ? 1.0 / (q * q * q) : std::pow(q, -expo); }

  // inv_pow of each q of the star into f[FQ] (a loop that vectorises for the default exponent)
  void star_inv_pow(Star& S) const {
    const double* __restrict q = S.f[Star::Q];
    double* __restrict fq = S.f[Star::FQ];
    if (expo == 3.0) {
  NO_ALIAS_LOOP
      for (std::size_t i = 0; i < S.n; ++i) fq[i] = 1.0 / (q[i] * q[i] * q[i]);
    } else {
      for (std::size_t i = 0; i < S.n; ++i) fq[i] = std::pow(q[i], -expo);
    }
  }

  // Local objective at x over the gathered tets with gradients: F = sum q^-m, its gradient gF,
  // the sum of q and its gradient gS, the minimum q and the gradient gM of that tet's q. false
  // if a tet degenerates or inverts.
  bool eval_grad(Star& S, const Vec3& x, double& F, Vec3& gF, double& qsum, Vec3& gS, double& qmin, Vec3& gM) const {
    star_q_grad(S, x);
    star_inv_pow(S);
    F = 0;
    qsum = 0;
    qmin = 1e300;
    gF = gS = gM = Vec3(0, 0, 0);
    const double* q = S.f[Star::Q];
    const double* fq = S.f[Star::FQ];
    const double *gx = S.f[Star::GX], *gy = S.f[Star::GY], *gz = S.f[Star::GZ];
    for (std::size_t i = 0; i < S.n; ++i) {
      const double qi = q[i];
      if (!(qi > 1e-12)) return false;
      const Vec3 g(gx[i], gy[i], gz[i]);
      const double f = fq[i];
      F += f;
      gF = gF + (-expo * f) * g;
      qsum += qi;
      gS = gS + qi * g;
      if (qi < qmin) {
        qmin = qi;
        gM = qi * g;
      }
    }
    return true;
  }

  // A trial position y: false if a tet's q falls below q_floor (or to it when strict) or
  // degenerates, or the objective reaches F_ceiling.
  bool eval_trial(Star& S, const Vec3& y, double q_floor, bool strict, double F_ceiling, double& F, double& qmin,
                  double& qsum) const {
    star_q(S, y);
    const double* q = S.f[Star::Q];
    qmin = 1e300;
    for (std::size_t i = 0; i < S.n; ++i) qmin = std::min(qmin, q[i]);
    if (!(qmin > 1e-12) || qmin < q_floor || (strict && qmin == q_floor)) return false;
    star_inv_pow(S);
    const double* fq = S.f[Star::FQ];
    F = 0;
    qsum = 0;
    for (std::size_t i = 0; i < S.n; ++i) {
      F += fq[i];
      qsum += q[i];
    }
    return F < F_ceiling;
  }

  Vec3 normal(int32_t a) const {
    Vec3 n(0, 0, 0);
    for (int64_t k = foff[a]; k < foff[a + 1]; ++k) {
      const int32_t* f = &m.faces[3 * std::size_t(finc[k])];
      n = n + cross(p(f[1]) - p(f[0]), p(f[2]) - p(f[0]));
    }
    return n;
  }

  // The indicator's zero on the segment x - s n, x + s n (false without a sign change), by
  // Indicator::segment_zero.
  bool project(const Vec3& x, const Vec3& n, double s, Vec3& out) const {
    const double v0 = obj.value(x);
    if (v0 == 0) { out = x; return true; }
    // search only on the side where the sign changes: towards outside if x is inside
    const Vec3 far = v0 < 0 ? x + s * n : x - s * n;
    const double vf = obj.value(far);
    Vec3 a, b;
    double fa, fb;
    if (v0 < 0 && vf > 0) { a = x; b = far; fa = v0; fb = vf; }
    else if (v0 > 0 && vf < 0) { a = far; b = x; fa = vf; fb = v0; }
    else {
      const Vec3 other = v0 < 0 ? x - s * n : x + s * n;
      const double vo = obj.value(other);
      if (v0 < 0 && vo > 0) { a = x; b = other; fa = v0; fb = vo; }
      else if (v0 > 0 && vo < 0) { a = other; b = x; fa = vo; fb = v0; }
      else return false;
    }
    const Vec3 d = b - a;
    const double t = obj.segment_zero(a, b, fa, fb);
    out = a + t * d;
    return true;
  }

  // one node, at time stamp `now`: up to `steps` steps along the constrained descent direction
  // with backtracking; returns the number of accepted moves
  int relax(int32_t a, int steps, int32_t now, bool rescue, Scratch& sc) {
    const int32_t node = act[a];
    const uint8_t c = cons[node];
    const bool surf = c & NODE_SURFACE;
    const int nbox = __builtin_popcount(c & NODE_BOX_BITS);
    if (nbox >= 3 || (surf && nbox >= 2)) return 0;
    // skip when nothing around the node changed since it last failed to move
    // (exact in the rescue sweeps: there the outcome depends only on the positions of the star,
    // and every move wakes the neighbours)
    const int32_t idle = rescue ? rescue_idle_at[a] : idle_at[a];
    if (idle >= 0 && idle > woken_at[node].load(std::memory_order_relaxed)) return 0;
    if (!rescue && qlast[a] >= QUIET_Q) return 0;
    Vec3 x = p(node);
    const Vec3 p0 = x;
    // gather the incident tets
    Star& S = sc.star;
    S.resize(std::size_t(toff[a + 1] - toff[a]));
    {
      double *ux = S.f[Star::UX], *uy = S.f[Star::UY], *uz = S.f[Star::UZ];
      double *vx = S.f[Star::VX], *vy = S.f[Star::VY], *vz = S.f[Star::VZ];
      double *wx = S.f[Star::WX], *wy = S.f[Star::WY], *wz = S.f[Star::WZ];
      const double* P = m.points.data();
      // memory bound (random reads): issue the reads of all the star's tets, then of their
      // vertices, before the first use
      for (int64_t k = toff[a]; k < toff[a + 1]; ++k) __builtin_prefetch(&m.tets[4 * std::size_t(tinc[k])]);
      for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
        const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
        for (int j = 0; j < 4; ++j) __builtin_prefetch(P + 3 * std::size_t(v[j]));
      }
      for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
        const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
        int j = 0;
        while (v[j] != node) ++j;
        const int* e = EVEN[j];
        const double *pu = P + 3 * std::size_t(v[e[1]]), *pv = P + 3 * std::size_t(v[e[2]]), *pw = P + 3 * std::size_t(v[e[3]]);
        const std::size_t i = std::size_t(k - toff[a]);
        ux[i] = pu[0]; uy[i] = pu[1]; uz[i] = pu[2];
        vx[i] = pv[0]; vy[i] = pv[1]; vz[i] = pv[2];
        wx[i] = pw[0]; wy[i] = pw[1]; wz[i] = pw[2];
      }
    }
    const double L2 = star_prepare(S, x);
    const double L = std::sqrt(L2);
    if (!(L > 0) || !(L2 < 1e300)) return 0;
    int plane_axis = -1;
    double plane_value = 0;
    if (surf && nbox == 1) {
      plane_axis = __builtin_ctz(c & NODE_BOX_BITS) / 2;
      plane_value = x[plane_axis];
    }
    int moves = 0;
    for (int it = 0; it < steps; ++it) {
      double F0, s0, q0;
      Vec3 gF, gS, gM;
      if (!eval_grad(S, x, F0, gF, s0, gS, q0, gM)) break;
      if (rescue && q0 >= RESCUE_Q) break;
      if (it == 0) qlast[a] = float(q0);
      // the subspace the constraints allow: an orthogonal projector P
      Vec3 n(0, 0, 0), t(0, 0, 0);
      int mode = 0;  // 0 free or box axes zeroed, 1 tangent plane of n, 2 line along t
      if (surf) {
        n = normal(a);
        const double nl = norm(n);
        if (!(nl > 0)) break;
        n = (1.0 / nl) * n;
        mode = 1;
        if (plane_axis >= 0) {
          // on surface ∩ box face: along the curve, re-projected within the plane
          Vec3 e(0, 0, 0);
          e[plane_axis] = 1;
          t = cross(n, e);
          const double tl = norm(t);
          if (!(tl > 1e-6)) break;
          t = (1.0 / tl) * t;
          t[plane_axis] = 0;
          n = cross(e, t);
          n[plane_axis] = 0;
          mode = 2;
        }
      }
      auto P = [&](Vec3 g) {
        if (mode == 1) return g - dot(g, n) * n;
        if (mode == 2) return dot(g, t) * t;
        for (int ax = 0; ax < 3; ++ax)
          if (c & (3u << (2 * ax))) g[ax] = 0;
        return g;
      };
      const Vec3 gF3 = gF, gS3 = gS, gM3 = gM;
      gF = P(gF);
      gS = P(gS);
      gM = P(gM);
      Vec3 d;
      if (!direction(gF, gS, gM, !rescue, P, d)) break;
      bool accepted = false;
      double step = rescue ? MAX_STEP * L : std::min(step0[a], MAX_STEP * L);
      double shrink = 0.5;
      for (int bt = 0; bt < LINE_STEPS && !accepted && (rescue || step >= MIN_STEP * L); ++bt, step *= shrink) {
        shrink = 0.5;
        Vec3 y = x + step * d;
        if (surf) {
          Vec3 z;
          if (!project(y, n, std::max(2.0 * step, 0.05 * L), z)) continue;
          y = z;
          if (plane_axis >= 0) y[plane_axis] = plane_value;
          // the projected chord: once it no longer descends (or leaves the half-spaces of the
          // sum and the minimum of q) to first order, shorter steps will not either
          const Vec3 e = y - x;
          if (!(dot(e, gF3) < 0) || dot(e, gM3) < 0 || (!rescue && dot(e, gS3) < 0)) {
            if (bt >= CHORD_TRIALS) break;
          }
        }
        // the paper's rule (P decreases, min q kept) and the sum of q kept; in rescue sweeps over
        // nodes of slivers, the local min must rise instead
        double F1 = -1, q1, s1;
        if (!eval_trial(S, y, q0, rescue, F0, F1, q1, s1)) {
          // P rose: next trial at the minimum of P's quadratic model along this one (value and
          // slope at x, value here), kept within [0.1, 0.5] of this step
          const double gd = dot(y - x, gF3);
          if (F1 >= F0 && gd < 0) shrink = std::min(0.5, std::max(0.1, -gd / (2 * (F1 - F0 - gd))));
          continue;
        }
        if (!rescue && s1 < s0) continue;
        x = y;
        accepted = true;
        step0[a] = 2.0 * step;
      }
      if (!accepted) {
        step0[a] = std::max(step, 1e-3 * L);
        break;
      }
      m.points[3 * node] = x.x;
      m.points[3 * node + 1] = x.y;
      m.points[3 * node + 2] = x.z;
      ++moves;
    }
    // a node that barely moved neither wakes its neighbours nor stays awake itself
    const Vec3 d0 = x - p0;
    if (moves && (rescue || dot(d0, d0) > IDLE_MOVE * IDLE_MOVE * L2)) {
      for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
        const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
        for (int j = 0; j < 4; ++j) woken_at[v[j]].store(now, std::memory_order_relaxed);
      }
    } else {
      (rescue ? rescue_idle_at : idle_at)[a] = now;
    }
    return moves;
  }

  // The unit descent direction: -gF, turned into the half-spaces dot(d, gS) >= 0 (when keep_sum)
  // and dot(d, gM) >= 0 if it leaves them (gradients already projected into the allowed
  // subspace). false when no direction descends and keeps both to first order.
  template <class Proj>
  static bool direction(const Vec3& gF, const Vec3& gS, const Vec3& gM, bool keep_sum, Proj&& P, Vec3& d) {
    const double mu = TURN_MARGIN;
    const double fl = norm(gF);
    if (!(fl > 0) || !std::isfinite(fl)) return false;
    const Vec3 d0 = (-1.0 / fl) * gF;
    const double sl = keep_sum ? norm(gS) : 0.0, ml = norm(gM);
    const Vec3 us = sl > 0 ? (1.0 / sl) * gS : Vec3(0, 0, 0);
    const Vec3 um = ml > 0 ? (1.0 / ml) * gM : Vec3(0, 0, 0);
    const double need_s = sl > 0 ? 0.99 * mu : 0.0, need_m = ml > 0 ? 0.99 * mu : 0.0;
    auto ok = [&](const Vec3& e) {
      return dot(e, us) >= need_s && dot(e, um) >= need_m && dot(e, gF) < 0;
    };
    // e turned towards the unit normal u until their cosine is mu
    auto turn = [&](const Vec3& e, const Vec3& u) {
      Vec3 r = e - dot(e, u) * u;
      const double rl = norm(r);
      if (!(rl > 1e-12)) return Vec3(0, 0, 0);
      return (std::sqrt(1 - mu * mu) / rl) * r + mu * u;
    };
    if (ok(d0)) {
      d = d0;
      return true;
    }
    if (sl > 0 && dot(d0, us) < need_s) {
      const Vec3 e = turn(d0, us);
      if (ok(e)) { d = e; return true; }
    }
    if (ml > 0 && dot(d0, um) < need_m) {
      const Vec3 e = turn(d0, um);
      if (ok(e)) { d = e; return true; }
    }
    if (sl > 0 && ml > 0) {
      // both: along the intersection line of the two planes, on d0's side, tilted into both
      Vec3 cl = P(cross(us, um));
      const double cn = norm(cl);
      if (cn > 1e-9) {
        cl = (1.0 / cn) * cl;
        Vec3 e = dot(d0, cl) >= 0 ? cl : -1.0 * cl;
        // e + k (us + um): cosines k (1 + c) / |.| with c = us.um
        const double cc = dot(us, um), k = mu / std::sqrt(std::max(1e-12, (1 + cc) * (1 + cc) - 2 * (1 + cc) * mu * mu));
        e = e + k * (us + um);
        e = (1.0 / norm(e)) * e;
        if (ok(e)) { d = e; return true; }
      }
    }
    return false;
  }
};

}  // namespace

void smooth(TetMesh& mesh, const Indicator& obj, const Box& box, const MeshOptions& opt,
            const Progress& progress) {
  const auto t0 = Clock::now();
  const int threads = thread_count(opt.threads);
  const std::size_t n = mesh.n_points(), nt = mesh.n_tets();
  if (opt.smooth_iterations <= 0 || nt == 0) {
    mesh.timings_s["smooth"] = 0;
    mesh.info["smooth_nodes"] = 0;
    mesh.info["smooth_moves"] = 0;
    return;
  }
  Smoother s{mesh, obj, opt.smooth_exponent, {}, {}, {}, {}, {}, {}, {}, {}, {}, {}, {}};
  progress("smooth", 0.0);

  // constraints: exact box planes, interface triangles
  s.cons.assign(n, 0);
  const double planes[6] = {box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z};
  for (std::size_t i = 0; i < n; ++i)
    for (int f = 0; f < 6; ++f)
      if (mesh.points[3 * i + f / 2] == planes[f]) s.cons[i] |= uint8_t(1u << f);
  const std::size_t nf = mesh.face_patch.size();
  for (std::size_t f = 0; f < nf; ++f)
    if (mesh.face_patch[f] == PATCH_INTERFACE)
      for (int j = 0; j < 3; ++j) s.cons[mesh.faces[3 * f + j]] |= NODE_SURFACE;

  // active nodes: those of a tet that is not an unsplit BCC tet
  std::vector<uint8_t> active(n, 0);
  {
    std::vector<std::atomic<uint8_t>> flag(n);
    for (auto& f : flag) f.store(0, std::memory_order_relaxed);
    parallel_for(nt, threads, [&](std::size_t b, std::size_t e) {
      // (a tet whose nodes are all flagged already cannot change anything: the flags are only set)
      auto open = [&](std::size_t t) {
        const int32_t* v = &mesh.tets[4 * t];
        return !(flag[v[0]].load(std::memory_order_relaxed) & flag[v[1]].load(std::memory_order_relaxed) &
                 flag[v[2]].load(std::memory_order_relaxed) & flag[v[3]].load(std::memory_order_relaxed));
      };
      for_quality(mesh, b, e, open, [&](std::size_t t, double q) {
        if (q < BCC_Q)
          for (int j = 0; j < 4; ++j) flag[mesh.tets[4 * t + j]].store(1, std::memory_order_relaxed);
      });
    });
    for (std::size_t i = 0; i < n; ++i) active[i] = flag[i].load(std::memory_order_relaxed);
  }
  std::vector<int32_t> aid(n, -1);
  for (std::size_t i = 0; i < n; ++i) {
    const uint8_t c = s.cons[i];
    const int nbox = __builtin_popcount(c & NODE_BOX_BITS);
    if (!active[i] || nbox >= 3 || ((c & NODE_SURFACE) && nbox >= 2)) continue;
    aid[i] = int32_t(s.act.size());
    s.act.push_back(int32_t(i));
  }
  const std::size_t na = s.act.size();
  // incidence CSR of active nodes, each list in ascending tet order: per chunk of tets and node a
  // count, the counts turned into each chunk's first slot in the node's list, then every chunk
  // fills its own slots (the same arrays for any thread count)
  {
    const std::size_t nk = std::max<std::size_t>(1, std::min<std::size_t>(std::size_t(threads), nt >> 16));
    std::vector<std::vector<int32_t>> pos(nk, std::vector<int32_t>(na, 0));
    auto chunk = [&](std::size_t k, auto&& fn) {
      for (std::size_t t = nt * k / nk, e = nt * (k + 1) / nk; t < e; ++t)
        for (int j = 0; j < 4; ++j) {
          const int32_t a = aid[mesh.tets[4 * t + j]];
          if (a >= 0) fn(a, t);
        }
    };
    run_tasks(int(nk), [&](int k) { chunk(std::size_t(k), [&](int32_t a, std::size_t) { ++pos[k][a]; }); });
    s.toff.assign(na + 1, 0);
    for (std::size_t a = 0; a < na; ++a) {
      int32_t o = 0;
      for (std::size_t k = 0; k < nk; ++k) {
        const int32_t c = pos[k][a];
        pos[k][a] = o;
        o += c;
      }
      s.toff[a + 1] = s.toff[a] + o;
    }
    s.tinc.resize(std::size_t(s.toff[na]));
    run_tasks(int(nk), [&](int k) {
      chunk(std::size_t(k), [&](int32_t a, std::size_t t) { s.tinc[std::size_t(s.toff[a] + pos[k][a]++)] = int32_t(t); });
    });
  }
  s.foff.assign(na + 1, 0);
  for (std::size_t f = 0; f < nf; ++f)
    if (mesh.face_patch[f] == PATCH_INTERFACE)
      for (int j = 0; j < 3; ++j) {
        const int32_t a = aid[mesh.faces[3 * f + j]];
        if (a >= 0) ++s.foff[a + 1];
      }
  for (std::size_t a = 0; a < na; ++a) s.foff[a + 1] += s.foff[a];
  s.finc.resize(s.foff[na]);
  {
    std::vector<int64_t> pos(s.foff.begin(), s.foff.end() - 1);
    for (std::size_t f = 0; f < nf; ++f)
      if (mesh.face_patch[f] == PATCH_INTERFACE)
        for (int j = 0; j < 3; ++j) {
          const int32_t a = aid[mesh.faces[3 * f + j]];
          if (a >= 0) s.finc[pos[a]++] = int32_t(f);
        }
  }
  // greedy colouring: no two active nodes of one colour share a tet (the colours also stored per
  // node, so that a neighbour's colour is one look-up)
  std::vector<int32_t> colour(na, -1), node_colour(n, -1);
  int ncol = 0;
  {
    // colours of the neighbours: a bit mask for the first 64, a list beyond (rare)
    std::vector<uint8_t> used;
    for (std::size_t a = 0; a < na; ++a) {
      // (memory bound: the tets of the node after next, and the vertices of the next one's, are
      // read ahead)
      if (a + 2 < na)
        for (int64_t k = s.toff[a + 2]; k < s.toff[a + 3]; ++k) __builtin_prefetch(&mesh.tets[4 * std::size_t(s.tinc[k])]);
      if (a + 1 < na)
        for (int64_t k = s.toff[a + 1]; k < s.toff[a + 2]; ++k) {
          const int32_t* v = &mesh.tets[4 * std::size_t(s.tinc[k])];
          for (int j = 0; j < 4; ++j) __builtin_prefetch(&node_colour[v[j]]);
        }
      uint64_t mask = 0;
      bool many = false;
      for (int64_t k = s.toff[a]; k < s.toff[a + 1]; ++k) {
        const int32_t* v = &mesh.tets[4 * std::size_t(s.tinc[k])];
        for (int j = 0; j < 4; ++j) {
          const int32_t cb = node_colour[v[j]];
          if (cb < 0) continue;
          if (cb < 64) mask |= uint64_t(1) << cb;
          else many = true;
        }
      }
      int c = 0;
      if (~mask) {
        c = __builtin_ctzll(~mask);
      } else {
        used.assign(ncol + 1, 0);
        if (many)
          for (int64_t k = s.toff[a]; k < s.toff[a + 1]; ++k) {
            const int32_t* v = &mesh.tets[4 * std::size_t(s.tinc[k])];
            for (int j = 0; j < 4; ++j)
              if (node_colour[v[j]] >= 64) used[node_colour[v[j]]] = 1;
          }
        c = 64;
        while (used[c]) ++c;
      }
      colour[a] = c;
      node_colour[s.act[a]] = c;
      ncol = std::max(ncol, c + 1);
    }
  }
  std::vector<std::vector<int32_t>> by_colour(ncol);
  for (std::size_t a = 0; a < na; ++a) by_colour[colour[a]].push_back(int32_t(a));

  mesh.timings_s["smooth_setup"] = std::chrono::duration<double>(Clock::now() - t0).count();
  s.woken_at = std::vector<std::atomic<int32_t>>(n);
  for (auto& w : s.woken_at) w.store(0, std::memory_order_relaxed);
  s.idle_at.assign(na, -1);
  s.rescue_idle_at.assign(na, -1);
  s.step0.assign(na, 1e300);
  s.qlast.assign(na, 0.f);
  std::atomic<long long> moves(0);
  const int sweeps = opt.smooth_iterations;
  for (int it = 0; it < sweeps; ++it) {
    for (int c = 0; c < ncol; ++c) {
      const auto& nodes = by_colour[c];
      const int32_t now = int32_t(it * ncol + c + 1);
      for_each_node(nodes.size(), threads, [&](std::size_t k, Scratch& sc) {
        if (s.relax(nodes[k], 1, now, false, sc)) moves.fetch_add(1, std::memory_order_relaxed);
      });
    }
    progress("smooth", double(it + 1) / (sweeps + RESCUE_SWEEPS));
  }
  // rescue sweeps: the active nodes of tets below RESCUE_Q, by colour
  std::vector<std::vector<int32_t>> rescue(ncol);
  {
    std::vector<std::atomic<uint8_t>> bad(na);
    for (auto& f : bad) f.store(0, std::memory_order_relaxed);
    parallel_for(nt, threads, [&](std::size_t b, std::size_t e) {
      for_quality(mesh, b, e, [](std::size_t) { return true; }, [&](std::size_t t, double q) {
        if (q >= RESCUE_Q) return;
        const int32_t* v = &mesh.tets[4 * t];
        for (int j = 0; j < 4; ++j)
          if (aid[v[j]] >= 0) bad[aid[v[j]]].store(1, std::memory_order_relaxed);
      });
    });
    for (std::size_t a = 0; a < na; ++a)
      if (bad[a].load(std::memory_order_relaxed)) rescue[colour[a]].push_back(int32_t(a));
  }
  for (int it = 0; it < RESCUE_SWEEPS; ++it) {
    for (int c = 0; c < ncol; ++c) {
      const auto& nodes = rescue[c];
      const int32_t now = int32_t((sweeps + it) * ncol + c + 1);
      for_each_node(nodes.size(), threads, [&](std::size_t k, Scratch& sc) {
        const int mv = s.relax(nodes[k], 4, now, true, sc);
        if (mv) moves.fetch_add(mv, std::memory_order_relaxed);
      });
    }
    progress("smooth", double(sweeps + it + 1) / (sweeps + RESCUE_SWEEPS));
  }
  mesh.info["smooth_nodes"] = double(na);
  mesh.info["smooth_moves"] = double(moves.load());
  mesh.info["smooth_colours"] = double(ncol);
  mesh.timings_s["smooth"] = std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace bcc
