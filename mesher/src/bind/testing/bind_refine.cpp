// Test entries of the lattice and the red-green refinement: build_template (the template mesh
// alone), roughness (sigma of one tet), and two analytic indicators (PlaneIndicator,
// SphereIndicator).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include <array>
#include <cmath>
#include <optional>
#include <vector>

#include "indicator/indicator.hpp"
#include "options_dict.hpp"
#include "refine/refine.hpp"
#include "arrays.hpp"
#include "registry.hpp"
#include "refine/roughness.hpp"

namespace nb = nanobind;

namespace {

using bccbind::to_numpy;

nb::dict to_dict(const std::map<std::string, double>& m) {
  nb::dict d;
  for (const auto& [k, v] : m) d[k.c_str()] = v;
  return d;
}

// Half-space below the plane through `point` with normal `normal`; the value is the
// signed distance (negative on the side opposite to the normal).
class PlaneIndicator : public bcc::Indicator {
 public:
  PlaneIndicator(std::array<double, 3> p, std::array<double, 3> n) : p_(p[0], p[1], p[2]) {
    const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (!(l > 0)) throw bcc::InputError("plane normal must be non-zero");
    n_ = bcc::Vec3(n[0] / l, n[1] / l, n[2] / l);
  }
  double value(const bcc::Vec3& q) const override { return bcc::dot(q - p_, n_); }
  bcc::BoxClass classify_box(const bcc::Vec3& lo, const bcc::Vec3& hi) const override {
    const bcc::Vec3 c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
    const double v = value(c), r = h.x * std::fabs(n_.x) + h.y * std::fabs(n_.y) + h.z * std::fabs(n_.z);
    return v > r ? bcc::BoxClass::Outside : (v < -r ? bcc::BoxClass::Inside : bcc::BoxClass::Mixed);
  }

 private:
  bcc::Vec3 p_, n_;
};

// Ball (or its complement with inside=False); value |q - c| - r.
class SphereIndicator : public bcc::Indicator {
 public:
  SphereIndicator(std::array<double, 3> c, double r, bool inside, bool classify)
      : c_(c[0], c[1], c[2]), r_(r), s_(inside ? 1 : -1), classify_(classify) {
    if (!(r > 0)) throw bcc::InputError("sphere radius must be positive");
  }
  double value(const bcc::Vec3& q) const override { return s_ * (bcc::norm(q - c_) - r_); }
  bcc::BoxClass classify_box(const bcc::Vec3& lo, const bcc::Vec3& hi) const override {
    if (!classify_) return bcc::BoxClass::Unknown;
    double dmin = 0, dmax = 0;
    for (int d = 0; d < 3; ++d) {
      const double a = lo[d] - c_[d], b = hi[d] - c_[d];
      const double near = (a > 0) ? a : (b < 0 ? -b : 0);
      const double far = std::max(std::fabs(a), std::fabs(b));
      dmin += near * near;
      dmax += far * far;
    }
    dmin = std::sqrt(dmin);
    dmax = std::sqrt(dmax);
    if (dmax < r_) return s_ > 0 ? bcc::BoxClass::Inside : bcc::BoxClass::Outside;
    if (dmin > r_) return s_ > 0 ? bcc::BoxClass::Outside : bcc::BoxClass::Inside;
    return bcc::BoxClass::Mixed;
  }

 private:
  bcc::Vec3 c_;
  double r_, s_;
  bool classify_;
};

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  nb::class_<PlaneIndicator, bcc::Indicator>(m, "PlaneIndicator",
                                             "Half-space {(x - point) . normal < 0}, value = signed distance.")
      .def(nb::init<std::array<double, 3>, std::array<double, 3>>(), nb::arg("point"), nb::arg("normal"));
  nb::class_<SphereIndicator, bcc::Indicator>(m, "SphereIndicator",
                                              "Ball (inside=True) or its complement; value = |x - c| - r;\n"
                                              "classify=False makes classify_box answer Unknown.")
      .def(nb::init<std::array<double, 3>, double, bool, bool>(), nb::arg("center"), nb::arg("radius"),
           nb::arg("inside") = true, nb::arg("classify") = true);

