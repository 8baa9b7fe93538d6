// q of single tetrahedra, for tests of the paper's numbers (Tables I and II).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "base/quality.hpp"
#include "registry.hpp"

namespace nb = nanobind;

static bccbind::Registrar reg([](nb::module_& m) {
  m.def(
      "tet_quality",
      [](nb::ndarray<const double, nb::shape<4, 3>, nb::c_contig, nb::device::cpu> p) {
        auto v = [&](int i) { return bcc::Vec3(p(i, 0), p(i, 1), p(i, 2)); };
        return bcc::tet_quality(v(0), v(1), v(2), v(3));
      },
      nb::arg("points"), "q = 9 (r/R)^2 of one tetrahedron given as a 4 by 3 array; 0 if inverted.");
});
