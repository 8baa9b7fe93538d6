// Repeated two-material clips of a labelled volume (label_conform.hpp, docs/labels.md).
#include "labels/label_conform.hpp"

#include <algorithm>
#include <chrono>
#include <limits>
#include <map>
#include <string>

#include "conform/box_planes.hpp"
#include "conform/clipper.hpp"
#include "conform/work.hpp"
#include "parallel/parallel.hpp"
#include "refine/refine.hpp"
#include "smooth/smooth.hpp"

namespace bcc {

using namespace conformity;
using Clock = std::chrono::steady_clock;

namespace {

// The region code of the tets no label clip has assigned yet (above every material index).
constexpr RegionCode OPEN = std::numeric_limits<RegionCode>::max();

// Nodes that no open tet uses (frozen: NIO for the clip), and whether any open tet is left.
bool frozen_nodes(const Work& w, std::vector<uint8_t>& frozen) {
  frozen.assign(w.nn(), 1);
  bool any = false;
  for (std::size_t t = 0; t < w.nt(); ++t)
    if (w.R[t] == OPEN) {
      any = true;
      for (int j = 0; j < 4; ++j) frozen[std::size_t(w.T[4 * t + j])] = 0;
    }
  return any;
}

// Clip k: material k against the materials after it, over the whole mesh. The nodes on earlier
// interfaces take the clip's side from the indicator (their NODE_SURFACE bit is kept aside
// meanwhile) and shift only along an edge of their interface onto the junction; the
// edges of the earlier interfaces that this clip cuts get their points on the junction.
void clip_label(Work& w, Counters& cnt, const Indicator& ind, int k, const MeshOptions& opt,
                int threads, std::vector<uint8_t>& frozen) {
  const std::size_t n0 = w.nn();
  parallel_for(n0, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) w.val[i] = frozen[i] ? 1.0 : ind.value(w.p(int32_t(i)));
  }, 512);
  std::vector<uint8_t> earlier(n0);
  for (std::size_t i = 0; i < n0; ++i) {
    earlier[i] = w.flag[i] & NODE_SURFACE;
    w.flag[i] = uint8_t(w.flag[i] & ~NODE_SURFACE);
  }
  LabelClip lc;
  lc.in = RegionCode(k);
  lc.open = OPEN;
  frozen.resize(n0, 0);
  lc.frozen = &frozen;
  lc.earlier = &earlier;
  Surface s;
  s.obj = &ind;
  s.labels = &lc;
  {
    Clipper c(w, cnt, s, opt, threads, true, true);
    c.run();
  }
  for (std::size_t i = 0; i < n0; ++i) w.flag[i] |= earlier[i];
}

// The tets of the materials not kept removed, and the nodes only they used. A face between a
// kept and a dropped material stays as a boundary face of the kept one (outward for it, the
// dropped one its face_other); faces of dropped materials only go.
void keep_materials(TetMesh& m, const std::vector<uint8_t>& keep) {
  auto kept = [&](int32_t r) { return r >= 0 && std::size_t(r) < keep.size() && keep[std::size_t(r)]; };
  bool all = true;
  for (int32_t r : m.material) all &= kept(r);
  if (all) return;
  std::size_t nt = 0;
  for (std::size_t t = 0; t < m.material.size(); ++t)
    if (kept(m.material[t])) {
      std::copy(&m.tets[4 * t], &m.tets[4 * t] + 4, &m.tets[4 * nt]);
      m.material[nt++] = m.material[t];
    }
  m.tets.resize(4 * nt);
  m.material.resize(nt);
  std::size_t nf = 0;
  for (std::size_t f = 0; f < m.face_patch.size(); ++f) {
    int32_t a = m.face_material[f], b = m.face_other[f];
    int32_t v[3] = {m.faces[3 * f], m.faces[3 * f + 1], m.faces[3 * f + 2]};
    if (!kept(a)) {
      if (b < 0 || !kept(b)) continue;
      std::swap(a, b);  // the kept side's face: outward for it
      std::swap(v[1], v[2]);
    }
    std::copy(v, v + 3, &m.faces[3 * nf]);
    m.face_patch[nf] = m.face_patch[f];
    m.face_material[nf] = a;
    m.face_other[nf] = b;
    ++nf;
  }
  m.faces.resize(3 * nf);
  m.face_patch.resize(nf);
  m.face_material.resize(nf);
  m.face_other.resize(nf);
  m.face_region.assign(nf, 0);
  std::vector<int32_t> remap(m.n_points(), -1);
  for (int32_t v : m.tets) remap[std::size_t(v)] = 0;
  int32_t next = 0;
  for (std::size_t i = 0; i < remap.size(); ++i)
    if (remap[i] == 0) {
      remap[i] = next;
      std::copy(&m.points[3 * i], &m.points[3 * i] + 3, &m.points[3 * std::size_t(next)]);
      ++next;
    }
  m.points.resize(3 * std::size_t(next));
  for (auto& v : m.tets) v = remap[std::size_t(v)];
  for (auto& v : m.faces) v = remap[std::size_t(v)];
}

