// The test module mesher._core_testing: entries into single steps of the core (the template mesh,
// the conformity of a hand-made template, one tet's roughness, q and measures) and analytic
// indicators, and the table of core options as compiled. The tests use it; the package never imports it, and the production module
// mesher._core holds none of it. Its indicators derive from _core.Indicator, so the core's
// functions in either module take them.
#include <nanobind/nanobind.h>

#include "options_dict.hpp"
#include "registry.hpp"

namespace nb = nanobind;

NB_MODULE(_core_testing, m) {
  m.doc() = "bccmesh C++ core: test entries (private; for the test suite)";
  nb::module_::import_("mesher._core");  // the Indicator base and the exception types
  // The core options as compiled in, for the test that they agree with mesher.options.
  m.def("option_table", &bccbind::option_table,
        "The core options (mesher/option_table.py): name, kind, default (0 = unset), bounds, help.");
  for (auto& bind : bccbind::binders()) bind(m);
}
