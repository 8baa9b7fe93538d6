// Per-tet measures for the statistics JSON: _core.tet_metrics(points, tets) -> dict of arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <vector>

#include "metrics.hpp"
#include "registry.hpp"

namespace nb = nanobind;

namespace {

// Hands a std::vector to numpy without a copy; the capsule frees it with the array.
template <class T>
nb::ndarray<nb::numpy, T, nb::ndim<1>> to_numpy(std::vector<T>&& v) {
  auto* heap = new std::vector<T>(std::move(v));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T, nb::ndim<1>>(heap->data(), {heap->size()}, owner);
}

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.def(
      "tet_metrics",
      [](nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu> points,
         nb::ndarray<const int32_t, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu> tets,
         int dihedral_bins, int threads) {
        bcc::TetMetrics r;
        {
          nb::gil_scoped_release release;
          r = bcc::tet_metrics(points.data(), points.shape(0), tets.data(), tets.shape(0),
                               dihedral_bins, threads);
        }
        nb::dict out;
        out["q"] = to_numpy(std::move(r.q));
        out["volume"] = to_numpy(std::move(r.volume));
        out["dihedral_min"] = to_numpy(std::move(r.dihedral_min));
        out["dihedral_max"] = to_numpy(std::move(r.dihedral_max));
        out["diameter"] = to_numpy(std::move(r.diameter));
        out["dihedral_counts"] = to_numpy(std::move(r.dihedral_counts));
        return out;
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("dihedral_bins") = 36, nb::arg("threads") = 0,
      "Per-tet q, signed volume, min/max dihedral angle (degrees), diameter (longest edge), and a "
      "histogram of all dihedral angles over [0, 180] degrees. points: N by 3 float64, tets: M by "
      "4 int32 (0-based), both C-contiguous.");
  m.def(
      "tet_qualities",
      [](nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu> points,
         nb::ndarray<const int32_t, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu> tets, int threads) {
        std::vector<double> q;
        {
          nb::gil_scoped_release release;
          q = bcc::tet_qualities(points.data(), points.shape(0), tets.data(), tets.shape(0), threads);
        }
        return to_numpy(std::move(q));
      },
      nb::arg("points"), nb::arg("tets"), nb::arg("threads") = 0,
      "q = 9 (r/R)^2 per tet (0 for inverted ones); points N by 3 float64, tets M by 4 int32.");
});
