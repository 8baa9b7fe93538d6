// The private extension mesher._core. Never imported outside the mesher package.
#include <nanobind/nanobind.h>

#include "common.hpp"
#include "registry.hpp"

namespace nb = nanobind;

NB_MODULE(_core, m) {
  m.doc() = "bccmesh C++ core (private; use the mesher package)";
  nb::exception<bcc::InputError>(m, "CoreInputError", PyExc_ValueError);
  nb::exception<bcc::LimitError>(m, "CoreLimitError", PyExc_ValueError);
  nb::exception<bcc::Cancelled>(m, "CoreCancelled", PyExc_RuntimeError);
  for (auto& bind : bccbind::binders()) bind(m);
}
