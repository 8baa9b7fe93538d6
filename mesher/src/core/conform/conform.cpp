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

namespace conformity {

// The template as the conformity's working mesh (its arrays moved, not copied), checked; nodes
// flagged on a box face are put exactly on it.
Work work_from_template(TemplateMesh& tmpl, const Box& box, int threads) {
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
  return w;
}

// The counters of the clips and of the pinch repair in the mesh's info.
void write_info(const Counters& cnt, bool box_clear, TetMesh& out) {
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
  out.info["vertices_unpinned"] = cnt.vertices_unpinned;
  out.info["pinched_vertices_left"] = cnt.pinched_vertices_left;
  out.info["box_clear"] = box_clear ? 1.0 : 0.0;
}

}  // namespace conformity

TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress) {
  const auto t0 = Clock::now();
  const int threads = thread_count(opt.threads);
  Work w = work_from_template(tmpl, box, threads);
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
    repair_pinches(w, cnt, obj, opt, threads, pieces);
    t_pinch = lap();
    if (keep >= 0) keep_material(w, keep, threads);
  }
  progress("conform", 0.9);

  TetMesh out;
  {
    Work c = compact_nodes(w, threads);
    extract_faces(c, out, threads);
    out.points = std::move(c.P);
    out.tets = std::move(c.T);
    out.region.assign(c.R.begin(), c.R.end());
    // the tets of the other material and beyond the box were written once: give their pages back
    release_tail(out.tets);
    release_tail(out.region);
  }
  write_info(cnt, box_clear, out);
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
