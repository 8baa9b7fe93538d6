#include "indicator/sphere_pack.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "indicator/root.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The float nearest below v (a bound that never grows by rounding).
float down(double v) {
  float f = static_cast<float>(v);
  return static_cast<double>(f) > v ? std::nextafter(f, -std::numeric_limits<float>::infinity()) : f;
}

}  // namespace

// Where the segment a + t d, t in [0, 1], leaves the sphere of centre c and radius r, for a inside
// it: the larger root of |a + t d - c|^2 = r^2, in the form without cancellation. NaN when there
// is none in [0, 1] (a not inside after all, or the exit beyond b).
double sphere_exit(const Vec3& a, const Vec3& d, const Vec3& c, double r) {
  const Vec3 e = a - c;
  const double A = dot(d, d), B = dot(d, e), C = dot(e, e) - r * r;
  const double D = B * B - A * C;
  if (!(A > 0) || !(C < 0) || !(D >= 0)) return std::numeric_limits<double>::quiet_NaN();
  const double s = std::sqrt(D);
  const double t = B >= 0 ? -C / (B + s) : (s - B) / A;
  return t >= 0 && t <= 1 ? t : std::numeric_limits<double>::quiet_NaN();
}

// ---------------------------------------------------------------------------------------------
// Sphere packs

SpherePack::SpherePack(const double* centers, const double* radii, std::size_t n, int threads)
    : c_(centers, centers + 3 * n), r_(radii, radii + n) {
  if (n == 0) throw InputError("spheres: a pack needs at least one sphere");
  if (n > (std::size_t(1) << 31)) throw InputError("spheres: too many spheres in one pack");
  Vec3 lo(kInf, kInf, kInf), hi(-kInf, -kInf, -kInf);
  double rsum = 0;
  for (std::size_t i = 0; i < n; ++i) {
    double r = r_[i];
    if (!(r > 0) || !std::isfinite(r)) throw InputError("spheres: radii must be finite and > 0");
    for (int a = 0; a < 3; ++a) {
      double x = c_[3 * i + a];
      if (!std::isfinite(x)) throw InputError("spheres: centers must be finite");
      lo[a] = std::min(lo[a], x - r);
      hi[a] = std::max(hi[a], x + r);
    }
    rsum += r;
  }
  lo_ = lo;
  Vec3 ext = hi - lo;
  const double vol = ext.x * ext.y * ext.z;  // > 0: every radius is > 0 (may underflow: 2 rsum / n holds h)
  // A cell about one sphere diameter wide (each sphere in at most 8 cells), but no more cells
  // than spheres (a sparse pack in a big box).
  double h = std::max(2.0 * rsum / double(n), std::cbrt(vol / double(n)));
  for (int attempt = 0;; ++attempt) {
    std::size_t total = 1;
    for (int a = 0; a < 3; ++a) {
      dim_[a] = std::max(1, static_cast<int>(std::ceil(ext[a] / h)));
      total *= static_cast<std::size_t>(dim_[a]);
    }
    // Count the entries before filling, so that a very uneven pack coarsens the grid instead of
    // exhausting memory.
    std::size_t entries = 0;
    for (std::size_t i = 0; i < n; ++i) {
      int i0[3], i1[3];
      span(i, h, i0, i1);
      entries += std::size_t(i1[0] - i0[0] + 1) * std::size_t(i1[1] - i0[1] + 1) * std::size_t(i1[2] - i0[2] + 1);
    }
    if ((entries <= 32 * n + 1024 && total <= 8 * n + 1024) || attempt > 40) {
      h_ = h;
      cell_start_.assign(total + 1, 0);
      auto for_cells = [&](std::size_t i, auto&& fn) {
        int i0[3], i1[3];
        span(i, h, i0, i1);
        for (int z = i0[2]; z <= i1[2]; ++z)
          for (int y = i0[1]; y <= i1[1]; ++y)
            for (int x = i0[0]; x <= i1[0]; ++x)
              fn((std::size_t(z) * dim_[1] + y) * dim_[0] + x);
      };
      for (std::size_t i = 0; i < n; ++i) for_cells(i, [&](std::size_t c) { ++cell_start_[c + 1]; });
      for (std::size_t c = 0; c < total; ++c) cell_start_[c + 1] += cell_start_[c];
      cell_items_.resize(cell_start_[total]);
      std::vector<uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
      for (std::size_t i = 0; i < n; ++i)
        for_cells(i, [&](std::size_t c) { cell_items_[fill[c]++] = static_cast<uint32_t>(i); });
      build_candidates(threads);
      find_overlap(threads);
      return;
    }
    h *= 1.5;
  }
}

void SpherePack::span(std::size_t i, double h, int i0[3], int i1[3]) const {
  for (int a = 0; a < 3; ++a) {
    i0[a] = std::clamp(int(std::floor((c_[3 * i + a] - r_[i] - lo_[a]) / h)), 0, dim_[a] - 1);
    i1[a] = std::clamp(int(std::floor((c_[3 * i + a] + r_[i] - lo_[a]) / h)), 0, dim_[a] - 1);
  }
}

