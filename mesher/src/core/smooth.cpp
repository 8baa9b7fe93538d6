// Optimization-based smoothing, paper §3.4 (Eq. 2), node by node with backtracking line search
// along the finite-difference gradient of the node's local objective, in the subspace its
// constraints allow.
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

// q of the tet (x, u, v, w) and its gradient with respect to x; (x, u, v, w) must be an even
// permutation of a positively oriented tet, so that V = -dot(x - u, (v - u) x (w - u)) / 6.
// q = 9 (r/R)^2 = 46656 V^4 / (A^2 s), with A the total face area and s the product formula
// of the circumradius (24 V R = sqrt(s)). Returns 0 (grad untouched) when degenerate/inverted.
inline double tet_q_grad(const Vec3& x, const Vec3& u, const Vec3& v, const Vec3& w, Vec3* grad_lnq) {
  const Vec3 n = cross(v - u, w - u);
  const double V = -dot(x - u, n) / 6.0;
  if (!(V > 0)) return 0.0;
  const Vec3 xu = u - x, xv = v - x, xw = w - x;
  const Vec3 N1 = cross(xu, xv), N2 = cross(xv, xw), N3 = cross(xw, xu);
  const double a1 = norm(N1), a2 = norm(N2), a3 = norm(N3), a0 = norm(n);
  const double A = 0.5 * (a0 + a1 + a2 + a3);
  const double eu = norm(xu), ev = norm(xv), ew = norm(xw);
  const double Lu = norm(w - v), Lv = norm(u - w), Lw = norm(v - u);
  const double p1 = eu * Lu, p2 = ev * Lv, p3 = ew * Lw;
  const double A1 = p1 + p2 + p3, A2 = p1 + p2 - p3, A3 = p1 - p2 + p3, A4 = -p1 + p2 + p3;
  const double s = A1 * A2 * A3 * A4;
  if (!(s > 0) || !(A > 0)) return 0.0;
  const double q = 46656.0 * V * V * V * V / (A * A * s);
  if (grad_lnq) {
    const Vec3 gV = (-1.0 / 6.0) * n;
    Vec3 gA(0, 0, 0);
    // triangle (x, p, r) with N = (p - x) x (r - x): grad A = 1/2 (p - r) x N/|N|
    if (a1 > 0) gA = gA + (0.5 / a1) * cross(u - v, N1);
    if (a2 > 0) gA = gA + (0.5 / a2) * cross(v - w, N2);
    if (a3 > 0) gA = gA + (0.5 / a3) * cross(w - u, N3);
    const double d1 = A2 * A3 * A4 + A1 * A3 * A4 + A1 * A2 * A4 - A1 * A2 * A3;
    const double d2 = A2 * A3 * A4 + A1 * A3 * A4 - A1 * A2 * A4 + A1 * A2 * A3;
    const double d3 = A2 * A3 * A4 - A1 * A3 * A4 + A1 * A2 * A4 + A1 * A2 * A3;
    Vec3 gs(0, 0, 0);
    if (eu > 0) gs = gs + (-d1 * Lu / eu) * xu;
    if (ev > 0) gs = gs + (-d2 * Lv / ev) * xv;
    if (ew > 0) gs = gs + (-d3 * Lw / ew) * xw;
    *grad_lnq = (4.0 / V) * gV - (2.0 / A) * gA - (1.0 / s) * gs;
  }
  return q;
}

// even permutations bringing local vertex j to the front
constexpr int EVEN[4][4] = {{0, 1, 2, 3}, {1, 0, 3, 2}, {2, 3, 0, 1}, {3, 2, 1, 0}};

struct Smoother {
  TetMesh& m;
  const Indicator& obj;
  double expo;
  std::vector<uint8_t> cons;          // constraint bits per node (conform.hpp)
  std::vector<int32_t> act;           // active nodes
  std::vector<int64_t> toff;          // CSR over act: incident tets
  std::vector<int32_t> tinc;
  std::vector<int64_t> foff;          // CSR over act: incident interface faces
  std::vector<int32_t> finc;
  std::vector<int32_t> moved_at;      // per node: time stamp of its last move (0 never)
  std::vector<int32_t> idle_at;       // per active node: time stamp of its last refused relax
  std::vector<double> step0;          // per active node: length of the next first trial step

  Vec3 p(int32_t i) const { return {m.points[3 * i], m.points[3 * i + 1], m.points[3 * i + 2]}; }

  double inv_pow(double q) const { return expo == 3.0 ? 1.0 / (q * q * q) : std::pow(q, -expo); }

