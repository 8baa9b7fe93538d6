// Indicator objects built from Python: the CSG program (mesher/csg.py compiles it) and voxel
// arrays with an inside rule. Both derive from the bound base _core.Indicator (values, voxel_size).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <array>
#include <cmath>
#include <memory>

#include "indicator/csg.hpp"
#include "indicator/voxel_indicator.hpp"
#include "registry.hpp"

namespace nb = nanobind;

namespace {

using F64Rows3 = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using F64Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I64Rows2 = nb::ndarray<const int64_t, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;

bcc::Vec3 vec3(const std::array<double, 3>& a) { return {a[0], a[1], a[2]}; }

bcc::VoxelDtype voxel_dtype(const nb::dlpack::dtype& t) {
  using C = nb::dlpack::dtype_code;
  const auto code = static_cast<C>(t.code);
  if (t.lanes == 1) {
    if ((code == C::UInt || code == C::Bool) && t.bits == 8) return bcc::VoxelDtype::U8;
    if (code == C::Int && t.bits == 8) return bcc::VoxelDtype::I8;
    if (code == C::UInt && t.bits == 16) return bcc::VoxelDtype::U16;
    if (code == C::Int && t.bits == 16) return bcc::VoxelDtype::I16;
    if (code == C::UInt && t.bits == 32) return bcc::VoxelDtype::U32;
    if (code == C::Int && t.bits == 32) return bcc::VoxelDtype::I32;
    if (code == C::UInt && t.bits == 64) return bcc::VoxelDtype::U64;
    if (code == C::Int && t.bits == 64) return bcc::VoxelDtype::I64;
    if (code == C::Float && t.bits == 32) return bcc::VoxelDtype::F32;
    if (code == C::Float && t.bits == 64) return bcc::VoxelDtype::F64;
  }
  throw bcc::InputError("voxel array: unsupported dtype (use bool, (u)int8..64, float32 or float64)");
}

bcc::VoxelRule voxel_rule(const std::string& rule, double threshold, double lo, double hi,
                          const std::vector<double>& labels) {
  bcc::VoxelRule r;
  if (rule == "bool") {
    r.kind = bcc::VoxelRuleKind::Above;
    r.threshold = 0.5;
  } else if (rule == "above") {
    r.kind = bcc::VoxelRuleKind::Above;
    r.threshold = threshold;
  } else if (rule == "below") {
    r.kind = bcc::VoxelRuleKind::Below;
    r.threshold = threshold;
  } else if (rule == "level_set") {
    r.kind = bcc::VoxelRuleKind::Below;
    r.threshold = 0.0;
  } else if (rule == "interval") {
    r.kind = bcc::VoxelRuleKind::Interval;
    r.lo = lo;
    r.hi = hi;
  } else if (rule == "labels") {
    r.kind = bcc::VoxelRuleKind::Labels;
    r.labels = labels;
    if (labels.empty()) throw bcc::InputError("labels: give at least one label");
  } else {
    throw bcc::InputError("unknown inside rule '" + rule + "' (bool, above, below, interval, labels, level_set)");
  }
  if (!std::isfinite(r.threshold) || !std::isfinite(r.lo) || !std::isfinite(r.hi))
    throw bcc::InputError("inside rule: thresholds must be finite");
  return r;
}

int classify(const bcc::Indicator& ind, const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  return static_cast<int>(ind.classify_box(vec3(lo), vec3(hi)));
}

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.attr("BOX_UNKNOWN") = static_cast<int>(bcc::BoxClass::Unknown);
  m.attr("BOX_INSIDE") = static_cast<int>(bcc::BoxClass::Inside);
  m.attr("BOX_OUTSIDE") = static_cast<int>(bcc::BoxClass::Outside);
  m.attr("BOX_MIXED") = static_cast<int>(bcc::BoxClass::Mixed);

