// Binding of the whole pipeline: _core.generate(indicator, box_lo, box_hi, options, progress).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/pipeline.hpp"
#include "registry.hpp"
#include "options_dict.hpp"
#include "run_core.hpp"

namespace nb = nanobind;

namespace {

using bccbind::make_box;
using bccbind::options_from_dict;
using bccbind::run_core;

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.def(
      "generate",
      [](const bcc::Indicator& ind, std::vector<double> lo, std::vector<double> hi, nb::dict options,
         nb::object progress) {
        const bcc::MeshOptions opt = options_from_dict(options);
        const bcc::Box box = make_box(lo, hi);
        return run_core(progress, [&](const bcc::Progress& p) { return bcc::generate(ind, box, opt, p); });
      },
      nb::arg("indicator"), nb::arg("box_lo"), nb::arg("box_hi"), nb::arg("options"),
      nb::arg("progress") = nb::none(),
      "The whole pipeline (refine, conform, smooth): dict of points (N,3) f64, tets (M,4) i32, region (M,) i8, "
      "faces (K,3) i32, face_patch (K,) i8, face_region (K,) i8, timings_s, info.");
});
