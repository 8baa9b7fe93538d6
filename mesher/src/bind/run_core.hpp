// Running the core from a binding: the Python progress callable, the GIL released while the core
// runs, its mesh as a dict of numpy arrays. Shared by the production module and the test module.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <optional>
#include <utility>
#include <vector>

#include "arrays.hpp"
#include "base/common.hpp"
#include "base/mesh.hpp"

namespace bccbind {

namespace nb = nanobind;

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

inline nb::dict to_dict(bcc::TetMesh&& m) {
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

inline bcc::Box make_box(const std::vector<double>& lo, const std::vector<double>& hi) {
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

}  // namespace bccbind
