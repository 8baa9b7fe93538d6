#include "lattice/lattice.hpp"
#include "base/tet.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace bcc {

namespace {
constexpr double kInvSqrt2 = 0.70710678118654752440;

int64_t floor_even(double x) {
  int64_t f = int64_t(std::floor(x));
  return (f % 2 == 0) ? f : f - 1;
}
}  // namespace

LatticeFrame::LatticeFrame(const Box& box, double a, int levels, Orientation orientation)
    : box_(box), a_(a), n_(levels), orient_(orientation) {
  if (!(a > 0)) throw InputError("h_max (the lattice cell edge a) must be positive");
  if (levels < 0 || levels > 18) throw LimitError("too many refinement levels: " + std::to_string(levels), "max_levels", 18);
  u_ = a / double(int64_t(1) << (n_ + 1));
  const Vec3 L = box.extent();
  if (!(L.x > 0 && L.y > 0 && L.z > 0)) throw InputError("the domain box is empty");
  // Range of the lattice frame covering the box, in units of a/2.
  double mn[3], mx[3];
  const double h = a / 2;
  if (orient_ == Orientation::Aligned) {
    for (int d = 0; d < 3; ++d) {
      mn[d] = 0;
      mx[d] = L[d] / h;
    }
  } else {
    mn[0] = -L.z * kInvSqrt2 / h;
    mx[0] = L.x * kInvSqrt2 / h;
    mn[1] = 0;
    mx[1] = L.y / h;
    mn[2] = 0;
    mx[2] = (L.x + L.z) * kInvSqrt2 / h;
  }
  int64_t lo_all = 0, hi_all = 0;
  for (int d = 0; d < 3; ++d) {
    lo_c_[d] = floor_even(mn[d]) - 2;
    hi_c_[d] = floor_even(mx[d]) + 2;
    lo_all = std::min(lo_all, lo_c_[d]);
    hi_all = std::max(hi_all, hi_c_[d]);
  }
  const int64_t S = scale();
  off_ = -(lo_all - 2) * S;
  const int64_t top = (hi_all + 4) * S + off_;
  if (top >= (int64_t(1) << kCoordBits))
    throw LimitError("the box is too large for h_min: " + std::to_string(top) +
                     " lattice units per axis exceed the key range 2^20; raise h_min or h_max",
                     "lattice_key_range", double(int64_t(1) << kCoordBits));

  // Box faces and whether each is a plane of the finest lattice.
  for (int f = 0; f < 6; ++f) {
    const int axis = f / 2;
    if (f % 2 == 0) {
      plane_[f] = {true, 0};
      continue;
    }
    // The face's integer function at the hi face: L / u, or L sqrt(2) / u for rotated x and z.
    const double m = (orient_ == Orientation::Rotated && axis != 1) ? L[axis] * std::sqrt(2.0) / u_ : L[axis] / u_;
    const double r = std::round(m);
    plane_[f] = {std::fabs(m - r) <= 1e-9 * std::max(1.0, m), int64_t(r)};
  }
}

int64_t LatticeFrame::face_fn(int axis, const std::array<int64_t, 3>& c) const {
  if (orient_ == Orientation::Aligned || axis == 1) return c[axis];
  return axis == 0 ? c[0] + c[2] : c[2] - c[0];
}

Vec3 LatticeFrame::point_of(const std::array<int64_t, 3>& c) const {
  if (orient_ == Orientation::Aligned)
    return {box_.lo.x + double(c[0]) * u_, box_.lo.y + double(c[1]) * u_, box_.lo.z + double(c[2]) * u_};
  const double s = u_ * kInvSqrt2;
  return {box_.lo.x + double(c[0] + c[2]) * s, box_.lo.y + double(c[1]) * u_, box_.lo.z + double(c[2] - c[0]) * s};
}

uint8_t LatticeFrame::box_bits(const std::array<int64_t, 3>& c, const Vec3& p) const {
  uint8_t bits = 0;
  for (int f = 0; f < 6; ++f) {
    const int axis = f / 2;
    bool on;
    if (plane_[f].lattice)
      on = face_fn(axis, c) == plane_[f].value;
    else
      on = p[axis] == ((f % 2 == 0) ? box_.lo[axis] : box_.hi[axis]);
    if (on) bits |= uint8_t(1u << f);
  }
  return bits;
}

