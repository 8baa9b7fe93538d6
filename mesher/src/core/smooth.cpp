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

  Vec3 p(int32_t i) const { return {m.points[3 * i], m.points[3 * i + 1], m.points[3 * i + 2]}; }

  // local objective and min q of the tets of active node a with the node at x
  bool eval(int32_t a, int32_t node, const Vec3& x, double& F, double& qmin) const {
    F = 0;
    qmin = 1e300;
    for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
      const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
      Vec3 q[4];
      for (int j = 0; j < 4; ++j) q[j] = v[j] == node ? x : p(v[j]);
      const double qq = tet_quality(q[0], q[1], q[2], q[3]);
      if (!(qq > 1e-12)) return false;
      qmin = std::min(qmin, qq);
      F += std::pow(qq, -expo);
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
    Vec3 a = x - s * n, b = x + s * n;
    double va = obj.value(a), vb = obj.value(b);
    if (va > 0 && vb < 0) { std::swap(a, b); std::swap(va, vb); }
    if (!(va < 0 && vb > 0)) return false;
    // keep the half that contains x's own sign change, so the point moves as little as possible
    if (v0 < 0) a = x; else b = x;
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

  // one node: up to `steps` gradient steps with backtracking; returns number of accepted moves
  int relax(int32_t a, int steps) {
    const int32_t node = act[a];
    const uint8_t c = cons[node];
    const int nbox = __builtin_popcount(c & NODE_BOX_BITS);
    const bool surf = c & NODE_SURFACE;
    if (nbox >= 3 || (surf && nbox >= 1)) return 0;
    Vec3 x = p(node);
    // local length: shortest edge from the node
    double L = 1e300;
    for (int64_t k = toff[a]; k < toff[a + 1]; ++k) {
      const int32_t* v = &m.tets[4 * std::size_t(tinc[k])];
      for (int j = 0; j < 4; ++j)
        if (v[j] != node) L = std::min(L, norm(p(v[j]) - x));
    }
    if (!(L > 0) || L == 1e300) return 0;
    double F0, q0;
    if (!eval(a, node, x, F0, q0)) return 0;
    int moves = 0;
    for (int it = 0; it < steps; ++it) {
      // free directions
      Vec3 dir[3];
      int nd = 0;
      Vec3 n;
      if (surf) {
        n = normal(a);
        const double nl = norm(n);
        if (!(nl > 0)) return moves;
        n = (1.0 / nl) * n;
        Vec3 t1 = std::fabs(n.x) < 0.6 ? cross(n, Vec3(1, 0, 0)) : cross(n, Vec3(0, 1, 0));
        t1 = (1.0 / norm(t1)) * t1;
        dir[nd++] = t1;
        dir[nd++] = cross(n, t1);
      } else {
        for (int ax = 0; ax < 3; ++ax)
          if (!(c & (3u << (2 * ax)))) {
            Vec3 e(0, 0, 0);
            e[ax] = 1;
            dir[nd++] = e;
          }
      }
      if (nd == 0) return moves;
      const double h = 1e-4 * L;
      Vec3 g(0, 0, 0);
      for (int k = 0; k < nd; ++k) {
        double Fp, Fm, qq;
        const bool okp = eval(a, node, x + h * dir[k], Fp, qq);
        const bool okm = eval(a, node, x - h * dir[k], Fm, qq);
        double dk;
        if (okp && okm) dk = (Fp - Fm) / (2 * h);
        else if (okp) dk = (Fp - F0) / h;
        else if (okm) dk = (F0 - Fm) / h;
        else dk = 0;
        g = g + dk * dir[k];
      }
      const double gl = norm(g);
      if (!(gl > 0) || !std::isfinite(gl)) return moves;
      const Vec3 d = (-1.0 / gl) * g;
      bool accepted = false;
      double step = 0.25 * L;
      for (int bt = 0; bt < 12 && !accepted; ++bt, step *= 0.5) {
        Vec3 y = x + step * d;
        if (surf) {
          Vec3 z;
          if (!project(y, n, std::max(2.0 * step, 0.05 * L), z)) continue;
          y = z;
        }
        double F1, q1;
        if (!eval(a, node, y, F1, q1)) continue;
        if (q1 < q0 || !(F1 < F0)) continue;
        x = y;
        F0 = F1;
        q0 = q1;
        accepted = true;
      }
      if (!accepted) break;
      m.points[3 * node] = x.x;
      m.points[3 * node + 1] = x.y;
      m.points[3 * node + 2] = x.z;
      ++moves;
    }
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
  Smoother s{mesh, obj, opt.smooth_exponent, {}, {}, {}, {}, {}, {}};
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
    if (!active[i] || nbox >= 3 || ((c & NODE_SURFACE) && nbox >= 1)) continue;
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

  std::atomic<long long> moves(0);
  const int sweeps = opt.smooth_iterations;
  for (int it = 0; it < sweeps; ++it) {
    for (int c = 0; c < ncol; ++c) {
      const auto& nodes = by_colour[c];
      parallel_for(nodes.size(), threads, [&](std::size_t b, std::size_t e) {
        long long local = 0;
        for (std::size_t k = b; k < e; ++k) local += s.relax(nodes[k], 2);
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