// For every cell: U = an upper bound of the distance to the union at every point of the cell
// (distance from c_s to the cell's farthest corner - r_s, for the spheres found near it); the nearest sphere of any
// point in the cell comes within U of the cell, so the spheres that do are the candidates.
void SpherePack::build_candidates(int threads) {
  constexpr std::size_t kMaxCandidates = 48;
  constexpr int kMaxReach = 2;
  const std::size_t total = cells();
  // Chunks of consecutive cells, each with its own flat list, so that memory stays ~ the result.
  const std::size_t nchunks = std::max<std::size_t>(1, std::min<std::size_t>(total, 256));
  std::vector<uint32_t> count(total, 0);
  std::vector<std::vector<std::pair<float, uint32_t>>> chunk_items(nchunks);
  parallel_for(nchunks, threads, [&](std::size_t cb, std::size_t ce) {
    std::vector<uint32_t> found;
    std::vector<std::pair<float, uint32_t>> out;
    for (std::size_t ci = cb; ci < ce; ++ci) {
    auto& items = chunk_items[ci];
    for (std::size_t cell = total * ci / nchunks; cell < total * (ci + 1) / nchunks; ++cell) {
      int c[3] = {int(cell % dim_[0]), int((cell / dim_[0]) % dim_[1]), int(cell / (std::size_t(dim_[0]) * dim_[1]))};
      Vec3 lo(lo_.x + c[0] * h_, lo_.y + c[1] * h_, lo_.z + c[2] * h_);
      Vec3 mid = lo + Vec3(0.5 * h_, 0.5 * h_, 0.5 * h_);
      auto gather = [&](int k) {
        found.clear();
        for (int z = std::max(0, c[2] - k); z <= std::min(dim_[2] - 1, c[2] + k); ++z)
          for (int y = std::max(0, c[1] - k); y <= std::min(dim_[1] - 1, c[1] + k); ++y)
            for (int x = std::max(0, c[0] - k); x <= std::min(dim_[0] - 1, c[0] + k); ++x) {
              std::size_t q = (std::size_t(z) * dim_[1] + y) * dim_[0] + x;
              found.insert(found.end(), cell_items_.begin() + cell_start_[q], cell_items_.begin() + cell_start_[q + 1]);
            }
        std::sort(found.begin(), found.end());
        found.erase(std::unique(found.begin(), found.end()), found.end());
      };
      gather(1);
      if (found.empty()) continue;  // ring search
      double U = kInf;
      for (uint32_t s : found) {  // the farthest point of the cell from the centre is a corner
        double f2 = 0;
        for (int a = 0; a < 3; ++a) {
          double e2 = std::abs(c_[3 * s + a] - mid[a]) + 0.5 * h_;
          f2 += e2 * e2;
        }
        U = std::min(U, std::sqrt(f2) - r_[s]);
      }
      // spheres within U of the cell overlap cells within ceil(U / h) rings of it
      int reach = std::max(1, int(std::ceil(std::max(U, 0.0) / h_)));
      if (reach > kMaxReach) continue;
      if (reach > 1) gather(reach);
      out.clear();
      for (uint32_t s : found) {
        double d2 = 0;
        for (int a = 0; a < 3; ++a) {
          double x = c_[3 * s + a], e2 = std::max(lo[a] - x, x - (lo[a] + h_));
          if (e2 > 0) d2 += e2 * e2;
        }
        double L = std::sqrt(d2) - r_[s];  // the sphere's value anywhere in the cell is >= L
        if (L <= U) out.emplace_back(down(L), s);
      }
      if (out.size() > kMaxCandidates) continue;  // ring search
      // nearest first: a query stops at the first candidate whose bound exceeds its best value
      std::sort(out.begin(), out.end());
      count[cell] = static_cast<uint32_t>(out.size());
      items.insert(items.end(), out.begin(), out.end());
    }
    }
  }, 1);
  near_start_.assign(total + 1, 0);
  for (std::size_t c = 0; c < total; ++c) near_start_[c + 1] = near_start_[c] + count[c];
  near_items_.resize(near_start_[total]);
  near_bound_.resize(near_start_[total]);
  std::size_t at = 0;
  for (auto& items : chunk_items) {  // chunks hold consecutive cells in order
    for (const auto& it : items) {
      near_bound_[at] = it.first;
      near_items_[at] = it.second;
      ++at;
    }
    std::vector<std::pair<float, uint32_t>>().swap(items);
  }
}