  m.def(
      "build_template",
      [](const bcc::Indicator& ind, std::array<double, 3> lo, std::array<double, 3> hi, nb::dict options,
         nb::object progress) {
        const bcc::MeshOptions opt = bccbind::options_from_dict(options);
        const bcc::Box box{bcc::Vec3(lo[0], lo[1], lo[2]), bcc::Vec3(hi[0], hi[1], hi[2])};
        std::optional<nb::object> raised;
        bcc::Progress prog;
        if (!progress.is_none()) {
          prog = bcc::Progress([&](const char* stage, double f) -> bool {
            nb::gil_scoped_acquire gil;
            try {
              nb::object r = progress(stage, f);
              return r.is_none() || nb::cast<bool>(r);
            } catch (nb::python_error& e) {
              raised = nb::borrow(e.value());
              return false;
            }
          });
        }
        bcc::TemplateMesh M;
        try {
          nb::gil_scoped_release release;
          M = bcc::build_template(ind, box, opt, prog);
        } catch (const bcc::Cancelled&) {
          if (raised) {
            PyErr_SetObject((PyObject*)Py_TYPE(raised->ptr()), raised->ptr());
            throw nb::python_error();
          }
          throw;
        }
        const std::size_t N = M.n_points(), T = M.n_tets();
        nb::dict out;
        out["points"] = to_numpy(std::move(M.points), N, 3);
        out["tets"] = to_numpy(std::move(M.tets), T, 4);
        out["node_value"] = to_numpy(std::move(M.node_value), N, 0);
        out["node_box"] = to_numpy(std::move(M.node_box), N, 0);
        out["tet_level"] = to_numpy(std::move(M.tet_level), T, 0);
        out["a"] = M.a;
        out["levels"] = M.levels;
        out["timings_s"] = to_dict(M.timings_s);
        out["info"] = to_dict(M.info);
        return out;
      },
      nb::arg("indicator"), nb::arg("box_lo"), nb::arg("box_hi"), nb::arg("options"), nb::arg("progress") = nb::none(),
      "Template mesh (BCC lattice + red-green refinement, not yet boundary conforming) as a dict of numpy arrays:\n"
      "points (N,3) f64, tets (M,4) i32 positively oriented, node_value (N,) f64, node_box (N,) u8 (bit f: on box\n"
      "face f = xmin, xmax, ymin, ymax, zmin, zmax), tet_level (M,) i8, a, levels, timings_s, info.");

  m.def(
      "roughness",
      [](const bcc::Indicator& ind, nb::ndarray<const double, nb::shape<4, 3>, nb::c_contig, nb::device::cpu> tet,
         double voxel, std::optional<std::array<double, 3>> origin) {
        if (!(voxel > 0)) throw bcc::InputError("voxel must be positive");
        bcc::Vec3 p[4];
        double v[4];
        for (int i = 0; i < 4; ++i) {
          p[i] = bcc::Vec3(tet(i, 0), tet(i, 1), tet(i, 2));
          v[i] = ind.value(p[i]);
        }
        const bcc::Vec3 g0 = origin ? bcc::Vec3((*origin)[0], (*origin)[1], (*origin)[2]) : bcc::Vec3(0.5 * voxel, 0.5 * voxel, 0.5 * voxel);
        std::vector<double> scratch;
        bcc::RoughnessSample r;
        {
          nb::gil_scoped_release release;
          r = bcc::surface_roughness(ind, p, v, voxel, g0, scratch);
        }
        nb::dict out;
        out["sigma"] = r.sigma;
        out["center"] = std::array<double, 3>{r.q.x, r.q.y, r.q.z};
        out["radius"] = r.radius;
        out["n"] = r.n;
        out["crossing"] = r.crossing;
        return out;
      },
      nb::arg("indicator"), nb::arg("tet"), nb::arg("voxel"), nb::arg("grid_origin") = nb::none(),
      "Local surface roughness sigma (paper §4) of one tet (4 by 3 points) with sample grid spacing voxel\n"
      "(nodes at grid_origin + k*voxel, default voxel/2): dict(sigma, center, radius, n, crossing).");
});
