// The statistics JSON's figures: _core.mesh_stats(...) -> dict of totals, sums and histograms;
// q per tet for the writers: _core.tet_qualities.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <utility>
#include <vector>

#include <nanobind/stl/vector.h>

#include "base/common.hpp"
#include "metrics/metrics.hpp"
#include "arrays.hpp"
#include "registry.hpp"

namespace nb = nanobind;

namespace {

using bccbind::to_numpy;

nb::dict group_dict(const std::vector<std::pair<int, bcc::GroupSums>>& groups, bool tets) {
  nb::dict out;
  for (const auto& [id, g] : groups) {
    nb::dict d;
    if (tets) {
      d["n_tets"] = g.count;
      d["volume"] = g.volume;
      d["q_sum"] = g.q;
      d["diameter_sum"] = g.diameter;
    } else {
      d["n_faces"] = g.count;
      d["area"] = g.volume;
    }
    out[nb::int_(id)] = d;
  }
  return out;
}

using Points = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Tets = nb::ndarray<const int32_t, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu>;
using Faces = nb::ndarray<const int32_t, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Ids = nb::ndarray<const int8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

nb::dict mesh_stats(Points points, Tets tets, Ids region, Faces faces, Ids face_patch,
                    std::vector<double> q_edges, int dihedral_bins, int diameter_bins,
                    std::vector<int64_t> q_ranks, int threads) {
  if (region.shape(0) != tets.shape(0)) throw bcc::InputError("region: one id per tet");
  if (face_patch.shape(0) != faces.shape(0)) throw bcc::InputError("face_patch: one id per face");
  bcc::StatsInput in;
  in.points = points.data();
  in.n_points = points.shape(0);
  in.tets = tets.data();
  in.n_tets = tets.shape(0);
  in.region = region.data();
  in.faces = faces.data();
  in.n_faces = faces.shape(0);
  in.face_patch = face_patch.data();
  in.q_edges = std::move(q_edges);
  in.dihedral_bins = dihedral_bins;
  in.diameter_bins = diameter_bins;
  in.q_ranks = std::move(q_ranks);
  in.threads = threads;
  bcc::MeshStats s;
  {
    nb::gil_scoped_release release;
    s = bcc::mesh_stats(in);
  }
  nb::dict out;
  out["n_tets"] = s.n_tets;
  out["volume"] = s.total.volume;
  out["q_sum"] = s.total.q;
  out["diameter_sum"] = s.total.diameter;
  out["regions"] = group_dict(s.regions, true);
  out["patches"] = group_dict(s.patches, false);
  out["q_min"] = s.q_min;
  out["diameter_min"] = s.diameter_min;
  out["diameter_max"] = s.diameter_max;
  out["dihedral_min"] = s.dihedral_min;
  out["dihedral_max"] = s.dihedral_max;
  out["inverted"] = s.inverted;
  out["zero_volume"] = s.zero_volume;
  out["q_counts"] = s.q_counts;
  out["dihedral_counts"] = s.dihedral_counts;
  out["diameter_counts"] = s.diameter_counts;
  out["diameter_edges"] = s.diameter_edges;
  out["q_at_ranks"] = s.q_at_ranks;
  return out;
}

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.def("mesh_stats", &mesh_stats, nb::arg("points"), nb::arg("tets"), nb::arg("region"),
        nb::arg("faces"), nb::arg("face_patch"), nb::arg("q_edges"), nb::arg("dihedral_bins") = 36,
        nb::arg("diameter_bins") = 20, nb::arg("q_ranks") = std::vector<int64_t>(),
        nb::arg("threads") = 0,
        "The figures of the statistics JSON in one parallel pass over the tets and one over the "
        "faces, without per-tet arrays: totals and per-region sums (n_tets, volume, q_sum, "
        "diameter_sum), per-patch n_faces and area, minima and maxima, histograms of q (over "
        "q_edges), of all dihedral angles and of D (over diameter_edges, numpy.linspace from min "
        "to max D), validity counts and q at the given 0-based ranks of the sorted q. Same "
        "results for any thread count. points N by 3 float64, tets M by 4 int32, region M int8, "
        "faces K by 3 int32, face_patch K int8, all C-contiguous.");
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
