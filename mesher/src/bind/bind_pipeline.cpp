// Binding of the whole pipeline: _core.generate(indicator, box_lo, box_hi, options, progress)
// and, for tests on hand-made templates, _core._conform_template(...) and _SpheresIndicator.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "conform/conform.hpp"
#include "pipeline/pipeline.hpp"
#include "arrays.hpp"
#include "registry.hpp"
#include "options_dict.hpp"

namespace nb = nanobind;

namespace {

using bccbind::options_from_dict;

// A Python progress callable (stage, fraction) -> bool | None as the core's Progress. The core
// calls it with the GIL released; it re-acquires the GIL. A Python exception inside cancels the
// core and is kept to be re-raised once the core has unwound.
struct PyProgress {
  nb::object fn;
  std::optional<nb::python_error> error;
  bcc::Progress make() {
    if (!fn.is_valid() || fn.is_none()) return bcc::Progress();
    return bcc::Progress([this](const char* stage, double fraction) -> bool {
      nb::gil_scoped_acquire acquire;
      try {
        nb::object r = fn(stage, fraction);
        if (r.is_none()) return true;
        const int truth = PyObject_IsTrue(r.ptr());
        if (truth < 0) throw nb::python_error();
        return truth == 1;
      } catch (nb::python_error& e) {
        error.emplace(std::move(e));
        return false;
      }
    });
  }
};

using bccbind::to_numpy;

nb::dict to_dict(bcc::TetMesh&& m) {
  nb::dict out;
  const std::size_t n = m.n_points(), t = m.n_tets(), f = m.face_patch.size();
  out["points"] = to_numpy(std::move(m.points), n, 3);
  out["tets"] = to_numpy(std::move(m.tets), t, 4);
  out["region"] = to_numpy(std::move(m.region), t, 0);
  out["faces"] = to_numpy(std::move(m.faces), f, 3);
  out["face_patch"] = to_numpy(std::move(m.face_patch), f, 0);
  out["face_region"] = to_numpy(std::move(m.face_region), f, 0);
  nb::dict timings, info;
  for (auto& kv : m.timings_s) timings[kv.first.c_str()] = kv.second;
  for (auto& kv : m.info) info[kv.first.c_str()] = kv.second;
  out["timings_s"] = timings;
  out["info"] = info;
  return out;
}

bcc::Box make_box(const std::vector<double>& lo, const std::vector<double>& hi) {
  if (lo.size() != 3 || hi.size() != 3) throw bcc::InputError("box: min and max need 3 coordinates each");
  return bcc::Box{bcc::Vec3(lo[0], lo[1], lo[2]), bcc::Vec3(hi[0], hi[1], hi[2])};
}

template <class Fn>
nb::dict run_core(nb::object progress, Fn&& fn) {
  PyProgress pp{progress, {}};
  bcc::TetMesh mesh;
  try {
    nb::gil_scoped_release release;
    mesh = fn(pp.make());
  } catch (bcc::Cancelled&) {
    if (pp.error) throw *pp.error;
    throw;
  }
  return to_dict(std::move(mesh));
}

// Test-only analytic indicator: union of spheres (or its complement).
class SpheresIndicator : public bcc::Indicator {
 public:
  SpheresIndicator(std::vector<double> centers, std::vector<double> radii, bool invert)
      : c_(std::move(centers)), r_(std::move(radii)), sign_(invert ? -1.0 : 1.0) {
    if (c_.size() != 3 * r_.size() || r_.empty()) throw bcc::InputError("_SpheresIndicator: need 3 coordinates per radius");
  }
  double value(const bcc::Vec3& p) const override {
    double v = 1e300;
    for (std::size_t i = 0; i < r_.size(); ++i) {
      const bcc::Vec3 d(p.x - c_[3 * i], p.y - c_[3 * i + 1], p.z - c_[3 * i + 2]);
      v = std::min(v, bcc::norm(d) - r_[i]);
    }
    return sign_ * v;
  }

 private:
  std::vector<double> c_, r_;
  double sign_;
};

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

  m.def(
      "_conform_template",
      [](nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu> points,
         nb::ndarray<const int32_t, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu> tets,
         nb::ndarray<const uint8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu> node_box, const bcc::Indicator& ind,
         std::vector<double> lo, std::vector<double> hi, nb::dict options, nb::object progress) {
        const bcc::MeshOptions opt = options_from_dict(options);
        const bcc::Box box = make_box(lo, hi);
        const std::size_t n = points.shape(0), t = tets.shape(0);
        if (node_box.shape(0) != n) throw bcc::InputError("node_box: one entry per point");
        bcc::TemplateMesh tm;
        tm.points.assign(points.data(), points.data() + 3 * n);
        tm.tets.assign(tets.data(), tets.data() + 4 * t);
        tm.node_box.assign(node_box.data(), node_box.data() + n);
        tm.tet_level.assign(t, 0);
        return run_core(progress, [&](const bcc::Progress& p) {
          tm.node_value.resize(n);
          ind.values(tm.points.data(), n, tm.node_value.data());
          return bcc::conform_and_smooth(std::move(tm), ind, box, opt, p);
        });
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("node_box"), nb::arg("indicator"), nb::arg("box_lo"),
      nb::arg("box_hi"), nb::arg("options"), nb::arg("progress") = nb::none(),
      "Test entry: conform and smooth a given template mesh (same result dict as generate).");

  nb::class_<SpheresIndicator, bcc::Indicator>(m, "_SpheresIndicator")
      .def(nb::init<std::vector<double>, std::vector<double>, bool>(), nb::arg("centers"), nb::arg("radii"),
           nb::arg("invert") = false,
           "Test-only indicator: union of spheres (flat centers x,y,z,...), or its complement.");
});
