// The indicator of a labelled volume (docs/labels.md): every label's mask interpolated
// trilinearly between voxel centres, the material at a point being the label whose field is the
// largest (as in lattice cleaving), ties going to the label that comes first.
//
// Voxel (i, j, k) is the cube [origin + (k, j, i) s, origin + (k+1, j+1, i+1) s] as for
// VoxelIndicator (voxel_indicator.hpp); its label sits at the cube centre, and in the outer half
// voxel the fields are clamped (nearest centre). Labels are any 32-bit integers; they are
// numbered by ascending value (the material index, 0 .. N-1, N up to 32 766).
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "indicator/indicator.hpp"

namespace bcc {

class LabelField {
 public:
  // labels: nz * ny * nx values, [z, y, x] C order; spacing (sx, sy, sz); origin (x, y, z).
  LabelField(const int32_t* labels, const int64_t shape[3], const double spacing[3], const double origin[3]);

  int n_materials() const { return int(values_.size()); }
  const std::vector<int32_t>& label_values() const { return values_; }  // ascending
  double voxel_size() const { return voxel_size_; }
  // voxels of each material
  const std::vector<int64_t>& voxel_counts() const { return counts_; }

  // The (at most 8) materials whose fields are non-zero at p and their fields (sum of the
  // trilinear weights of their voxels); returns their number.
  int fields(const Vec3& p, uint16_t mat[8], double f[8]) const;
  // The material at p: the largest field, ties to the smaller index.
  int material_at(const Vec3& p) const;
  // Does the box [lo, hi] hold more than one material in the voxels its fields depend on?
  bool mixed(const Vec3& lo, const Vec3& hi) const;

 private:
  std::vector<uint16_t> m_;  // material index per voxel, [z, y, x]
  std::vector<int32_t> values_;
  std::vector<int64_t> counts_;
  int64_t n_[3];             // voxels per axis x, y, z
  double s_[3], o_[3];
  double voxel_size_ = 1;
  // per block of kBlock^3 voxels: its one material, or kMixed
  std::vector<uint16_t> block_;
  int64_t nb_[3];
  uint16_t at(int64_t x, int64_t y, int64_t z) const { return m_[std::size_t((z * n_[1] + y) * n_[0] + x)]; }
  void build_blocks();
};

// The clip indicator of material k against the materials after it (docs/labels.md):
// value = max over m > k of field_m - field_k (< 0 where k has the largest field among the
// materials not yet assigned). Where none of them has a field, +1.
class LabelClipIndicator : public Indicator {
 public:
  LabelClipIndicator(const LabelField& f, int k) : f_(f), k_(k) {}
  double value(const Vec3& p) const override;
  double voxel_size() const override { return f_.voxel_size(); }

 private:
  const LabelField& f_;
  int k_;
};

// What the refinement sees of a labelled volume: value = (second largest field) - (largest
// field), <= 0 and 0 on every interface, and classify_box Mixed where a box holds two materials
// (the refinement refines those to h_surface, refine.md).
class LabelRefineIndicator : public Indicator {
 public:
  explicit LabelRefineIndicator(const LabelField& f) : f_(f) {}
  double value(const Vec3& p) const override;
  BoxClass classify_box(const Vec3& lo, const Vec3& hi) const override;
  double voxel_size() const override { return f_.voxel_size(); }

 private:
  const LabelField& f_;
};

// The smoothing's surface of a labelled mesh (docs/labels.md, smoothing): of the two largest
// fields at a point, (field of the later material) - (field of the earlier one). Its zero near a
// node between two materials is their interface, where a moved node is re-projected; the nodes
// of three or more materials do not move.
class LabelPairIndicator : public Indicator {
 public:
  explicit LabelPairIndicator(const LabelField& f) : f_(f) {}
  double value(const Vec3& p) const override;
  double voxel_size() const override { return f_.voxel_size(); }

 private:
  const LabelField& f_;
};

// What the refinement sees of several objects: |value| is the smallest of theirs and its sign the
// product of their signs, so that it changes sign across every object's surface; classify_box
// Mixed where any object's is.
class ObjectsRefineIndicator : public Indicator {
 public:
  explicit ObjectsRefineIndicator(std::vector<const Indicator*> objects) : o_(std::move(objects)) {}
  double value(const Vec3& p) const override;
  BoxClass classify_box(const Vec3& lo, const Vec3& hi) const override;
  double voxel_size() const override { return 0.0; }

 private:
  std::vector<const Indicator*> o_;
};

// No zero anywhere: a smoothing surface that keeps every interface node in place.
class NoSurfaceIndicator : public Indicator {
 public:
  double value(const Vec3&) const override { return 1.0; }
};

}  // namespace bcc
