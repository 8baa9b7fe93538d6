#include "indicator/voxel_indicator.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "base/common.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

class VoxelField {
 public:
  virtual ~VoxelField() = default;
  virtual double value(const Vec3& p) const = 0;
  virtual double sample(const Vec3& p) const = 0;
  virtual BoxClass classify(const Vec3& lo, const Vec3& hi) const = 0;
  double voxel_size = 1;
};

namespace {

constexpr int kBlock = 4;  // voxels per axis of a level-0 pyramid block

// Float bounds that never shrink the interval: min rounded down, max rounded up.
float down(double v) {
  float f = static_cast<float>(v);
  return static_cast<double>(f) > v ? std::nextafter(f, -std::numeric_limits<float>::infinity()) : f;
}
float up(double v) {
  float f = static_cast<float>(v);
  return static_cast<double>(f) < v ? std::nextafter(f, std::numeric_limits<float>::infinity()) : f;
}

template <class T>
class VoxelFieldT final : public VoxelField {
 public:
  VoxelFieldT(const VoxelGrid& g, VoxelRule rule, int threads) : rule_(std::move(rule)) {
    d_ = static_cast<const T*>(g.data);
    // internal axis order a = 0, 1, 2 is x, y, z; the array is [z, y, x]
    for (int a = 0; a < 3; ++a) {
      n_[a] = g.shape[2 - a];
      st_[a] = g.strides[2 - a];
      s_[a] = g.spacing[a];
      o_[a] = g.origin[a];
      if (n_[a] < 1) throw InputError("voxel array: every axis needs at least one voxel");
      if (!(s_[a] > 0) || !std::isfinite(s_[a])) throw InputError("spacing must be finite and > 0");
      if (!std::isfinite(o_[a])) throw InputError("origin must be finite");
    }
    voxel_size = std::min(s_[0], std::min(s_[1], s_[2]));
    for (int a = 0; a < 3; ++a) {  // per-axis constants of sample() and classify()
      hi_[a] = double(n_[a] - 1);
      imax_[a] = std::max<int64_t>(0, n_[a] - 2);
      step_[a] = n_[a] > 1 ? st_[a] : 0;
    }
    labels_ = rule_.kind == VoxelRuleKind::Labels;
    if (labels_) {
      std::sort(rule_.labels.begin(), rule_.labels.end());
      if (sizeof(T) <= 2 && std::numeric_limits<T>::is_integer) {
        lut_.assign(65536, 0);
        for (double l : rule_.labels)
          if (l == std::floor(l) && l >= double(std::numeric_limits<T>::min()) &&
              l <= double(std::numeric_limits<T>::max()))
            lut_[static_cast<std::size_t>(static_cast<int64_t>(l) - int64_t(std::numeric_limits<T>::min()))] = 1;
      }
    } else if (rule_.kind == VoxelRuleKind::Interval && !(rule_.lo <= rule_.hi)) {
      throw InputError("interval: lo must not exceed hi");
    }
    build_pyramid(threads);
  }

  double sample(const Vec3& p) const override {
    int64_t i0[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
      double u = (p[a] - o_[a]) / s_[a] - 0.5;
      u = u < 0 ? 0 : (u > hi_[a] ? hi_[a] : u);  // clamped in the outer half voxel; NaN-safe below
      if (!(u >= 0)) u = 0;
      int64_t i = static_cast<int64_t>(u);
      if (i > imax_[a]) i = imax_[a];
      i0[a] = i;
      f[a] = u - double(i);  // (0 on an axis of one voxel: u is clamped to 0 there)
    }
    const int64_t dx = step_[0], dy = step_[1], dz = step_[2];
    const T* b = d_ + i0[0] * st_[0] + i0[1] * st_[1] + i0[2] * st_[2];
    double c00 = double(b[0]) + f[0] * (double(b[dx]) - double(b[0]));
    double c10 = double(b[dy]) + f[0] * (double(b[dy + dx]) - double(b[dy]));
    double c01 = double(b[dz]) + f[0] * (double(b[dz + dx]) - double(b[dz]));
    double c11 = double(b[dz + dy]) + f[0] * (double(b[dz + dy + dx]) - double(b[dz + dy]));
    double c0 = c00 + f[1] * (c10 - c00);
    double c1 = c01 + f[1] * (c11 - c01);
    return c0 + f[2] * (c1 - c0);
  }

