// Indicator objects built from Python: the CSG program (mesher/csg.py compiles it) and voxel
// arrays with an inside rule. Both derive from the bound base _core.Indicator (values, voxel_size).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <array>
#include <memory>

#include "csg.hpp"
#include "registry.hpp"

namespace nb = nanobind;

namespace {

using F64Rows3 = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using F64Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I64Rows2 = nb::ndarray<const int64_t, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;

bcc::Vec3 vec3(const std::array<double, 3>& a) { return {a[0], a[1], a[2]}; }

int classify(const bcc::Indicator& ind, const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  return static_cast<int>(ind.classify_box(vec3(lo), vec3(hi)));
}

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.attr("BOX_UNKNOWN") = static_cast<int>(bcc::BoxClass::Unknown);
  m.attr("BOX_INSIDE") = static_cast<int>(bcc::BoxClass::Inside);
  m.attr("BOX_OUTSIDE") = static_cast<int>(bcc::BoxClass::Outside);
  m.attr("BOX_MIXED") = static_cast<int>(bcc::BoxClass::Mixed);

  nb::class_<bcc::CsgIndicator, bcc::Indicator>(m, "CsgIndicator",
                                                "CSG indicator: a flat postfix program (see core/csg.hpp).")
      .def(
          "__init__",
          [](bcc::CsgIndicator* self, I64Rows2 ops, F64Vec params, std::vector<F64Rows3> pack_centers,
             std::vector<F64Vec> pack_radii, int threads) {
            if (pack_centers.size() != pack_radii.size())
              throw bcc::InputError("csg: pack_centers and pack_radii differ in length");
            std::vector<int64_t> o(ops.data(), ops.data() + 2 * ops.shape(0));
            std::vector<double> p(params.data(), params.data() + params.shape(0));
            std::vector<bcc::SpherePack> packs;
            packs.reserve(pack_centers.size());
            {
              nb::gil_scoped_release release;
              for (std::size_t i = 0; i < pack_centers.size(); ++i) {
                if (pack_centers[i].shape(0) != pack_radii[i].shape(0))
                  throw bcc::InputError("spheres: centers and radii differ in length");
                packs.emplace_back(pack_centers[i].data(), pack_radii[i].data(), pack_radii[i].shape(0));
              }
            }
            new (self) bcc::CsgIndicator(std::move(o), std::move(p), std::move(packs), threads);
          },
          nb::arg("ops"), nb::arg("params"), nb::arg("pack_centers") = std::vector<F64Rows3>(),
          nb::arg("pack_radii") = std::vector<F64Vec>(), nb::arg("threads") = 0)
      .def("classify_box", &classify, nb::arg("lo"), nb::arg("hi"),
           "Conservative class of the box [lo, hi]: BOX_INSIDE, BOX_OUTSIDE or BOX_MIXED.")
      .def_prop_ro("n_ops", &bcc::CsgIndicator::size);
});
