// The private extension mesher._core. Never imported outside the mesher package.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <vector>

#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "registry.hpp"

namespace nb = nanobind;

NB_MODULE(_core, m) {
  m.doc() = "bccmesh C++ core (private; use the mesher package)";
  nb::exception<bcc::InputError>(m, "CoreInputError", PyExc_ValueError);
  // CoreLimitError carries the limit's name and value (mesher.api passes them on to LimitError).
  // The type lives as long as the process (a static nb::object would be released after Python ends).
  static PyObject* limit_error = PyErr_NewException("mesher._core.CoreLimitError", PyExc_ValueError, nullptr);
  m.attr("CoreLimitError") = nb::handle(limit_error);
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const bcc::LimitError& e) {
      nb::object exc = nb::handle(limit_error)(nb::str(e.what()));
      exc.attr("limit") = nb::str(e.limit.c_str());
      exc.attr("value") = e.value;
      PyErr_SetObject(limit_error, exc.ptr());
    }
  });
  nb::exception<bcc::Cancelled>(m, "CoreCancelled", PyExc_RuntimeError);

  // The base of every indicator, bound here so that the parts may derive from it in any order.
  nb::class_<bcc::Indicator>(m, "Indicator")
      .def(
          "values",
          [](const bcc::Indicator& ind, nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu> pts) {
            const std::size_t n = pts.shape(0);
            auto* out = new std::vector<double>(n);
            {
              nb::gil_scoped_release release;
              ind.values(pts.data(), n, out->data());
            }
            nb::capsule owner(out, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
            return nb::ndarray<nb::numpy, double, nb::ndim<1>>(out->data(), {n}, owner);
          },
          nb::arg("points"), "Indicator values at n by 3 points: < 0 inside, > 0 outside, 0 on the surface.")
      .def_prop_ro("voxel_size", &bcc::Indicator::voxel_size);

  for (auto& bind : bccbind::binders()) bind(m);
}