  double value(const Vec3& p) const override {
    switch (rule_.kind) {
      case VoxelRuleKind::Above: return rule_.threshold - sample(p);
      case VoxelRuleKind::Below: return sample(p) - rule_.threshold;
      case VoxelRuleKind::Interval: {
        double v = sample(p);
        return std::max(rule_.lo - v, v - rule_.hi);
      }
      case VoxelRuleKind::Labels: {
        int64_t idx[3];
        for (int a = 0; a < 3; ++a) {
          double u = std::floor((p[a] - o_[a]) / s_[a]);
          idx[a] = u <= 0 ? 0 : (u >= double(n_[a] - 1) ? n_[a] - 1 : static_cast<int64_t>(u));
        }
        return in_set(at(idx[0], idx[1], idx[2])) ? -1.0 : 1.0;
      }
    }
    return 1.0;
  }

  BoxClass classify(const Vec3& lo, const Vec3& hi) const override {
    int64_t a0[3], a1[3];
    for (int a = 0; a < 3; ++a) {
      double u0, u1;
      if (labels_) {  // the voxels whose cubes the box touches
        u0 = std::floor((lo[a] - o_[a]) / s_[a]);
        u1 = std::floor((hi[a] - o_[a]) / s_[a]);
      } else {  // the centres whose trilinear cells the box touches
        u0 = std::floor((lo[a] - o_[a]) / s_[a] - 0.5);
        u1 = std::ceil((hi[a] - o_[a]) / s_[a] - 0.5);
      }
      if (!(u0 <= u1)) return BoxClass::Mixed;  // NaN or inverted box: no claim
      a0[a] = static_cast<int64_t>(std::clamp(u0, 0.0, hi_[a]));
      a1[a] = static_cast<int64_t>(std::clamp(u1, 0.0, hi_[a]));
    }
    double mn, mx;
    // (a range that reaches the threshold from both sides is Mixed: the scan may stop there)
    const bool one_level = rule_.kind == VoxelRuleKind::Above || rule_.kind == VoxelRuleKind::Below;
    range(a0, a1, mn, mx, one_level ? rule_.threshold : std::numeric_limits<double>::quiet_NaN());
    switch (rule_.kind) {
      case VoxelRuleKind::Above:
        if (mn > rule_.threshold) return BoxClass::Inside;
        if (mx < rule_.threshold) return BoxClass::Outside;
        return BoxClass::Mixed;
      case VoxelRuleKind::Below:
        if (mx < rule_.threshold) return BoxClass::Inside;
        if (mn > rule_.threshold) return BoxClass::Outside;
        return BoxClass::Mixed;
      case VoxelRuleKind::Interval:
        if (mn > rule_.lo && mx < rule_.hi) return BoxClass::Inside;
        if (mx < rule_.lo || mn > rule_.hi) return BoxClass::Outside;
        return BoxClass::Mixed;
      case VoxelRuleKind::Labels:
        if (mn >= 1) return BoxClass::Inside;
        if (mx <= 0) return BoxClass::Outside;
        return BoxClass::Mixed;
    }
    return BoxClass::Mixed;
  }

 private:
  struct Level {
    int64_t nb[3] = {1, 1, 1};  // blocks per axis (x, y, z)
    int shift = 0;              // a block of this level spans 2^shift voxels per axis
    std::vector<float> mn, mx;  // index (bz * nb[1] + by) * nb[0] + bx
  };

  T at(int64_t x, int64_t y, int64_t z) const { return d_[x * st_[0] + y * st_[1] + z * st_[2]]; }

  bool in_set(T v) const {
    if (!lut_.empty())
      return lut_[static_cast<std::size_t>(int64_t(v) - int64_t(std::numeric_limits<T>::min()))] != 0;
    return std::binary_search(rule_.labels.begin(), rule_.labels.end(), double(v));
  }
  double field(T v) const { return labels_ ? (in_set(v) ? 1.0 : 0.0) : double(v); }