// The nodes of three or more materials (triple lines, quadruple points) and the interface nodes
// that share a tet with one: never moved. (Next to a junction the two largest fields at a trial position may
// be another pair than the node's, whose interface the re-projection would find.)
// lower (when given): per node the lower of its two materials, -1 for a node of one material or
// of a junction.
std::vector<uint8_t> junction_nodes(const TetMesh& m, std::vector<int32_t>* lower = nullptr) {
  const std::size_t n = m.n_points();
  std::vector<int32_t> first(n, -1);
  std::vector<uint8_t> fixed(n, 0);
  std::vector<int32_t> second(n, -1);
  for (std::size_t t = 0; t < m.n_tets(); ++t) {
    const int32_t r = m.material[t];
    for (int j = 0; j < 4; ++j) {
      const std::size_t v = std::size_t(m.tets[4 * t + j]);
      if (first[v] < 0 || first[v] == r) first[v] = r;
      else if (second[v] < 0 || second[v] == r) second[v] = r;
      else fixed[v] = 1;
    }
  }
  std::vector<uint8_t> ring(fixed);
  for (std::size_t t = 0; t < m.n_tets(); ++t) {
    const int32_t* v = &m.tets[4 * t];
    if (fixed[v[0]] | fixed[v[1]] | fixed[v[2]] | fixed[v[3]])
      for (int j = 0; j < 4; ++j)
        if (second[std::size_t(v[j])] >= 0) ring[std::size_t(v[j])] = 1;  // (nodes of one material move)
  }
  if (lower) {
    lower->assign(n, -1);
    for (std::size_t i = 0; i < n; ++i)
      if (!fixed[i] && second[i] >= 0) (*lower)[i] = std::min(first[i], second[i]);
  }
  return ring;
}

// The smoothing of objects in priority order: the interface between objects a < b (or a and the
// rest of the box) is a part of object a's surface, since a wins there, so one pass per object
// moves the nodes whose lower material is a, re-projected onto its indicator (the first pass the
// nodes of one material too), the others and the junctions fixed.
void smooth_objects(TetMesh& mesh, const std::vector<const Indicator*>& objects, const Box& box,
                    const MeshOptions& opt, const Progress& progress) {
  std::vector<int32_t> lower;
  const std::vector<uint8_t> ring = junction_nodes(mesh, &lower);
  double moves = 0;
  for (std::size_t a = 0; a < objects.size(); ++a) {
    std::vector<uint8_t> fixed(ring);
    for (std::size_t i = 0; i < fixed.size(); ++i)
      if (lower[i] != int32_t(a) && (lower[i] >= 0 || a > 0)) fixed[i] = 1;
    smooth(mesh, *objects[a], box, opt, progress, &fixed);
    moves += mesh.info["smooth_moves"];
  }
  mesh.info["smooth_moves"] = moves;
}

}  // namespace