  nb::class_<bcc::CsgIndicator, bcc::Indicator>(m, "CsgIndicator",
                                                "CSG indicator: a flat postfix program (see core/csg.hpp).")
      .def(
          "__init__",
          [](bcc::CsgIndicator* self, I64Rows2 ops, F64Vec params, std::vector<F64Rows3> pack_centers,
             std::vector<F64Vec> pack_radii, int threads) {
            if (pack_centers.size() != pack_radii.size())
              throw bcc::InputError("csg: pack_centers and pack_radii differ in length");
            std::vector<int64_t> o(ops.data(), ops.data() + 2 * ops.shape(0));
            std::vector<double> p(params.data(), params.data() + params.shape(0));
            std::vector<bcc::SpherePack> packs;
            packs.reserve(pack_centers.size());
            {
              nb::gil_scoped_release release;
              for (std::size_t i = 0; i < pack_centers.size(); ++i) {
                if (pack_centers[i].shape(0) != pack_radii[i].shape(0))
                  throw bcc::InputError("spheres: centers and radii differ in length");
                packs.emplace_back(pack_centers[i].data(), pack_radii[i].data(), pack_radii[i].shape(0), threads);
              }
            }
            new (self) bcc::CsgIndicator(std::move(o), std::move(p), std::move(packs), threads);
          },
          nb::arg("ops"), nb::arg("params"), nb::arg("pack_centers") = std::vector<F64Rows3>(),
          nb::arg("pack_radii") = std::vector<F64Vec>(), nb::arg("threads") = 0)
      .def("classify_box", &classify, nb::arg("lo"), nb::arg("hi"),
           "Conservative class of the box [lo, hi]: BOX_INSIDE, BOX_OUTSIDE or BOX_MIXED.")
      .def_prop_ro("n_ops", &bcc::CsgIndicator::size);

  nb::class_<bcc::VoxelIndicator, bcc::Indicator>(
      m, "VoxelIndicator",
      "Voxel indicator over an array [z, y, x] (kept alive, not copied) with an inside rule: "
      "'bool' (>= 0.5), 'above' (v >= threshold), 'below' (v <= threshold), 'interval' (lo <= v <= hi), "
      "'labels' (nearest voxel in labels), 'level_set' (v <= 0).")
      .def(
          "__init__",
          [](bcc::VoxelIndicator* self, nb::ndarray<nb::ro, nb::ndim<3>, nb::device::cpu> array, std::array<double, 3> spacing,
             std::array<double, 3> origin, const std::string& rule, double threshold, double lo, double hi,
             std::vector<double> labels, int threads) {
            bcc::VoxelGrid g;
            g.data = array.data();
            g.dtype = voxel_dtype(array.dtype());
            for (int a = 0; a < 3; ++a) {
              g.shape[a] = static_cast<int64_t>(array.shape(a));
              g.strides[a] = static_cast<int64_t>(array.stride(a));
              g.spacing[a] = spacing[a];
              g.origin[a] = origin[a];
            }
            bcc::VoxelRule r = voxel_rule(rule, threshold, lo, hi, labels);
            nb::gil_scoped_release release;
            new (self) bcc::VoxelIndicator(g, std::move(r), threads);
          },
          nb::arg("array"), nb::arg("spacing"), nb::arg("origin"), nb::arg("rule"), nb::arg("threshold") = 0.5,
          nb::arg("lo") = 0.0, nb::arg("hi") = 0.0, nb::arg("labels") = std::vector<double>(),
          nb::arg("threads") = 0, nb::keep_alive<1, 2>())
      .def("classify_box", &classify, nb::arg("lo"), nb::arg("hi"),
           "Conservative class of the box [lo, hi]: BOX_INSIDE, BOX_OUTSIDE or BOX_MIXED.")
      .def(
          "samples",
          [](const bcc::VoxelIndicator& ind, F64Rows3 pts) {
            const std::size_t n = pts.shape(0);
            auto* out = new std::vector<double>(n);
            for (std::size_t i = 0; i < n; ++i)
              (*out)[i] = ind.sample(bcc::Vec3(pts(i, 0), pts(i, 1), pts(i, 2)));
            nb::capsule owner(out, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
            return nb::ndarray<nb::numpy, double, nb::ndim<1>>(out->data(), {n}, owner);
          },
          nb::arg("points"), "Trilinearly interpolated raw values (before the inside rule) at n by 3 points.");
});