  void build_pyramid(int threads) {
    Level l0;
    l0.shift = 2;
    for (int a = 0; a < 3; ++a) l0.nb[a] = (n_[a] + kBlock - 1) / kBlock;
    const std::size_t nblocks = std::size_t(l0.nb[0] * l0.nb[1] * l0.nb[2]);
    l0.mn.resize(nblocks);
    l0.mx.resize(nblocks);
    std::atomic<bool> nan{false};
    parallel_for(std::size_t(l0.nb[2]), threads, [&](std::size_t b, std::size_t e) {
      for (int64_t bz = int64_t(b); bz < int64_t(e); ++bz)
        for (int64_t by = 0; by < l0.nb[1]; ++by)
          for (int64_t bx = 0; bx < l0.nb[0]; ++bx) {
            double mn = std::numeric_limits<double>::infinity(), mx = -mn;
            bool bad = false;
            for (int64_t z = bz * kBlock; z < std::min(n_[2], (bz + 1) * kBlock); ++z)
              for (int64_t y = by * kBlock; y < std::min(n_[1], (by + 1) * kBlock); ++y)
                for (int64_t x = bx * kBlock; x < std::min(n_[0], (bx + 1) * kBlock); ++x) {
                  double v = field(at(x, y, z));
                  if (v != v) bad = true;
                  mn = std::min(mn, v);
                  mx = std::max(mx, v);
                }
            if (bad) nan = true;
            std::size_t i = std::size_t((bz * l0.nb[1] + by) * l0.nb[0] + bx);
            l0.mn[i] = down(mn);
            l0.mx[i] = up(mx);
          }
    }, 1);
    if (nan) throw InputError("voxel array: contains NaN");
    levels_.push_back(std::move(l0));
    while (levels_.back().nb[0] > 1 || levels_.back().nb[1] > 1 || levels_.back().nb[2] > 1) {
      const Level& p = levels_.back();
      Level c;
      c.shift = p.shift + 1;
      for (int a = 0; a < 3; ++a) c.nb[a] = (p.nb[a] + 1) / 2;
      c.mn.assign(std::size_t(c.nb[0] * c.nb[1] * c.nb[2]), std::numeric_limits<float>::infinity());
      c.mx.assign(c.mn.size(), -std::numeric_limits<float>::infinity());
      for (int64_t z = 0; z < p.nb[2]; ++z)
        for (int64_t y = 0; y < p.nb[1]; ++y)
          for (int64_t x = 0; x < p.nb[0]; ++x) {
            std::size_t pi = std::size_t((z * p.nb[1] + y) * p.nb[0] + x);
            std::size_t ci = std::size_t(((z / 2) * c.nb[1] + y / 2) * c.nb[0] + x / 2);
            c.mn[ci] = std::min(c.mn[ci], p.mn[pi]);
            c.mx[ci] = std::max(c.mx[ci], p.mx[pi]);
          }
      levels_.push_back(std::move(c));
    }
  }

  // min and max of the bounds of the blocks of level L that hold the voxels a0..a1 (a superset's)
  static void block_bounds(const Level& L, const int64_t* a0, const int64_t* a1, double& mn, double& mx) {
    mn = std::numeric_limits<double>::infinity();
    mx = -mn;
    const int sh = L.shift;
    for (int64_t z = a0[2] >> sh; z <= (a1[2] >> sh); ++z)
      for (int64_t y = a0[1] >> sh; y <= (a1[1] >> sh); ++y)
        for (int64_t x = a0[0] >> sh; x <= (a1[0] >> sh); ++x) {
          const std::size_t i = std::size_t((z * L.nb[1] + y) * L.nb[0] + x);
          mn = std::min(mn, double(L.mn[i]));
          mx = std::max(mx, double(L.mx[i]));
        }
  }