Vec3 LatticeFrame::point(uint64_t key) const {
  const auto c = coords(key);
  Vec3 p = point_of(c);
  const uint8_t bits = box_bits(c, p);
  for (int f = 0; f < 6; ++f)
    if (bits & (1u << f)) p[f / 2] = (f % 2 == 0) ? box_.lo[f / 2] : box_.hi[f / 2];
  return p;
}

bool LatticeFrame::tet_meets_box(const Vec3* p) const {
  const Vec3 c = 0.5 * (box_.lo + box_.hi), half = 0.5 * box_.extent();
  Vec3 q[4];
  for (int i = 0; i < 4; ++i) q[i] = p[i] - c;
  const double eps = 1e-9 * a_;
  // A vertex farther than eps inside every face is a point in common: no axis separates (the
  // ball of radius eps around it lies in the box). This answers most tets across the box faces
  // without the 13 axes.
  for (int i = 0; i < 4; ++i)
    if (std::fabs(q[i].x) < half.x - 2 * eps && std::fabs(q[i].y) < half.y - 2 * eps &&
        std::fabs(q[i].z) < half.z - 2 * eps)
      return true;
  auto separated = [&](const Vec3& n) {
    const double len = norm(n);
    if (!(len > 0)) return false;  // a degenerate axis separates nothing
    double tmin = dot(q[0], n), tmax = tmin;
    for (int i = 1; i < 4; ++i) {
      const double t = dot(q[i], n);
      tmin = std::min(tmin, t);
      tmax = std::max(tmax, t);
    }
    const double r = half.x * std::fabs(n.x) + half.y * std::fabs(n.y) + half.z * std::fabs(n.z);
    return tmax <= -r + eps * len || tmin >= r - eps * len;
  };
  const Vec3 ax[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (const auto& n : ax)
    if (separated(n)) return false;
  static const int F[4][3] = {{1, 2, 3}, {0, 2, 3}, {0, 1, 3}, {0, 1, 2}};
  for (const auto& f : F)
    if (separated(cross(q[f[1]] - q[f[0]], q[f[2]] - q[f[0]]))) return false;
  for (const auto& e : kTetEdges)
    for (const auto& n : ax)
      if (separated(cross(q[e[1]] - q[e[0]], n))) return false;
  return true;
}

std::vector<KeyTet> LatticeFrame::initial_tets() const {
  std::vector<KeyTet> out;
  const int64_t S = scale();
  const Vec3 L = box_.extent();
  const double est = (L.x * L.y * L.z) / (a_ * a_ * a_) * 12.0 * 1.3 + 64;
  out.reserve(std::size_t(est));
  for (int64_t cz = lo_c_[2]; cz <= hi_c_[2]; cz += 2)
    for (int64_t cy = lo_c_[1]; cy <= hi_c_[1]; cy += 2)
      for (int64_t cx = lo_c_[0]; cx <= hi_c_[0]; cx += 2)
        for (int i = 0; i < 3; ++i) {
          const int j = (i + 1) % 3, k = (i + 2) % 3;
          // A-grid long edge c -> c + 2 e_i; the four nearest B-grid edges at its mid plane.
          for (int variant = 0; variant < 4; ++variant) {
            std::array<int64_t, 3> v[4];
            v[0] = {cx, cy, cz};
            v[1] = v[0];
            v[1][i] += 2;
            const int s = (variant & 1) ? 1 : -1;
            const int along = (variant & 2) ? j : k;  // axis of the B edge
            const int across = (variant & 2) ? k : j;
            v[2] = v[0];
            v[2][i] += 1;
            v[2][across] += s;
            v[3] = v[2];
            v[2][along] -= 1;
            v[3][along] += 1;
            Vec3 p[4];
            for (int t = 0; t < 4; ++t) {
              for (int d = 0; d < 3; ++d) v[t][d] *= S;
              p[t] = point_of(v[t]);
            }
            if (!tet_meets_box(p)) continue;
            KeyTet kt;
            for (int t = 0; t < 4; ++t) kt[t] = key(v[t][0], v[t][1], v[t][2]);
            out.push_back(kt);
          }
        }
  return out;
}

}  // namespace bcc
