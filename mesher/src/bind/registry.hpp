// Each bind_*.cpp adds its functions to the module through one static Registrar, so that
// a new part of the core is bound by adding a file, without touching any other.
#pragma once
#include <nanobind/nanobind.h>

#include <functional>
#include <vector>

namespace bccbind {

namespace nb = nanobind;
using Binder = std::function<void(nb::module_&)>;

inline std::vector<Binder>& binders() {
  static std::vector<Binder> all;
  return all;
}

struct Registrar {
  explicit Registrar(Binder b) { binders().push_back(std::move(b)); }
};

// Turns a Python progress callable (stage: str, fraction: float) -> bool | None into the core's
// ProgressFn. A Python exception inside the callback is kept and re-raised after the core unwinds.
}  // namespace bccbind