  // local objective F = sum q^-m, min q and sum q of the tets of active node a with the node at
  // x; grad (if given) = dF/dx. false if a tet degenerates or inverts.
  bool eval(int32_t a, int32_t node, const Vec3& x, double& F, double& qmin, double& qsum, Vec3* grad) const {
    F = 0;
    qsum = 0;
    qmin = 1e300;
    if (grad) *grad = Vec3(0, 0, 0);
    for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
      const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
      int j = 0;
      while (v[j] != node) ++j;
      const int* e = EVEN[j];
      Vec3 g;
      const double q = tet_q_grad(x, p(v[e[1]]), p(v[e[2]]), p(v[e[3]]), grad ? &g : nullptr);
      if (!(q > 1e-12)) return false;
      const double f = inv_pow(q);
      qmin = std::min(qmin, q);
      qsum += q;
      F += f;
      if (grad) *grad = *grad + (-expo * f) * g;
    }
    return true;
  }

  Vec3 normal(int32_t a) const {
    Vec3 n(0, 0, 0);
    for (int64_t k = foff[a]; k < foff[a + 1]; ++k) {
      const int32_t* f = &m.faces[3 * std::size_t(finc[k])];
      n = n + cross(p(f[1]) - p(f[0]), p(f[2]) - p(f[0]));
    }
    return n;
  }

  // bisection of the indicator on the segment x - s n, x + s n; false without a sign change
  bool project(const Vec3& x, const Vec3& n, double s, Vec3& out) const {
    const double v0 = obj.value(x);
    if (v0 == 0) { out = x; return true; }
    // search only on the side where the sign changes: towards outside if x is inside
    const Vec3 far = v0 < 0 ? x + s * n : x - s * n;
    const double vf = obj.value(far);
    Vec3 a, b;
    if (v0 < 0 && vf > 0) { a = x; b = far; }
    else if (v0 > 0 && vf < 0) { a = far; b = x; }
    else {
      const Vec3 other = v0 < 0 ? x - s * n : x + s * n;
      const double vo = obj.value(other);
      if (v0 < 0 && vo > 0) { a = x; b = other; }
      else if (v0 > 0 && vo < 0) { a = other; b = x; }
      else return false;
    }
    const Vec3 d = b - a;
    double lo = 0, hi = 1;
    for (int k = 0; k < BISECTION_STEPS; ++k) {
      const double mid = 0.5 * (lo + hi);
      const double v = obj.value(a + mid * d);
      if (v < 0) lo = mid;
      else if (v > 0) hi = mid;
      else { lo = hi = mid; break; }
    }
    out = a + (0.5 * (lo + hi)) * d;
    return true;
  }

  // one node, at time stamp `now`: up to `steps` steps along the constrained negative gradient
  // with backtracking; returns the number of accepted moves
  int relax(int32_t a, int steps, int32_t now) {
    const int32_t node = act[a];
    const uint8_t c = cons[node];
    const bool surf = c & NODE_SURFACE;
    const int nbox = __builtin_popcount(c & NODE_BOX_BITS);
    if (nbox >= 3 || (surf && nbox >= 2)) return 0;
    Vec3 x = p(node);
    int plane_axis = -1;
    double plane_value = 0;
    if (surf && nbox == 1) {
      const int f = __builtin_ctz(c & NODE_BOX_BITS);
      plane_axis = f / 2;
      plane_value = x[plane_axis];
    }
    // skip when nothing around the node changed since it last failed to move
    double L = 1e300;
    int32_t last = moved_at[node];
    for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
      const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
      for (int j = 0; j < 4; ++j)
        if (v[j] != node) {
          L = std::min(L, norm(p(v[j]) - x));
          last = std::max(last, moved_at[v[j]]);
        }
    }
    if (idle_at[a] > last) return 0;
    if (!(L > 0) || L == 1e300) return 0;
    double F0, q0, s0;
    Vec3 g;
    if (!eval(a, node, x, F0, q0, s0, &g)) return 0;
    int moves = 0;
    for (int it = 0; it < steps; ++it) {
      Vec3 n;
      if (surf) {
        n = normal(a);
        const double nl = norm(n);
        if (!(nl > 0)) break;
        n = (1.0 / nl) * n;
        if (plane_axis >= 0) {
          // on surface ∩ box face: along the curve, re-projected within the plane
          Vec3 e(0, 0, 0);
          e[plane_axis] = 1;
          Vec3 t = cross(n, e);
          const double tl = norm(t);
          if (!(tl > 1e-6)) break;
          t = (1.0 / tl) * t;
          g = dot(g, t) * t;
          g[plane_axis] = 0;
          n = cross(e, t);
          n[plane_axis] = 0;
        } else {
          g = g - dot(g, n) * n;
        }
      } else {
        for (int ax = 0; ax < 3; ++ax)
          if (c & (3u << (2 * ax))) g[ax] = 0;
      }
      const double gl = norm(g);
      if (!(gl > 0) || !std::isfinite(gl)) break;
      const Vec3 d = (-1.0 / gl) * g;
      bool accepted = false;
      double step = std::min(step0[a], 0.3 * L);
      for (int bt = 0; bt < 10 && !accepted; ++bt, step *= 0.5) {
        Vec3 y = x + step * d;
        if (surf) {
          Vec3 z;
          if (!project(y, n, std::max(2.0 * step, 0.05 * L), z)) continue;
          y = z;
          if (plane_axis >= 0) y[plane_axis] = plane_value;
        }
        double F1, q1, s1;
        Vec3 g1;
        if (!eval(a, node, y, F1, q1, s1, &g1)) continue;
        if (q1 < q0 || !(F1 < F0) || s1 < s0) continue;
        x = y;
        F0 = F1;
        q0 = q1;
        s0 = s1;
        g = g1;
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
    if (moves) moved_at[node] = now;
    else idle_at[a] = now;
    return moves;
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
  Smoother s{mesh, obj, opt.smooth_exponent, {}, {}, {}, {}, {}, {}, {}, {}, {}};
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
    std::vector<uint8_t> low(nt, 0);
    parallel_for(nt, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t t = b; t < e; ++t) {
        const int32_t* v = &mesh.tets[4 * t];
        low[t] = tet_quality(s.p(v[0]), s.p(v[1]), s.p(v[2]), s.p(v[3])) < BCC_Q;
      }
    });
    for (std::size_t t = 0; t < nt; ++t)
      if (low[t])
        for (int j = 0; j < 4; ++j) active[mesh.tets[4 * t + j]] = 1;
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
  // incidence CSR of active nodes
  s.toff.assign(na + 1, 0);
  for (std::size_t t = 0; t < nt; ++t)
    for (int j = 0; j < 4; ++j) {
      const int32_t a = aid[mesh.tets[4 * t + j]];
      if (a >= 0) ++s.toff[a + 1];
    }
  for (std::size_t a = 0; a < na; ++a) s.toff[a + 1] += s.toff[a];
  s.tinc.resize(s.toff[na]);
  {
    std::vector<int64_t> pos(s.toff.begin(), s.toff.end() - 1);
    for (std::size_t t = 0; t < nt; ++t)
      for (int j = 0; j < 4; ++j) {
        const int32_t a = aid[mesh.tets[4 * t + j]];
        if (a >= 0) s.tinc[pos[a]++] = int32_t(t);
      }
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
  // greedy colouring: no two active nodes of one colour share a tet
  std::vector<int32_t> colour(na, -1);
  int ncol = 0;
  {
    std::vector<uint8_t> used;
    for (std::size_t a = 0; a < na; ++a) {
      used.assign(ncol + 1, 0);
      for (int64_t k = s.toff[a]; k < s.toff[a + 1]; ++k) {
        const int32_t* v = &mesh.tets[4 * std::size_t(s.tinc[k])];
        for (int j = 0; j < 4; ++j) {
          const int32_t b = aid[v[j]];
          if (b >= 0 && colour[b] >= 0) used[colour[b]] = 1;
        }
      }
      int c = 0;
      while (used[c]) ++c;
      colour[a] = c;
      ncol = std::max(ncol, c + 1);
    }
  }
  std::vector<std::vector<int32_t>> by_colour(ncol);
  for (std::size_t a = 0; a < na; ++a) by_colour[colour[a]].push_back(int32_t(a));

  s.moved_at.assign(n, 0);
  s.idle_at.assign(na, -1);
  s.step0.assign(na, 1e300);
  std::atomic<long long> moves(0);
  const int sweeps = opt.smooth_iterations;
  for (int it = 0; it < sweeps; ++it) {
    for (int c = 0; c < ncol; ++c) {
      const auto& nodes = by_colour[c];
      const int32_t now = int32_t(it * ncol + c + 1);
      parallel_for(nodes.size(), threads, [&](std::size_t b, std::size_t e) {
        long long local = 0;
        for (std::size_t k = b; k < e; ++k) local += s.relax(nodes[k], 2, now);
        moves += local;
      }, 256);
    }
    progress("smooth", double(it + 1) / sweeps);
  }
  mesh.info["smooth_nodes"] = double(na);
  mesh.info["smooth_moves"] = double(moves.load());
  mesh.info["smooth_colours"] = double(ncol);
  mesh.timings_s["smooth"] = std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace bcc
