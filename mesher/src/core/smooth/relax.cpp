// One node's move (paper §3.4, Eq. 2): a backtracking line search along the constrained descent
// direction, with the re-projection of surface nodes.
#include "smooth/smoother.hpp"

#include <algorithm>
#include <cmath>

#include "conform/conform.hpp"

namespace bcc {
namespace smoothing {

bool Smoother::eval_grad(Star& S, const Vec3& x, double& F, Vec3& gF, double& qsum, Vec3& gS, double& qmin, Vec3& gM) const {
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

bool Smoother::eval_trial(Star& S, const Vec3& y, double q_floor, bool strict, double F_ceiling, double& F, double& qmin,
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

Vec3 Smoother::normal(int32_t a) const {
  Vec3 n(0, 0, 0);
  for (int64_t k = node_faces.off[a]; k < node_faces.off[a + 1]; ++k) {
    const int32_t* f = &m.faces[3 * std::size_t(node_faces.items[k])];
    n = n + cross(p(f[1]) - p(f[0]), p(f[2]) - p(f[0]));
  }
  return n;
}

bool Smoother::project(const Vec3& x, const Vec3& n, double s, Vec3& out) const {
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

// The star of active node a (at node) into S: its tets as (x, u, v, w), even permutations of the
// tets with the node first.
void Smoother::gather_star(int32_t a, int32_t node, Star& S) const {
  S.resize(std::size_t(node_tets.off[a + 1] - node_tets.off[a]));
  double *ux = S.f[Star::UX], *uy = S.f[Star::UY], *uz = S.f[Star::UZ];
  double *vx = S.f[Star::VX], *vy = S.f[Star::VY], *vz = S.f[Star::VZ];
  double *wx = S.f[Star::WX], *wy = S.f[Star::WY], *wz = S.f[Star::WZ];
  const double* P = m.points.data();
  // memory bound (random reads): issue the reads of all the star's tets, then of their
  // vertices, before the first use
  for (int64_t k = node_tets.off[a]; k < node_tets.off[a + 1]; ++k) __builtin_prefetch(&m.tets[4 * std::size_t(node_tets.items[k])]);
  for (int64_t k = node_tets.off[a]; k < node_tets.off[a + 1]; ++k) {
    const int32_t* v = &m.tets[4 * std::size_t(node_tets.items[k])];
    for (int j = 0; j < 4; ++j) __builtin_prefetch(P + 3 * std::size_t(v[j]));
  }
  for (int64_t k = node_tets.off[a]; k < node_tets.off[a + 1]; ++k) {
    const int32_t* v = &m.tets[4 * std::size_t(node_tets.items[k])];
    int j = 0;
    while (v[j] != node) ++j;
    const int* e = EVEN[j];
    const double *pu = P + 3 * std::size_t(v[e[1]]), *pv = P + 3 * std::size_t(v[e[2]]), *pw = P + 3 * std::size_t(v[e[3]]);
    const std::size_t i = std::size_t(k - node_tets.off[a]);
    ux[i] = pu[0]; uy[i] = pu[1]; uz[i] = pu[2];
    vx[i] = pv[0]; vy[i] = pv[1]; vz[i] = pv[2];
    wx[i] = pw[0]; wy[i] = pw[1]; wz[i] = pw[2];
  }
}

// The constrained subspace of surface node a: the unit normal n of its interface triangles
// (mode 1, the tangent plane), or on a box face plane_axis also the unit tangent t of the surface
// curve in that plane (mode 2, the line along t). false when there is none.
bool Smoother::surface_frame(int32_t a, int plane_axis, Vec3& n, Vec3& t, int& mode) const {
  n = normal(a);
  const double nl = norm(n);
  if (!(nl > 0)) return false;
  n = (1.0 / nl) * n;
  mode = 1;
  if (plane_axis >= 0) {
    // on surface ∩ box face: along the curve, re-projected within the plane
    Vec3 e(0, 0, 0);
    e[plane_axis] = 1;
    t = cross(n, e);
    const double tl = norm(t);
    if (!(tl > 1e-6)) return false;
    t = (1.0 / tl) * t;
    t[plane_axis] = 0;
    n = cross(e, t);
    n[plane_axis] = 0;
    mode = 2;
  }
  return true;
}

// After relax moved node a by d0 in `moves` moves: a node that moved far enough (or at all, in the
// rescue sweeps) wakes the nodes of its tets; one that barely moved neither wakes its neighbours nor
// stays awake itself.
void Smoother::wake_or_sleep(int32_t a, int moves, const Vec3& d0, double L2, int32_t now, bool rescue) {
  if (moves && (rescue || dot(d0, d0) > IDLE_MOVE * IDLE_MOVE * L2)) {
    for (int64_t k = node_tets.off[a]; k < node_tets.off[a + 1]; ++k) {
      const int32_t* v = &m.tets[4 * std::size_t(node_tets.items[k])];
      for (int j = 0; j < 4; ++j) woken_at[v[j]].store(now, std::memory_order_relaxed);
    }
  } else {
    (rescue ? rescue_idle_at : idle_at)[a] = now;
  }
}

int Smoother::relax(int32_t a, int steps, int32_t now, bool rescue, Scratch& sc) {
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
  Star& S = sc.star;
  gather_star(a, node, S);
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
    if (surf && !surface_frame(a, plane_axis, n, t, mode)) break;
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
      if (!in_box(y)) continue;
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
  wake_or_sleep(a, moves, x - p0, L2, now, rescue);
  return moves;
}

template <class Proj>
bool Smoother::direction(const Vec3& gF, const Vec3& gS, const Vec3& gM, bool keep_sum, Proj&& P, Vec3& d) {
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


}  // namespace smoothing
}  // namespace bcc