  // min and max of the field over the voxels a0..a1 (inclusive, x y z), or over a superset; or,
  // once they reach `stop` from both sides (mn <= stop <= mx), the min and max of the voxels
  // scanned so far (NaN: never). With a stop, the superset's bounds are returned only when both
  // lie on one side of it.
  void range(const int64_t* a0, const int64_t* a1, double& mn, double& mx, double stop) const {
    mn = std::numeric_limits<double>::infinity();
    mx = -mn;
    const int64_t count = (a1[0] - a0[0] + 1) * (a1[1] - a0[1] + 1) * (a1[2] - a0[2] + 1);
    if (count <= 512 && !labels_) {
      // The level-0 blocks that hold the range first: when their bounds lie on one side of
      // `stop`, so does the range, and those bounds (a superset's) classify it the same.
      if (stop == stop) {
        double bmn, bmx;
        block_bounds(levels_[0], a0, a1, bmn, bmx);
        if (bmx < stop || bmn > stop) {
          mn = bmn;
          mx = bmx;
          return;
        }
      }
      // min and max in T, row by row (the same values: converting to double keeps the order)
      T vmin = at(a0[0], a0[1], a0[2]), vmax = vmin;
      const int64_t nx = a1[0] - a0[0] + 1, sx = st_[0];
      for (int64_t z = a0[2]; z <= a1[2]; ++z)
        for (int64_t y = a0[1]; y <= a1[1]; ++y) {
          const T* row = d_ + a0[0] * sx + y * st_[1] + z * st_[2];
          for (int64_t i = 0; i < nx; ++i) {
            vmin = std::min(vmin, row[i * sx]);
            vmax = std::max(vmax, row[i * sx]);
          }
          if (double(vmin) <= stop && double(vmax) >= stop) {
            mn = double(vmin);
            mx = double(vmax);
            return;
          }
        }
      mn = double(vmin);
      mx = double(vmax);
      return;
    }
    if (count <= 512) {
      for (int64_t z = a0[2]; z <= a1[2]; ++z)
        for (int64_t y = a0[1]; y <= a1[1]; ++y)
          for (int64_t x = a0[0]; x <= a1[0]; ++x) {
            double v = field(at(x, y, z));
            mn = std::min(mn, v);
            mx = std::max(mx, v);
          }
      return;
    }
    // the finest level at which the range spans at most 4 blocks per axis
    std::size_t li = 0;
    for (; li + 1 < levels_.size(); ++li) {
      int sh = levels_[li].shift;
      bool ok = true;
      for (int a = 0; a < 3; ++a) ok = ok && ((a1[a] >> sh) - (a0[a] >> sh) < 4);
      if (ok) break;
    }
    block_bounds(levels_[li], a0, a1, mn, mx);
  }

  const T* d_ = nullptr;
  int64_t n_[3], st_[3];
  double s_[3], o_[3];
  // per-axis constants of sample() and classify(): n - 1 (the largest clamped coordinate), the
  // first index of the last cell (0 on an axis of one voxel), and the stride to a cell's second
  // corner (0 there)
  double hi_[3];
  int64_t imax_[3], step_[3];
  VoxelRule rule_;
  bool labels_ = false;
  std::vector<uint8_t> lut_;
  std::vector<Level> levels_;
};

}  // namespace

VoxelIndicator::VoxelIndicator(const VoxelGrid& g, VoxelRule rule, int threads) : threads_(threads) {
  if (!g.data) throw InputError("voxel array: no data");
  switch (g.dtype) {
    case VoxelDtype::U8: f_ = std::make_unique<VoxelFieldT<uint8_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::I8: f_ = std::make_unique<VoxelFieldT<int8_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::U16: f_ = std::make_unique<VoxelFieldT<uint16_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::I16: f_ = std::make_unique<VoxelFieldT<int16_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::U32: f_ = std::make_unique<VoxelFieldT<uint32_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::I32: f_ = std::make_unique<VoxelFieldT<int32_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::U64: f_ = std::make_unique<VoxelFieldT<uint64_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::I64: f_ = std::make_unique<VoxelFieldT<int64_t>>(g, std::move(rule), threads); break;
    case VoxelDtype::F32: f_ = std::make_unique<VoxelFieldT<float>>(g, std::move(rule), threads); break;
    case VoxelDtype::F64: f_ = std::make_unique<VoxelFieldT<double>>(g, std::move(rule), threads); break;
  }
}

VoxelIndicator::~VoxelIndicator() = default;

double VoxelIndicator::value(const Vec3& p) const { return f_->value(p); }
double VoxelIndicator::sample(const Vec3& p) const { return f_->sample(p); }
double VoxelIndicator::voxel_size() const { return f_->voxel_size; }
BoxClass VoxelIndicator::classify_box(const Vec3& lo, const Vec3& hi) const { return f_->classify(lo, hi); }

void VoxelIndicator::values(const double* pts, std::size_t n, double* out) const {
  parallel_for(n, threads_, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) out[i] = f_->value(Vec3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]));
  }, 8192);
}

}  // namespace bcc
