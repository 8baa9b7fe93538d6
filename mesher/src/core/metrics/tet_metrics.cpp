// Per-tet measures (tet_metrics) and q alone (tet_qualities), for the writers and the tests.
#include "metrics/metrics.hpp"

#include <algorithm>
#include <atomic>
#include <cstring>
#include <utility>
#include <cmath>
#include <limits>
#include <string>

#include "base/common.hpp"
#include "base/quality.hpp"
#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

namespace {

// Dihedral angle at the edge shared by two faces with outward normals ni, nj: pi - angle(ni, nj).
inline double dihedral_deg(const Vec3& ni, const Vec3& nj) {
  const double c = std::clamp(-dot(ni, nj), -1.0, 1.0);
  return std::acos(c) * kRadToDeg;
}

// (a zero vector, or one too short for its inverse length, stays as it is: a guard on what
// doubles can represent, not on a length, so that no mesh is too small to measure)
inline Vec3 unit(const Vec3& v) {
  const double inv = 1.0 / norm(v);
  return inv <= std::numeric_limits<double>::max() ? inv * v : v;
}

}  // namespace

TetMetrics tet_metrics(const double* points, std::size_t n_points, const int32_t* tets,
                       std::size_t n_tets, int dihedral_bins, int threads) {
  if (dihedral_bins < 1) throw InputError("dihedral_bins must be at least 1");
  TetMetrics m;
  m.q.resize(n_tets);
  m.volume.resize(n_tets);
  m.dihedral_min.resize(n_tets);
  m.dihedral_max.resize(n_tets);
  m.diameter.resize(n_tets);
  m.dihedral_counts.assign(dihedral_bins, 0);

  const int nt = std::max<int>(1, std::min<std::size_t>(thread_count(threads), n_tets / 4096 + 1));
  std::vector<std::vector<int64_t>> counts(nt, std::vector<int64_t>(dihedral_bins, 0));
  std::atomic<bool> bad_id{false};
  const double bin_scale = dihedral_bins / 180.0;

  auto work = [&](int w) {
    const std::size_t begin = n_tets * w / nt, end = n_tets * (w + 1) / nt;
    auto& cnt = counts[w];
    for (std::size_t t = begin; t < end; ++t) {
      const int32_t* v = tets + 4 * t;
      bool ok = true;
      for (int i = 0; i < 4; ++i) ok &= v[i] >= 0 && static_cast<std::size_t>(v[i]) < n_points;
      if (!ok) {
        bad_id = true;
        return;
      }
      auto P = [&](int i) {
        const double* p = points + 3 * static_cast<std::size_t>(v[i]);
        return Vec3(p[0], p[1], p[2]);
      };
      const Vec3 a = P(0), b = P(1), c = P(2), d = P(3);
      m.q[t] = tet_quality(a, b, c, d);
      m.volume[t] = signed_volume(a, b, c, d);
      const double l2 = std::max({dot(b - a, b - a), dot(c - a, c - a), dot(d - a, d - a),
                                  dot(c - b, c - b), dot(d - b, d - b), dot(d - c, d - c)});
      m.diameter[t] = std::sqrt(l2);
      // Outward normals of the faces opposite a, b, c, d (for a positively oriented tet).
      const Vec3 n[4] = {unit(cross(c - b, d - b)), unit(cross(d - a, c - a)),
                         unit(cross(b - a, d - a)), unit(cross(c - a, b - a))};
      double lo = 180.0, hi = 0.0;
      for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) {
          const double ang = dihedral_deg(n[i], n[j]);
          lo = std::min(lo, ang);
          hi = std::max(hi, ang);
          const int bin = std::min(dihedral_bins - 1, static_cast<int>(ang * bin_scale));
          ++cnt[bin];
        }
      m.dihedral_min[t] = lo;
      m.dihedral_max[t] = hi;
    }
  };

  run_tasks(nt, work);
  if (bad_id) throw InputError("tets: a node id is outside 0.." + std::to_string(n_points));
  for (auto& c : counts)
    for (int i = 0; i < dihedral_bins; ++i) m.dihedral_counts[i] += c[i];
  return m;
}

std::vector<double> tet_qualities(const double* points, std::size_t n_points, const int32_t* tets,
                                  std::size_t n_tets, int threads) {
  std::vector<double> q(n_tets);
  const int nt = std::max<int>(1, std::min<std::size_t>(thread_count(threads), n_tets / 4096 + 1));
  std::atomic<bool> bad_id{false};
  auto work = [&](int w) {
    const std::size_t begin = n_tets * w / nt, end = n_tets * (w + 1) / nt;
    for (std::size_t t = begin; t < end; ++t) {
      const int32_t* v = tets + 4 * t;
      Vec3 p[4];
      for (int i = 0; i < 4; ++i) {
        if (v[i] < 0 || static_cast<std::size_t>(v[i]) >= n_points) {
          bad_id = true;
          return;
        }
        const double* x = points + 3 * static_cast<std::size_t>(v[i]);
        p[i] = Vec3(x[0], x[1], x[2]);
      }
      q[t] = tet_quality(p[0], p[1], p[2], p[3]);
    }
  };
  run_tasks(nt, work);
  if (bad_id) throw InputError("tets: a node id is outside 0.." + std::to_string(n_points));
  return q;
}

}  // namespace bcc
