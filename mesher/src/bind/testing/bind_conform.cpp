// Test entries of the conformity: conform_template (conform and smooth a hand-made template) and
// SpheresIndicator (a union of spheres, or its complement, evaluated sphere by sphere).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <vector>

#include "indicator/indicator.hpp"
#include "options_dict.hpp"
#include "pipeline/pipeline.hpp"
#include "registry.hpp"
#include "run_core.hpp"

namespace nb = nanobind;

namespace {

using bccbind::make_box;
using bccbind::options_from_dict;
using bccbind::run_core;

// Analytic indicator: union of spheres (or its complement).
class SpheresIndicator : public bcc::Indicator {
 public:
  SpheresIndicator(std::vector<double> centers, std::vector<double> radii, bool invert)
      : c_(std::move(centers)), r_(std::move(radii)), sign_(invert ? -1.0 : 1.0) {
    if (c_.size() != 3 * r_.size() || r_.empty()) throw bcc::InputError("SpheresIndicator: need 3 coordinates per radius");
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
      "conform_template",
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

  nb::class_<SpheresIndicator, bcc::Indicator>(m, "SpheresIndicator")
      .def(nb::init<std::vector<double>, std::vector<double>, bool>(), nb::arg("centers"), nb::arg("radii"),
           nb::arg("invert") = false,
           "Test-only indicator: union of spheres (flat centers x,y,z,...), or its complement.");
});
