// The whole meshing pipeline of the core (paper §3): red-green refined BCC template (refine.hpp),
// boundary conformity (conform.hpp), smoothing (smooth.hpp).
#pragma once

#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"

namespace bcc {

// build_template -> conform -> smooth. timings_s: 'refine', 'conform', 'smooth', 'total';
// info: the counters of each stage. Progress stages 'refine', 'conform', 'smooth'; a false
// return of the progress callback raises Cancelled.
TetMesh generate(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress);

// conform -> smooth on a given template (used by generate and by tests on hand-made templates).
TetMesh conform_and_smooth(TemplateMesh&& tmpl, const Indicator& obj, const Box& box,
                           const MeshOptions& opt, const Progress& progress);

}  // namespace bcc
