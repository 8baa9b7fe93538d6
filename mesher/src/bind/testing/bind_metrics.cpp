// Per-tet measures for the tests of the statistics: tet_metrics(points, tets) -> dict of arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <utility>

#include "arrays.hpp"
#include "metrics/metrics.hpp"
#include "registry.hpp"

namespace nb = nanobind;

using bccbind::to_numpy;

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
});
