// Boundary conformity, paper §3.3 (pass 1 shifting §3.3.1, pass 2 splitting §3.3.2, Fig. 7).
//
// One clip routine runs once per boundary piece: the six box planes (exact crossing points; a
// plane no tet straddles costs one scan) and then the object (zeros of the indicator along the
// edges, Indicator::segment_zero). Each clip labels the nodes IN / OUT / NIO, shifts candidates
// onto their nearest crossing point in order of ascending distance when no incident tet falls
// below shift_quality (or, for the object, down to half of it when splitting would leave the
// node's tets much worse), forces a shift when a crossing point falls numerically on a vertex,
// and splits what still crosses.
#include "conform/conform.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include "conform/box_planes.hpp"
#include "conform/clipper.hpp"
#include "conform/faces.hpp"
#include "conform/pinch.hpp"
#include "conform/work.hpp"
#include "parallel/gather.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

using namespace conformity;
using Clock = std::chrono::steady_clock;

TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress) {
  const auto t0 = Clock::now();
  const int threads = thread_count(opt.threads);
  const std::size_t n0 = tmpl.n_points(), m0 = tmpl.n_tets();
  if (tmpl.node_value.size() != n0) throw InputError("template mesh: node_value has the wrong length");
  if (!tmpl.node_box.empty() && tmpl.node_box.size() != n0)
    throw InputError("template mesh: node_box has the wrong length");
  {
    std::atomic<bool> bad(false);
    parallel_for(tmpl.tets.size(), threads, [&](std::size_t b, std::size_t e) {
      bool any = false;
      for (std::size_t k = b; k < e; ++k) any |= uint32_t(tmpl.tets[k]) >= uint32_t(n0);
      if (any) bad = true;
    }, 1 << 16);
    if (bad) throw InputError("template mesh: tet node id out of range");
  }

  Work w;
  w.P = std::move(tmpl.points);
  w.T = std::move(tmpl.tets);
  w.val = std::move(tmpl.node_value);
  w.flag.assign(n0, 0);
  if (!tmpl.node_box.empty())
    for (std::size_t i = 0; i < n0; ++i) w.flag[i] = tmpl.node_box[i] & NODE_BOX_BITS;
  w.R.reserve(m0 + m0 / 4);  // room for the pieces (pages never written are never resident)
  w.R.assign(m0, 0);
  {
    std::vector<uint8_t>().swap(tmpl.node_box);
    std::vector<int8_t>().swap(tmpl.tet_level);
  }
  // nodes flagged on a box face lie exactly on it
  const double planes[6] = {box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z};
  for (std::size_t i = 0; i < n0; ++i)
    if (w.flag[i])
      for (int f = 0; f < 6; ++f)
        if (w.flag[i] & (1u << f)) {
          double& x = w.P[3 * i + f / 2];
          if (x != planes[f]) { x = planes[f]; w.val[i] = std::numeric_limits<double>::quiet_NaN(); }
        }
  progress("conform", 0.0);

  Counters cnt;
  auto lap = [t = Clock::now()]() mutable {
    const auto now = Clock::now();
    const double s = std::chrono::duration<double>(now - t).count();
    t = now;
    return s;
  };
  double t_box, t_clip, t_pinch = 0, t_out;
  const int8_t keep = opt.material == Material::Inside ? 0 : (opt.material == Material::Outside ? 1 : -1);
  const bool box_clear = drop_box_margin(w, obj, box, keep, threads);
  if (!box_clear) clip_box_planes(w, cnt, box, opt, threads, progress);
  refresh_values(w, obj, threads);
  t_box = lap();
  progress("conform", 0.65);
  {
    Surface s;
    s.obj = &obj;
    // both sides are kept until pinches are undone, then the material selects
    // the pieces of the last clip are at the end of the array
    std::size_t pieces = 0;
    {
      Clipper first(w, cnt, s, opt, threads, true, true);
      first.run();
      pieces = w.nt() - first.pieces_begin();
    }  // its buffers (the pieces among them) are freed here
    t_clip = lap();
    std::vector<int32_t> changed, scope;
    // after a round, only edges with an end in `touched` can have become or stayed pinched: the
    // ends of the round's pinched edges and the nodes of every tet the round split, added or
    // relabelled (a boundary face changes only with one of its two tets)
    // Before the first round, a pinched edge has both ends on the surface: every tet with an IN
    // (OUT) node is inside (outside) after the clip, so around an edge with such an end there is no
    // interface and only the box boundary, which the plane clips left closed.
    std::vector<uint8_t> touched(w.nn());
    parallel_for(w.nn(), threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) touched[i] = (w.flag[i] & NODE_SURFACE) != 0;
    }, 1 << 16);
    // Each round splits the pinched edges whose rings no other edge of the round claims; the
    // search after the last split always runs, so a mesh that leaves the loop with pinches says so
    // (pinches_left). A round's splits can pinch a neighbouring edge; the rounds converge quickly
    // once no split node lands on the surface (off_surface_point), the cap only guards against a
    // repair that would not.
    constexpr int MAX_PINCH_ROUNDS = 16;
    for (int round = 0;; ++round) {
      // (before the first round, touched = the surface nodes and every pinched edge has both ends
      // there)
      const std::vector<uint64_t> bad = pinched_edges(w, threads, &touched, round == 0);
      if (bad.empty()) break;
      if (round == MAX_PINCH_ROUNDS) {
        cnt.pinches_left = double(bad.size());
        break;
      }
      const std::size_t p1 = w.nt(), p0 = p1 - pieces;
      cnt.pinches += double(split_edges_at_midpoints(w, bad, obj, threads, changed));
      // Re-clip only where it can change anything. Before the split nothing crosses, so the
      // crossing tets are among the changed ones; their nodes (zone) hold every shift candidate,
      // and the tets touching the zone every candidate's tets. Elsewhere a tet keeps its region,
      // except a piece of the last clip whose nodes are all on the surface: the clip labels it by
      // the indicator at its centroid, not by the side it was cut on, so those are included too.
      std::vector<uint8_t> zone(w.nn(), 0);
      for (int32_t t : changed)
        for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
      auto nio = [&](int32_t i) { const double x = w.val[i]; return !(x < 0) && !(x > 0); };
      scope = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e, std::vector<int32_t>& local) {
        for (std::size_t t = b; t < e; ++t) {
          const int32_t* v = &w.T[4 * t];
          if ((zone[v[0]] | zone[v[1]] | zone[v[2]] | zone[v[3]]) ||
              (t >= p0 && t < p1 && nio(v[0]) && nio(v[1]) && nio(v[2]) && nio(v[3])))
            local.push_back(int32_t(t));
        }
      });
      Clipper again(w, cnt, s, opt, threads, true, true);
      again.set_scope(&scope);
      again.run();
      pieces = w.nt() - again.pieces_begin();
      zone.resize(w.nn(), 1);  // the clip's new nodes
      for (uint64_t k : bad) { zone[k >> 32] = 1; zone[k & 0xffffffffu] = 1; }
      for (int32_t t : again.relabelled())
        for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
      for (std::size_t t = again.pieces_begin(); t < w.nt(); ++t)
        for (int j = 0; j < 4; ++j) zone[w.T[4 * t + j]] = 1;
      touched = std::move(zone);
      compact_gone(w, threads);
    }
    t_pinch = lap();
    if (keep >= 0) {
      // the other material's tets marked, then removed in order
      std::atomic<bool> any(false);
      parallel_for(w.nt(), threads, [&](std::size_t b, std::size_t e) {
        bool gone = false;
        for (std::size_t t = b; t < e; ++t)
          if (w.R[t] != keep) {
            w.R[t] = TET_GONE;
            gone = true;
          }
        if (gone) any = true;
      }, 1 << 16);
      if (any) compact_gone(w, threads);
    }
  }
  progress("conform", 0.9);

  // compact: only used nodes, in their original order (the used ones flagged, numbered by a
  // prefix count over chunks of nodes, then copied and the tets renumbered, on all threads)
  TetMesh out;
  {
    const std::size_t nn = w.nn(), nt4 = w.T.size();
    std::vector<int32_t> remap(nn, -1);
    int32_t next = 0;  // used nodes
    {
      std::vector<std::atomic<uint8_t>> used(nn);  // (value-initialised: zero)
      parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
        for (std::size_t k = b; k < e; ++k) used[std::size_t(w.T[k])].store(1, std::memory_order_relaxed);
      }, 1 << 16);
      const std::size_t grain = std::size_t(1) << 16, nc = std::max<std::size_t>(1, (nn + grain - 1) / grain);
      std::vector<int32_t> first(nc + 1, 0);
      parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
        for (std::size_t c = c0; c < c1; ++c) {
          int32_t k = 0;
          for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i) k += used[i].load(std::memory_order_relaxed);
          first[c + 1] = k;
        }
      }, 1);
      for (std::size_t c = 0; c < nc; ++c) first[c + 1] += first[c];
      next = first[nc];
      parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
        for (std::size_t c = c0; c < c1; ++c) {
          int32_t k = first[c];
          for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i)
            if (used[i].load(std::memory_order_relaxed)) remap[i] = k++;
        }
      }, 1);
    }
    Work c;
    c.P.resize(3 * std::size_t(next));
    c.flag.resize(next);
    parallel_for(nn, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i)
        if (remap[i] >= 0) {
          const int32_t j = remap[i];
          std::copy(&w.P[3 * i], &w.P[3 * i] + 3, &c.P[3 * std::size_t(j)]);
          c.flag[j] = w.flag[i];
          if (w.val[i] == 0) c.flag[j] |= NODE_SURFACE;
        }
    }, 1 << 15);
    parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k) w.T[k] = remap[std::size_t(w.T[k])];
    }, 1 << 16);
    c.T = std::move(w.T);
    c.R = std::move(w.R);
    w = Work();
    extract_faces(c, out, threads);
    out.points = std::move(c.P);
    out.tets = std::move(c.T);
    out.region = std::move(c.R);
    // the tets of the other material and beyond the box were written once: give their pages back
    release_tail(out.tets);
    release_tail(out.region);
  }
  out.info["nodes_shifted"] = cnt.shifted;
  out.info["nodes_shifted_over_split"] = cnt.shifted_over_split;  // of them, below shift_quality
  out.info["nodes_forced"] = cnt.forced;
  out.info["tets_split"] = cnt.split;
  out.info["split_pieces"] = cnt.pieces;
  out.info["steiner_points"] = cnt.steiner;
  out.info["centre_points"] = cnt.centre;
  out.info["crossing_edges"] = cnt.crossing;
  out.info["degenerate_pieces"] = cnt.degenerate;
  out.info["pinches_split"] = cnt.pinches;
  out.info["pinches_left"] = cnt.pinches_left;
  out.info["box_clear"] = box_clear ? 1.0 : 0.0;
  t_out = lap();
  out.timings_s["conform_box"] = t_box;      // the six box-plane clips (or the box-clear test) and the indicator at their new nodes
  out.timings_s["conform_clip"] = t_clip;    // the object clip: shifting and splitting
  out.timings_s["conform_pinch"] = t_pinch;  // the pinch search and repair rounds
  out.timings_s["conform_output"] = t_out;   // material selection, node compaction, boundary faces
  out.timings_s["conform"] = std::chrono::duration<double>(Clock::now() - t0).count();
  progress("conform", 1.0);
  return out;
}

}  // namespace bcc
