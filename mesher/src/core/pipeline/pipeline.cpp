#include "pipeline/pipeline.hpp"

#include <chrono>
#include <cmath>
#include <map>
#include <string>

#include "conform/conform.hpp"
#include "pipeline/core_frame.hpp"
#include "refine/sizing.hpp"
#include "smooth/smooth.hpp"
#include "refine/refine.hpp"

namespace bcc {

namespace {
void check_box(const Box& box) {
  for (int k = 0; k < 3; ++k)
    if (!(box.hi[k] > box.lo[k]) || !std::isfinite(box.lo[k]) || !std::isfinite(box.hi[k]))
      throw InputError("box: max must exceed min on every axis (axis " + std::string(1, "xyz"[k]) + ")");
}
}  // namespace

TetMesh conform_and_smooth(TemplateMesh&& tmpl, const Indicator& obj, const Box& box,
                           const MeshOptions& opt, const Progress& progress) {
  check_box(box);
  if (!(opt.shift_quality > 0) || opt.shift_quality >= 0.9)
    throw InputError("shift_quality must lie in (0, 0.9): at 0 a shift may flatten a tet");
  if (opt.smooth_iterations < 0) throw InputError("smooth_iterations must not be negative");
  if (opt.smooth_exponent < 1) throw InputError("smooth_exponent must be at least 1");
  std::map<std::string, double> tinfo = tmpl.info, ttime = tmpl.timings_s;
  TetMesh mesh = conform(std::move(tmpl), obj, box, opt, progress);
  smooth(mesh, obj, box, opt, progress);
  for (auto& kv : tinfo) mesh.info.emplace(kv.first, kv.second);
  for (auto& kv : ttime) mesh.timings_s.emplace(kv.first, kv.second);
  mesh.info["n_nodes"] = double(mesh.n_points());
  mesh.info["n_tets"] = double(mesh.n_tets());
  return mesh;
}

TetMesh generate(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress) {
  check_box(box);
  const auto t0 = std::chrono::steady_clock::now();
  // Meshed in the frame of the coarse cell (core_frame.hpp, docs/design.md §6), so that the mesh
  // does not depend on the length unit; the sizes are checked in the input's units first.
  const CoreFrame frame(box, resolve_sizing(opt, obj, box).h_max);
  const FramedIndicator fobj(obj, frame);
  MeshOptions fopt = frame.options(opt);
  fopt.h_max = 1.0;  // the frame's unit is the cell edge
  TemplateMesh tmpl = build_template(fobj, frame.box(), fopt, progress);
  const double t_refine = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  TetMesh mesh = conform_and_smooth(std::move(tmpl), fobj, frame.box(), fopt, progress);
  frame.to_physical(mesh.points);
  frame.to_physical(mesh.info);
  mesh.timings_s["refine"] = t_refine;
  mesh.timings_s["total"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return mesh;
}

}  // namespace bcc
