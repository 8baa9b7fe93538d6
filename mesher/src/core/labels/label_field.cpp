#include "labels/label_field.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "base/common.hpp"

namespace bcc {

namespace {
constexpr int64_t kBlock = 4;          // voxels per axis of a block of LabelField::mixed
constexpr uint16_t kMixed = 0xFFFF;    // a block of more than one material
constexpr int kMaxMaterials = 32766;   // material indices below the open code of label clips
}  // namespace

LabelField::LabelField(const int32_t* labels, const int64_t shape[3], const double spacing[3],
                       const double origin[3]) {
  for (int a = 0; a < 3; ++a) {
    n_[a] = shape[2 - a];
    s_[a] = spacing[a];
    o_[a] = origin[a];
    if (n_[a] < 1) throw InputError("label volume: every axis needs at least one voxel");
    if (!(s_[a] > 0) || !std::isfinite(s_[a])) throw InputError("spacing must be finite and > 0");
    if (!std::isfinite(o_[a])) throw InputError("origin must be finite");
  }
  voxel_size_ = std::min(s_[0], std::min(s_[1], s_[2]));
  const std::size_t n = std::size_t(n_[0] * n_[1] * n_[2]);
  values_.assign(labels, labels + n);
  std::sort(values_.begin(), values_.end());
  values_.erase(std::unique(values_.begin(), values_.end()), values_.end());
  if (int(values_.size()) > kMaxMaterials)
    throw InputError("label volume: more than 32766 distinct labels");
  m_.resize(n);
  counts_.assign(values_.size(), 0);
  for (std::size_t i = 0; i < n; ++i) {
    const uint16_t k = uint16_t(std::lower_bound(values_.begin(), values_.end(), labels[i]) - values_.begin());
    m_[i] = k;
    counts_[k] += 1;
  }
  build_blocks();
}

void LabelField::build_blocks() {
  for (int a = 0; a < 3; ++a) nb_[a] = (n_[a] + kBlock - 1) / kBlock;
  block_.assign(std::size_t(nb_[0] * nb_[1] * nb_[2]), 0);
  for (int64_t bz = 0; bz < nb_[2]; ++bz)
    for (int64_t by = 0; by < nb_[1]; ++by)
      for (int64_t bx = 0; bx < nb_[0]; ++bx) {
        const uint16_t first = at(bx * kBlock, by * kBlock, bz * kBlock);
        uint16_t b = first;
        for (int64_t z = bz * kBlock; z < std::min(n_[2], (bz + 1) * kBlock) && b != kMixed; ++z)
          for (int64_t y = by * kBlock; y < std::min(n_[1], (by + 1) * kBlock) && b != kMixed; ++y)
            for (int64_t x = bx * kBlock; x < std::min(n_[0], (bx + 1) * kBlock); ++x)
              if (at(x, y, z) != first) { b = kMixed; break; }
        block_[std::size_t((bz * nb_[1] + by) * nb_[0] + bx)] = b;
      }
}

int LabelField::fields(const Vec3& p, uint16_t mat[8], double f[8]) const {
  int64_t i0[3], i1[3];
  double t[3];
  for (int a = 0; a < 3; ++a) {
    double u = (p[a] - o_[a]) / s_[a] - 0.5;
    const double hi = double(n_[a] - 1);
    u = u < 0 ? 0 : (u > hi ? hi : u);
    if (!(u >= 0)) u = 0;
    int64_t i = int64_t(u);
    if (i > n_[a] - 2) i = std::max<int64_t>(0, n_[a] - 2);
    i0[a] = i;
    i1[a] = std::min(i + 1, n_[a] - 1);
    t[a] = u - double(i);
  }
  int n = 0;
  for (int c = 0; c < 8; ++c) {
    const int bx = c & 1, by = (c >> 1) & 1, bz = (c >> 2) & 1;
    const double w = (bx ? t[0] : 1 - t[0]) * (by ? t[1] : 1 - t[1]) * (bz ? t[2] : 1 - t[2]);
    if (w <= 0) continue;
    const uint16_t m = at(bx ? i1[0] : i0[0], by ? i1[1] : i0[1], bz ? i1[2] : i0[2]);
    int j = 0;
    while (j < n && mat[j] != m) ++j;
    if (j == n) { mat[n] = m; f[n] = 0; ++n; }
    f[j] += w;
  }
  return n;
}

int LabelField::material_at(const Vec3& p) const {
  uint16_t mat[8];
  double f[8];
  const int n = fields(p, mat, f);
  int best = -1;
  double fb = -1;
  for (int j = 0; j < n; ++j)
    if (f[j] > fb || (f[j] == fb && mat[j] < best)) { fb = f[j]; best = mat[j]; }
  return best < 0 ? 0 : best;
}

bool LabelField::mixed(const Vec3& lo, const Vec3& hi) const {
  int64_t b0[3], b1[3];
  for (int a = 0; a < 3; ++a) {
    const double u0 = std::floor((lo[a] - o_[a]) / s_[a] - 0.5), u1 = std::ceil((hi[a] - o_[a]) / s_[a] - 0.5);
    if (!(u0 <= u1)) return true;  // NaN or inverted box: no claim
    const double top = double(n_[a] - 1);
    b0[a] = int64_t(std::clamp(u0, 0.0, top)) / kBlock;
    b1[a] = int64_t(std::clamp(u1, 0.0, top)) / kBlock;
  }
  const uint16_t first = block_[std::size_t((b0[2] * nb_[1] + b0[1]) * nb_[0] + b0[0])];
  if (first == kMixed) return true;
  for (int64_t bz = b0[2]; bz <= b1[2]; ++bz)
    for (int64_t by = b0[1]; by <= b1[1]; ++by)
      for (int64_t bx = b0[0]; bx <= b1[0]; ++bx)
        if (block_[std::size_t((bz * nb_[1] + by) * nb_[0] + bx)] != first) return true;
  return false;
}

double LabelClipIndicator::value(const Vec3& p) const {
  uint16_t mat[8];
  double f[8];
  const int n = f_.fields(p, mat, f);
  double own = 0, other = 0;
  bool any = false;
  for (int j = 0; j < n; ++j) {
    if (mat[j] == k_) { own = f[j]; any = true; }
    else if (mat[j] > k_) { other = std::max(other, f[j]); any = true; }
  }
  return any ? other - own : 1.0;
}

double LabelRefineIndicator::value(const Vec3& p) const {
  uint16_t mat[8];
  double f[8];
  const int n = f_.fields(p, mat, f);
  double first = 0, second = 0;
  for (int j = 0; j < n; ++j) {
    if (f[j] > first) { second = first; first = f[j]; }
    else if (f[j] > second) second = f[j];
  }
  return second - first;
}

double LabelPairIndicator::value(const Vec3& p) const {
  uint16_t mat[8];
  double f[8];
  const int n = f_.fields(p, mat, f);
  int first = -1, second = -1;
  for (int j = 0; j < n; ++j) {
    if (first < 0 || f[j] > f[first] || (f[j] == f[first] && mat[j] < mat[first])) { second = first; first = j; }
    else if (second < 0 || f[j] > f[second] || (f[j] == f[second] && mat[j] < mat[second])) second = j;
  }
  if (second < 0) return first >= 0 && mat[first] == 0 ? -1.0 : 1.0;
  return mat[first] < mat[second] ? f[second] - f[first] : f[first] - f[second];
}

BoxClass LabelRefineIndicator::classify_box(const Vec3& lo, const Vec3& hi) const {
  return f_.mixed(lo, hi) ? BoxClass::Mixed : BoxClass::Inside;
}

double ObjectsRefineIndicator::value(const Vec3& p) const {
  double m = 1e300, sign = 1;
  for (const Indicator* o : o_) {
    const double v = o->value(p);
    if (v == 0) return 0;
    if (v < 0) sign = -sign;
    m = std::min(m, std::fabs(v));
  }
  return sign * m;
}

BoxClass ObjectsRefineIndicator::classify_box(const Vec3& lo, const Vec3& hi) const {
  bool unknown = false;
  for (const Indicator* o : o_) {
    const BoxClass c = o->classify_box(lo, hi);
    if (c == BoxClass::Mixed) return BoxClass::Mixed;
    unknown |= c == BoxClass::Unknown;
  }
  return unknown ? BoxClass::Unknown : BoxClass::Outside;
}

}  // namespace bcc