// Whether two spheres overlap: each sphere against the spheres listed in the cells it overlaps
// (two spheres that overlap share a cell).
void SpherePack::find_overlap(int threads) {
  std::atomic<bool> any(false);
  parallel_for(r_.size(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e && !any.load(std::memory_order_relaxed); ++i) {
      int i0[3], i1[3];
      span(i, h_, i0, i1);
      for (int z = i0[2]; z <= i1[2]; ++z)
        for (int y = i0[1]; y <= i1[1]; ++y)
          for (int x = i0[0]; x <= i1[0]; ++x) {
            const std::size_t q = (std::size_t(z) * dim_[1] + y) * dim_[0] + x;
            for (uint32_t it = cell_start_[q]; it < cell_start_[q + 1]; ++it) {
              const std::size_t j = cell_items_[it];
              if (j <= i) continue;
              double d2 = 0;
              for (int a = 0; a < 3; ++a) {
                const double u = c_[3 * i + a] - c_[3 * j + a];
                d2 += u * u;
              }
              const double rr = r_[i] + r_[j];
              if (d2 < rr * rr) any = true;
            }
          }
    }
  }, 1024);
  overlap_ = any;
}

double SpherePack::value(const Vec3& p) const {
  uint32_t s;
  return nearest(p, s);
}

double SpherePack::segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const {
  const Vec3 d = b - a;
  uint32_t s;
  if (nearest(a, s) < 0 && s != ~0u) {
    const double t = sphere_exit(a, d, Vec3(c_[3 * s], c_[3 * s + 1], c_[3 * s + 2]), r_[s]);
    // the exit of that sphere is the union's boundary unless another sphere holds it (spheres
    // that overlap): the pack's distance is at most the sphere's there, about 0
    if (t == t && (!overlap_ || value(a + t * d) >= -std::ldexp(norm(d), -BISECTION_STEPS - 2))) return t;
  }
  return segment_root([&](double u) { return value(a + u * d); }, fa, fb);
}

double SpherePack::nearest(const Vec3& p, uint32_t& sphere) const {
  sphere = ~0u;
  int c[3];
  bool in_grid = true;
  for (int a = 0; a < 3; ++a) {
    double u = std::floor((p[a] - lo_[a]) / h_);
    if (!(u >= 0 && u < dim_[a])) in_grid = false;
    c[a] = std::clamp(int(u), 0, dim_[a] - 1);
  }
  if (in_grid) {
    std::size_t cell = (std::size_t(c[2]) * dim_[1] + c[1]) * dim_[0] + c[0];
    uint32_t b = near_start_[cell], e = near_start_[cell + 1];
    if (b < e) {
      double best = kInf;
      for (uint32_t it = b; it < e; ++it) {
        if (best <= near_bound_[it]) break;
        uint32_t s = near_items_[it];
        const double* q = &c_[3 * s];
        double dx = p.x - q[0], dy = p.y - q[1], dz = p.z - q[2];
        const double v = std::sqrt(dx * dx + dy * dy + dz * dz) - r_[s];
        if (v < best) {
          best = v;
          sphere = s;
        }
      }
      return best;
    }
  }
  return ring_search(p, c);
}

double SpherePack::ring_search(const Vec3& p, const int* c) const {
  double best = kInf;
  // All spheres lie in the grid's box: its distance bounds theirs from below.
  double out2 = 0;
  for (int a = 0; a < 3; ++a) {
    double e = std::max(lo_[a] - p[a], p[a] - (lo_[a] + dim_[a] * h_));
    if (e > 0) out2 += e * e;
  }
  const double outside = std::sqrt(out2);
  const int max_rings = 3;
  for (int k = 0; k <= max_rings; ++k) {
    int b0[3], b1[3];
    for (int a = 0; a < 3; ++a) {
      b0[a] = std::max(0, c[a] - k);
      b1[a] = std::min(dim_[a] - 1, c[a] + k);
    }
    for (int z = b0[2]; z <= b1[2]; ++z)
      for (int y = b0[1]; y <= b1[1]; ++y)
        for (int x = b0[0]; x <= b1[0]; ++x) {
          // only the shell of ring k: inner cells were visited by earlier rings
          if (std::abs(x - c[0]) != k && std::abs(y - c[1]) != k && std::abs(z - c[2]) != k) continue;
          std::size_t cell = (std::size_t(z) * dim_[1] + y) * dim_[0] + x;
          for (uint32_t it = cell_start_[cell]; it < cell_start_[cell + 1]; ++it) {
            uint32_t s = cell_items_[it];
            const double* q = &c_[3 * s];
            double dx = p.x - q[0], dy = p.y - q[1], dz = p.z - q[2];
            double d = std::sqrt(dx * dx + dy * dy + dz * dz) - r_[s];
            best = std::min(best, d);
          }
        }
    // Unvisited spheres overlap only cells outside the block b0..b1, hence lie in one of the
    // half spaces beyond its faces: their distance is at least the distance to that region.
    double bound = kInf;
    for (int a = 0; a < 3; ++a) {
      if (b0[a] > 0) bound = std::min(bound, std::max(0.0, p[a] - (lo_[a] + b0[a] * h_)));
      if (b1[a] < dim_[a] - 1) bound = std::min(bound, std::max(0.0, (lo_[a] + (b1[a] + 1) * h_) - p[a]));
    }
    if (best <= bound) return best;
    if (k == max_rings) return std::max(std::min(best, bound), outside);
  }
  return best;
}

}  // namespace bcc
