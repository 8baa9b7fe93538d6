// Binding of the labelled-volume and the CSG materials' pipelines: _core.generate_labels(labels, spacing, origin, box_lo,
// box_hi, keep, options, progress) -> the mesh dict plus material (M,) i32, face_material (K,) i32,
// face_other (K,) i32 (material indices: positions in `label_values`), label_values, voxel_counts.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <vector>

#include "labels/label_conform.hpp"
#include "options_dict.hpp"
#include "registry.hpp"
#include "run_core.hpp"

namespace nb = nanobind;

namespace {

// Runs a multi-material mesh (run_core's dict) and adds its material, face_material and
// face_other arrays, which the two-material dict does not have.
template <class Generate>
nb::dict run_materials(nb::object progress, Generate generate) {
  std::vector<int32_t> material, face_material, face_other;
  nb::dict out = bccbind::run_core(progress, [&](const bcc::Progress& p) {
    bcc::TetMesh m = generate(p);
    material = std::move(m.material);
    face_material = std::move(m.face_material);
    face_other = std::move(m.face_other);
    return m;
  });
  out["material"] = bccbind::to_numpy(std::move(material));
  out["face_material"] = bccbind::to_numpy(std::move(face_material));
  out["face_other"] = bccbind::to_numpy(std::move(face_other));
  return out;
}


using I32Vol = nb::ndarray<const int32_t, nb::ndim<3>, nb::c_contig, nb::device::cpu>;

nb::dict generate_labels(I32Vol labels, std::vector<double> spacing, std::vector<double> origin,
                         std::vector<double> lo, std::vector<double> hi, std::vector<int32_t> keep_labels,
                         nb::dict options, nb::object progress) {
  if (spacing.size() != 3 || origin.size() != 3) throw bcc::InputError("spacing and origin need 3 values each");
  const int64_t shape[3] = {int64_t(labels.shape(0)), int64_t(labels.shape(1)), int64_t(labels.shape(2))};
  const bcc::LabelField field(labels.data(), shape, spacing.data(), origin.data());
  const bcc::MeshOptions opt = bccbind::options_from_dict(options);
  const bcc::Box box = bccbind::make_box(lo, hi);
  const std::vector<int32_t>& values = field.label_values();
  std::vector<uint8_t> keep(values.size(), keep_labels.empty() ? 1 : 0);
  for (int32_t l : keep_labels)
    for (std::size_t m = 0; m < values.size(); ++m)
      if (values[m] == l) keep[m] = 1;
  nb::dict out = run_materials(progress, [&](const bcc::Progress& p) {
    return bcc::generate_labels(field, box, opt, keep, p);
  });
  out["label_values"] = values;
  out["voxel_counts"] = field.voxel_counts();
  return out;
}

// Objects in priority order (CSG materials): keep lists the material indices to keep (the
// objects 0 .. N-1, the rest of the box N); the dict carries material, face_material, face_other.
nb::dict generate_objects(nb::list objects, std::vector<double> lo, std::vector<double> hi,
                          std::vector<int32_t> keep_idx, nb::dict options, nb::object progress) {
  std::vector<const bcc::Indicator*> obj;
  for (nb::handle h : objects) obj.push_back(&nb::cast<const bcc::Indicator&>(h));
  const bcc::MeshOptions opt = bccbind::options_from_dict(options);
  const bcc::Box box = bccbind::make_box(lo, hi);
  std::vector<uint8_t> keep(obj.size() + 1, 0);
  for (int32_t k : keep_idx)
    if (k >= 0 && std::size_t(k) < keep.size()) keep[std::size_t(k)] = 1;
  nb::dict out = run_materials(progress, [&](const bcc::Progress& p) {
    return bcc::generate_objects(obj, box, opt, keep, p);
  });
  return out;
}

}  // namespace

static bccbind::Registrar reg([](nb::module_& m) {
  m.def("generate_labels", &generate_labels, nb::arg("labels"), nb::arg("spacing"), nb::arg("origin"),
        nb::arg("box_lo"), nb::arg("box_hi"), nb::arg("keep"), nb::arg("options"),
        nb::arg("progress") = nb::none(),
        "The pipeline of a labelled volume (int32 [z, y, x]): every label a conforming region.");
  m.def("generate_objects", &generate_objects, nb::arg("objects"), nb::arg("box_lo"), nb::arg("box_hi"),
        nb::arg("keep"), nb::arg("options"), nb::arg("progress") = nb::none(),
        "The pipeline of objects in priority order (Indicators), the rest of the box the last material.");
});