TetMesh conform_labels(TemplateMesh&& tmpl, const std::vector<const Indicator*>& clips, const Box& box,
                       const MeshOptions& opt, const std::vector<uint8_t>& keep, const Progress& progress) {
  const auto t0 = Clock::now();
  const int threads = thread_count(opt.threads);
  const int n = int(clips.size()) + 1;
  Work w = work_from_template(tmpl, box, threads);
  progress("conform", 0.0);
  std::fill(w.R.begin(), w.R.end(), OPEN);
  Counters cnt;
  clip_box_planes(w, cnt, box, opt, threads, progress);
  const double t_box = std::chrono::duration<double>(Clock::now() - t0).count();
  std::vector<uint8_t> frozen;
  int n_clips = 0;
  for (int k = 0; k + 1 < n; ++k) {
    if (!frozen_nodes(w, frozen)) break;
    clip_label(w, cnt, *clips[std::size_t(k)], k, opt, threads, frozen);
    n_clips += 1;
    progress("conform", 0.1 + 0.8 * double(k + 1) / double(n));
  }
  for (auto& r : w.R)
    if (r == OPEN) r = RegionCode(n - 1);

  TetMesh out;
  {
    Work c = compact_nodes(w, threads);
    extract_label_faces(c, out, threads);  // of every material: the kept ones' faces know the others
    out.points = std::move(c.P);
    out.tets = std::move(c.T);
    out.material.assign(c.R.begin(), c.R.end());
  }
  keep_materials(out, keep);
  out.region.assign(out.material.size(), 0);
  write_info(cnt, false, out);
  out.info["label_clips"] = double(n_clips);
  out.info["materials"] = double(n);
  out.timings_s["conform_box"] = t_box;
  out.timings_s["conform"] = std::chrono::duration<double>(Clock::now() - t0).count();
  progress("conform", 1.0);
  return out;
}

TetMesh generate_materials(const std::vector<const Indicator*>& clips, const Indicator& refine_ind,
                           const Indicator& surface, const Box& box, const MeshOptions& opt,
                           const std::vector<uint8_t>& keep, const Progress& progress) {
  for (int k = 0; k < 3; ++k)
    if (!(box.hi[k] > box.lo[k]) || !std::isfinite(box.lo[k]) || !std::isfinite(box.hi[k]))
      throw InputError("box: max must exceed min on every axis (axis " + std::string(1, "xyz"[k]) + ")");
  if (!(opt.shift_quality > 0) || opt.shift_quality >= 0.9)
    throw InputError("shift_quality must lie in (0, 0.9): at 0 a shift may flatten a tet");
  if (opt.smooth_iterations < 0) throw InputError("smooth_iterations must not be negative");
  if (opt.smooth_exponent < 1) throw InputError("smooth_exponent must be at least 1");
  const auto t0 = Clock::now();
  TemplateMesh tmpl = build_template(refine_ind, box, opt, progress);
  const double t_refine = std::chrono::duration<double>(Clock::now() - t0).count();
  std::map<std::string, double> tinfo = tmpl.info, ttime = tmpl.timings_s;
  TetMesh mesh = conform_labels(std::move(tmpl), clips, box, opt, keep, progress);
  const std::vector<uint8_t> fixed = junction_nodes(mesh);
  smooth(mesh, surface, box, opt, progress, &fixed);
  for (auto& kv : tinfo) mesh.info.emplace(kv.first, kv.second);
  for (auto& kv : ttime) mesh.timings_s.emplace(kv.first, kv.second);
  mesh.info["n_nodes"] = double(mesh.n_points());
  mesh.info["n_tets"] = double(mesh.n_tets());
  mesh.timings_s["refine"] = t_refine;
  mesh.timings_s["total"] = std::chrono::duration<double>(Clock::now() - t0).count();
  return mesh;
}

TetMesh generate_labels(const LabelField& field, const Box& box, const MeshOptions& opt,
                        const std::vector<uint8_t>& keep, const Progress& progress) {
  std::vector<LabelClipIndicator> ind;
  for (int k = 0; k + 1 < field.n_materials(); ++k) ind.emplace_back(field, k);
  std::vector<const Indicator*> clips;
  for (const auto& i : ind) clips.push_back(&i);
  return generate_materials(clips, LabelRefineIndicator(field), LabelPairIndicator(field), box, opt, keep, progress);
}

TetMesh generate_objects(const std::vector<const Indicator*>& objects, const Box& box, const MeshOptions& opt,
                         const std::vector<uint8_t>& keep, const Progress& progress) {
  if (objects.empty() || objects.size() > 32766) throw InputError("materials: give 1 to 32766 objects");
  MeshOptions no_smooth = opt;
  no_smooth.smooth_iterations = 0;
  TetMesh mesh = generate_materials(objects, ObjectsRefineIndicator(objects), NoSurfaceIndicator(), box,
                                    no_smooth, keep, progress);
  smooth_objects(mesh, objects, box, opt, progress);
  return mesh;
}

}  // namespace bcc
