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
#include "smooth/smooth.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <vector>

#include "base/quality.hpp"
#include "conform/conform.hpp"
#include "parallel/incidence.hpp"
#include "parallel/parallel.hpp"
#include "smooth/smoother.hpp"

namespace bcc {
namespace {

using namespace smoothing;
using Clock = std::chrono::steady_clock;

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

// The constraint bits of every node (conform/conform.hpp): the box faces it lies on exactly, and
// NODE_SURFACE on the interface triangles.
std::vector<uint8_t> node_constraints(const TetMesh& mesh, const Box& box) {
  const std::size_t n = mesh.n_points();
  std::vector<uint8_t> cons(n, 0);
  const double planes[6] = {box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z};
  for (std::size_t i = 0; i < n; ++i)
    for (int f = 0; f < 6; ++f)
      if (mesh.points[3 * i + f / 2] == planes[f]) cons[i] |= uint8_t(1u << f);
  const std::size_t nf = mesh.face_patch.size();
  for (std::size_t f = 0; f < nf; ++f)
    if (mesh.face_patch[f] == PATCH_INTERFACE)
      for (int j = 0; j < 3; ++j) cons[mesh.faces[3 * f + j]] |= NODE_SURFACE;
  return cons;
}

// The nodes that may move, with their index among them (aid, -1 for the others): the nodes of a
// tet that is not an unsplit BCC tet, except corners, nodes on the surface and a box edge, and
// the fixed ones.
void find_active_nodes(const TetMesh& mesh, const std::vector<uint8_t>& cons,
                       const std::vector<uint8_t>* fixed, int threads, std::vector<int32_t>& act,
                       std::vector<int32_t>& aid) {
  const std::size_t n = mesh.n_points(), nt = mesh.n_tets();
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
  aid.assign(n, -1);
  for (std::size_t i = 0; i < n; ++i) {
    const uint8_t c = cons[i];
    const int nbox = __builtin_popcount(c & NODE_BOX_BITS);
    if (!active[i] || nbox >= 3 || ((c & NODE_SURFACE) && nbox >= 2) || (fixed && (*fixed)[i])) continue;
    aid[i] = int32_t(act.size());
    act.push_back(int32_t(i));
  }
}

// The active nodes of tets below RESCUE_Q, by colour: the nodes of the rescue sweeps.
std::vector<std::vector<int32_t>> rescue_nodes(const TetMesh& mesh, const std::vector<int32_t>& aid,
                                               const std::vector<int32_t>& colour, int ncol, int threads) {
  const std::size_t na = colour.size(), nt = mesh.n_tets();
  std::vector<std::vector<int32_t>> rescue(ncol);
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
  return rescue;
}

}  // namespace

void smooth(TetMesh& mesh, const Indicator& obj, const Box& box, const MeshOptions& opt,
            const Progress& progress, const std::vector<uint8_t>* fixed) {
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

  s.cons = node_constraints(mesh, box);
  s.box = box;
  const std::size_t nf = mesh.face_patch.size();
  std::vector<int32_t> aid;
  find_active_nodes(mesh, s.cons, fixed, threads, s.act, aid);
  const std::size_t na = s.act.size();
  // the tets of each active node, each list in ascending tet order (by chunks of tets), and its
  // interface faces
  const std::size_t nk = std::max<std::size_t>(1, std::min<std::size_t>(std::size_t(threads), nt >> 16));
  build_incidence(s.node_tets, na, nk, [&](std::size_t k, auto&& emit) {
    for (std::size_t t = nt * k / nk, e = nt * (k + 1) / nk; t < e; ++t)
      for (int j = 0; j < 4; ++j) {
        const int32_t a = aid[mesh.tets[4 * t + j]];
        if (a >= 0) emit(a, int32_t(t));
      }
  });
  build_incidence(s.node_faces, na, 1, [&](std::size_t, auto&& emit) {
    for (std::size_t f = 0; f < nf; ++f)
      if (mesh.face_patch[f] == PATCH_INTERFACE)
        for (int j = 0; j < 3; ++j) {
          const int32_t a = aid[mesh.faces[3 * f + j]];
          if (a >= 0) emit(a, int32_t(f));
        }
  });
  std::vector<int32_t> colour;
  const int ncol = colour_nodes(s, n, colour);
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
  const std::vector<std::vector<int32_t>> rescue = rescue_nodes(mesh, aid, colour, ncol, threads);
  for (int it = 0; it < RESCUE_SWEEPS; ++it) {
    const long long before = moves.load();
    for (int c = 0; c < ncol; ++c) {
      const auto& nodes = rescue[c];
      const int32_t now = int32_t((sweeps + it) * ncol + c + 1);
      for_each_node(nodes.size(), threads, [&](std::size_t k, Scratch& sc) {
        const int mv = s.relax(nodes[k], 4, now, true, sc);
        if (mv) moves.fetch_add(mv, std::memory_order_relaxed);
      });
    }
    // a sweep without a move leaves every rescue node asleep: the later sweeps would not move
    const bool done = moves.load() == before;
    progress("smooth", done ? 1.0 : double(sweeps + it + 1) / (sweeps + RESCUE_SWEEPS));
    if (done) break;
  }
  mesh.info["smooth_nodes"] = double(na);
  mesh.info["smooth_moves"] = double(moves.load());
  mesh.info["smooth_colours"] = double(ncol);
  mesh.timings_s["smooth"] = std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace bcc
