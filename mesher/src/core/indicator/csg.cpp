#include "indicator/csg.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <limits>
#include <exception>
#include <string>

#include "indicator/root.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kMaxStack = 256;

Vec3 load3(const double* p) { return {p[0], p[1], p[2]}; }

// The float nearest below v (a bound that never grows by rounding).
float down(double v) {
  float f = static_cast<float>(v);
  return static_cast<double>(f) > v ? std::nextafter(f, -std::numeric_limits<float>::infinity()) : f;
}

// 2-D signed distance of (x, y) to the rectangle-like region {x <= 0, y <= 0} offsets:
// exact for a box in the meridian plane given the per-axis excesses.
double sd_excess(double dx, double dy) {
  return std::min(std::max(dx, dy), 0.0) + std::hypot(std::max(dx, 0.0), std::max(dy, 0.0));
}

// Radial and axial coordinates of p relative to the segment p0 -> p0 + axis*len (axis unit).
void meridian(const Vec3& p, const Vec3& p0, const Vec3& axis, double& rho, double& z) {
  Vec3 d = p - p0;
  z = dot(d, axis);
  Vec3 radial = d - z * axis;
  rho = norm(radial);
}

// meridian() about the axis from q[0..2] to q[3..5] (a cylinder's or a cone's); returns its length.
double segment_meridian(const Vec3& p, const double* q, double& rho, double& z) {
  Vec3 p0 = load3(q), p1 = load3(q + 3);
  Vec3 ax = p1 - p0;
  double len = norm(ax);
  ax = (1.0 / len) * ax;
  meridian(p, p0, ax, rho, z);
  return len;
}

double sd_sphere(const Vec3& p, const double* q) { return norm(p - load3(q)) - q[3]; }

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

double sd_box(const Vec3& p, const double* q) {
  double e[3];
  for (int i = 0; i < 3; ++i) {
    double c = 0.5 * (q[i] + q[3 + i]), h = 0.5 * (q[3 + i] - q[i]);
    e[i] = std::abs(p[i] - c) - h;
  }
  double out = std::sqrt(std::max(e[0], 0.0) * std::max(e[0], 0.0) + std::max(e[1], 0.0) * std::max(e[1], 0.0) +
                         std::max(e[2], 0.0) * std::max(e[2], 0.0));
  return out + std::min(std::max(e[0], std::max(e[1], e[2])), 0.0);
}

double sd_cylinder(const Vec3& p, const double* q) {
  double rho, z;
  const double len = segment_meridian(p, q, rho, z);
  return sd_excess(rho - q[6], std::abs(z - 0.5 * len) - 0.5 * len);
}

// Exact signed distance in the meridian half plane to the trapezoid (0,0) (r0,0) (r1,L) (0,L);
// rotating it about the axis gives the capped frustum, and the nearest point lies in the same
// half plane, so the 2-D distance is the 3-D one.
double sd_cone(const Vec3& p, const double* q) {
  double rho, z;
  const double len = segment_meridian(p, q, rho, z);
  const double r0 = q[6], r1 = q[7];
  const double vx[4] = {0.0, r0, r1, 0.0};
  const double vy[4] = {0.0, 0.0, len, len};
  double d2 = kInf;
  bool inside = true;  // convex polygon, counter-clockwise: inside iff left of every edge
  for (int i = 0; i < 4; ++i) {
    int j = (i + 1) % 4;
    double ex = vx[j] - vx[i], ey = vy[j] - vy[i];
    double wx = rho - vx[i], wy = z - vy[i];
    double ee = ex * ex + ey * ey;
    double t = ee > 0 ? std::clamp((wx * ex + wy * ey) / ee, 0.0, 1.0) : 0.0;
    double dx = wx - t * ex, dy = wy - t * ey;
    if (i != 3) d2 = std::min(d2, dx * dx + dy * dy);  // edge 3 is the axis: not surface
    if (ee > 0 && ex * wy - ey * wx < 0) inside = false;
  }
  double d = std::sqrt(d2);
  return inside ? -d : d;
}

double sd_torus(const Vec3& p, const double* q) {
  double rho, z;
  meridian(p, load3(q), load3(q + 3), rho, z);
  return std::hypot(rho - q[6], z) - q[7];
}

// (|p/r| - 1) * min(r): zero exactly on the ellipsoid, negative inside, and Lipschitz-1 because
// |grad |p/r|| <= 1/min(r); hence a conservative distance bound (exact for a sphere).
double sd_ellipsoid(const Vec3& p, const double* q) {
  double s = 0;
  for (int i = 0; i < 3; ++i) {
    double u = (p[i] - q[i]) / q[3 + i];
    s += u * u;
  }
  return (std::sqrt(s) - 1.0) * std::min(q[3], std::min(q[4], q[5]));
}

double sd_halfspace(const Vec3& p, const double* q) { return dot(p - load3(q), load3(q + 3)); }

}  // namespace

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
  double vol = std::max(ext.x, 1e-300) * std::max(ext.y, 1e-300) * std::max(ext.z, 1e-300);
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

// ---------------------------------------------------------------------------------------------
// The program

void CsgGroup::build() {
  nodes.clear();
  if (items.empty()) return;
  nodes.reserve(items.size() / 2 + 2);
  // median split on the longest axis of the box centres, leaves of up to 4 children
  std::function<uint32_t(uint32_t, uint32_t)> make = [&](uint32_t first, uint32_t count) -> uint32_t {
    Node nd;
    for (int a = 0; a < 3; ++a) { nd.lo[a] = kInf; nd.hi[a] = -kInf; }
    double clo[3] = {kInf, kInf, kInf}, chi[3] = {-kInf, -kInf, -kInf};
    for (uint32_t i = first; i < first + count; ++i) {
      const double* b = &box[6 * items[i]];
      for (int a = 0; a < 3; ++a) {
        nd.lo[a] = std::min(nd.lo[a], b[a]);
        nd.hi[a] = std::max(nd.hi[a], b[3 + a]);
        double c = 0.5 * (b[a] + b[3 + a]);
        clo[a] = std::min(clo[a], c);
        chi[a] = std::max(chi[a], c);
      }
    }
    uint32_t id = static_cast<uint32_t>(nodes.size());
    nodes.push_back(nd);
    if (count <= 4) {
      nodes[id].first = first;
      nodes[id].count = count;
      return id;
    }
    int axis = 0;
    for (int a = 1; a < 3; ++a)
      if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
    uint32_t half = count / 2;
    std::nth_element(items.begin() + first, items.begin() + first + half, items.begin() + first + count,
                     [&](uint32_t x, uint32_t y) {
                       return box[6 * x + axis] + box[6 * x + 3 + axis] < box[6 * y + axis] + box[6 * y + 3 + axis];
                     });
    uint32_t l = make(first, half);
    uint32_t r = make(first + half, count - half);
    nodes[id].left = l;
    nodes[id].right = r;
    return id;
  };
  make(0, static_cast<uint32_t>(items.size()));
}

// Checks instructions [begin, end) as one self-contained program leaving one value; returns the
// deepest stack. Groups are checked child by child (recursion bounded by the tree depth).
int CsgIndicator::check(std::size_t begin, std::size_t end, int level) {
  if (level > 128) throw InputError("csg: the tree is too deep");
  auto need = [&](int64_t off, int64_t count) {
    if (off < 0 || count < 0 || off + count > static_cast<int64_t>(params_.size()))
      throw InputError("csg: parameter offset out of range");
  };
  int depth = 0, xdepth = 0, max_depth = 0;
  for (std::size_t k = begin; k < end; ++k) {
    int64_t op = ops_[2 * k], arg = ops_[2 * k + 1];
    switch (op) {
      case CSG_SPHERE: need(arg, 4); ++depth; break;
      case CSG_BOX: need(arg, 6); ++depth; break;
      case CSG_CYLINDER: need(arg, 7); ++depth; break;
      case CSG_CONE: need(arg, 8); ++depth; break;
      case CSG_TORUS: need(arg, 8); ++depth; break;
      case CSG_ELLIPSOID: need(arg, 6); ++depth; break;
      case CSG_HALFSPACE: need(arg, 6); ++depth; break;
      case CSG_SPHERES:
        if (arg < 0 || arg >= static_cast<int64_t>(packs_.size())) throw InputError("csg: pack index out of range");
        ++depth;
        break;
      case CSG_EMPTY: ++depth; break;
      case CSG_MIN: case CSG_MAX: case CSG_MAXNEG:
        if (depth < 2) throw InputError("csg: operator without two operands");
        --depth;
        break;
      case CSG_NEG:
        if (depth < 1) throw InputError("csg: complement without operand");
        break;
      case CSG_XFORM_PUSH: need(arg, 12); ++xdepth; break;
      case CSG_XFORM_POP:
        need(arg, 1);
        if (xdepth < 1 || depth < 1) throw InputError("csg: unbalanced transform");
        --xdepth;
        break;
      case CSG_UNION_GROUP: {
        need(arg, 2);
        const double* q = params_.data() + arg;
        const double n = q[0], gend = q[1];
        if (!(n >= 1 && n < 1e9 && gend > double(k) && gend <= double(end)))
          throw InputError("csg: malformed union group");
        const std::size_t nc = static_cast<std::size_t>(n);
        need(arg, 2 + 8 * static_cast<int64_t>(nc));
        CsgGroup g;
        g.end = static_cast<std::size_t>(gend);
        std::size_t at = k + 1;
        for (std::size_t c = 0; c < nc; ++c) {
          const double* r = q + 2 + 8 * c;
          if (r[0] != double(at) || !(r[1] > r[0]) || r[1] > gend) throw InputError("csg: malformed union group");
          g.begin_of.push_back(static_cast<uint32_t>(r[0]));
          g.end_of.push_back(static_cast<uint32_t>(r[1]));
          g.box.insert(g.box.end(), r + 2, r + 8);
          bool bounded = true;
          for (int a = 0; a < 3; ++a) bounded = bounded && std::abs(r[2 + a]) < 1e299 && std::abs(r[5 + a]) < 1e299;
          (bounded ? g.items : g.unbounded).push_back(static_cast<uint32_t>(c));
          max_depth = std::max(max_depth, depth + check(g.begin_of.back(), g.end_of.back(), level + 1));
          at = g.end_of.back();
        }
        if (at != g.end) throw InputError("csg: malformed union group");
        g.build();
        ops_[2 * k + 1] = static_cast<int64_t>(groups_.size());  // from now on: the group's index
        groups_.push_back(std::move(g));
        ++depth;
        k = groups_.back().end - 1;
        break;
      }
      default: throw InputError("csg: unknown opcode " + std::to_string(op));
    }
    max_depth = std::max(max_depth, std::max(depth, xdepth));
    if (max_depth >= kMaxStack) throw InputError("csg: the tree is too deep");
  }
  if (depth != 1 || xdepth != 0) throw InputError("csg: the program does not leave exactly one value");
  return max_depth;
}

CsgIndicator::CsgIndicator(std::vector<int64_t> ops, std::vector<double> params, std::vector<SpherePack> packs,
                           int threads)
    : ops_(std::move(ops)), params_(std::move(params)), packs_(std::move(packs)), threads_(threads) {
  if (ops_.size() % 2 != 0 || ops_.empty()) throw InputError("csg: the program is empty or malformed");
  for (double v : params_)
    if (!std::isfinite(v)) throw InputError("csg: parameters must be finite");
  // Check the whole program once, so that value() needs no checks: parameter ranges, stack
  // balance and depth, the groups' layout.
  check(0, ops_.size() / 2, 0);
  // Primitive parameters that would make a value undefined.
  for (std::size_t i = 0; i < ops_.size(); i += 2) {
    const int64_t off = ops_[i + 1];
    // operators carry no parameters; primitives' ranges were checked above
    const double* q = params_.data() + (off >= 0 && off <= int64_t(params_.size()) ? off : 0);
    switch (ops_[i]) {
      case CSG_SPHERE: if (!(q[3] > 0)) throw InputError("sphere: radius must be > 0"); break;
      case CSG_CYLINDER:
        if (!(norm(load3(q + 3) - load3(q)) > 0)) throw InputError("cylinder: p0 and p1 must differ");
        if (!(q[6] > 0)) throw InputError("cylinder: radius must be > 0");
        break;
      case CSG_CONE:
        if (!(norm(load3(q + 3) - load3(q)) > 0)) throw InputError("cone: p0 and p1 must differ");
        if (!(q[6] >= 0 && q[7] >= 0 && q[6] + q[7] > 0)) throw InputError("cone: radii must be >= 0, not both 0");
        break;
      case CSG_TORUS:
        if (!(q[6] > 0 && q[7] > 0)) throw InputError("torus: major and minor must be > 0");
        if (std::abs(norm(load3(q + 3)) - 1.0) > 1e-9) throw InputError("torus: the axis must be a unit vector");
        break;
      case CSG_HALFSPACE:
        if (std::abs(norm(load3(q + 3)) - 1.0) > 1e-9) throw InputError("halfspace: the normal must be a unit vector");
        break;
      case CSG_XFORM_POP:
        if (!(q[0] > 0)) throw InputError("transform: the scale factor must be > 0");
        break;
      case CSG_ELLIPSOID:
        if (!(q[3] > 0 && q[4] > 0 && q[5] > 0)) throw InputError("ellipsoid: radii must be > 0");
        break;
      default: break;
    }
  }
}

double CsgIndicator::value(const Vec3& p) const {
  // a program of one sphere or one sphere pack (a packed bed) is evaluated without the interpreter
  if (ops_.size() == 2) {
    if (ops_[0] == CSG_SPHERES) return packs_[std::size_t(ops_[1])].value(p);
    if (ops_[0] == CSG_SPHERE) return sd_sphere(p, params_.data() + ops_[1]);
  }
  return run(0, ops_.size() / 2, p);
}

double CsgIndicator::segment_zero(const Vec3& a, const Vec3& b, double fa, double fb) const {
  if (ops_.size() == 2) {
    if (ops_[0] == CSG_SPHERES) return packs_[std::size_t(ops_[1])].segment_zero(a, b, fa, fb);
    if (ops_[0] == CSG_SPHERE) {
      const double* q = params_.data() + ops_[1];
      const double t = sphere_exit(a, b - a, load3(q), q[3]);
      if (t == t) return t;
    }
  }
  return Indicator::segment_zero(a, b, fa, fb);
}

double CsgIndicator::run(std::size_t begin, std::size_t end, const Vec3& p0) const {
  // (left uninitialised: Vec3's members are zero-initialised, and zeroing the whole transform
  // stack cost more than a sphere pack's evaluation itself)
  struct Point { double x, y, z; };
  double st[kMaxStack];
  Point pts[kMaxStack];
  int sp = 0, xp = 0;
  Vec3 p = p0;
  const double* P = params_.data();
  for (std::size_t k = begin; k < end; ++k) {
    const int64_t arg = ops_[2 * k + 1];
    switch (ops_[2 * k]) {
      case CSG_SPHERE: st[sp++] = sd_sphere(p, P + arg); break;
      case CSG_BOX: st[sp++] = sd_box(p, P + arg); break;
      case CSG_CYLINDER: st[sp++] = sd_cylinder(p, P + arg); break;
      case CSG_CONE: st[sp++] = sd_cone(p, P + arg); break;
      case CSG_TORUS: st[sp++] = sd_torus(p, P + arg); break;
      case CSG_ELLIPSOID: st[sp++] = sd_ellipsoid(p, P + arg); break;
      case CSG_HALFSPACE: st[sp++] = sd_halfspace(p, P + arg); break;
      case CSG_SPHERES: st[sp++] = packs_[arg].value(p); break;
      case CSG_EMPTY: st[sp++] = kInf; break;
      case CSG_MIN: --sp; st[sp - 1] = std::min(st[sp - 1], st[sp]); break;
      case CSG_MAX: --sp; st[sp - 1] = std::max(st[sp - 1], st[sp]); break;
      case CSG_MAXNEG: --sp; st[sp - 1] = std::max(st[sp - 1], -st[sp]); break;
      case CSG_NEG: st[sp - 1] = -st[sp - 1]; break;
      case CSG_XFORM_PUSH: {
        const double* m = P + arg;
        pts[xp++] = {p.x, p.y, p.z};
        Vec3 d(p.x - m[9], p.y - m[10], p.z - m[11]);
        p = Vec3(m[0] * d.x + m[1] * d.y + m[2] * d.z, m[3] * d.x + m[4] * d.y + m[5] * d.z,
                 m[6] * d.x + m[7] * d.y + m[8] * d.z);
        break;
      }
      case CSG_XFORM_POP:
        st[sp - 1] *= P[arg];
        --xp;
        p = Vec3(pts[xp].x, pts[xp].y, pts[xp].z);
        break;
      case CSG_UNION_GROUP: {
        const CsgGroup& g = groups_[static_cast<std::size_t>(arg)];
        st[sp++] = run_group(g, p);
        k = g.end - 1;
        break;
      }
      default: break;  // unreachable: checked in the constructor
    }
  }
  return st[0];
}

namespace {
double box_distance(const double* lo, const double* hi, const Vec3& p) {
  double d2 = 0;
  for (int a = 0; a < 3; ++a) {
    double e = std::max(lo[a] - p[a], p[a] - hi[a]);
    if (e > 0) d2 += e * e;
  }
  return std::sqrt(d2);
}
}  // namespace

double CsgIndicator::run_group(const CsgGroup& g, const Vec3& p) const {
  double best = kInf;
  for (uint32_t c : g.unbounded) best = std::min(best, run(g.begin_of[c], g.end_of[c], p));
  if (g.nodes.empty()) return best;
  // nearest first; a node no nearer than the best value cannot lower it below a distance bound
  struct Entry { uint32_t node; double d; };
  Entry stack[128];
  int top = 0;
  stack[top++] = {0, box_distance(g.nodes[0].lo, g.nodes[0].hi, p)};
  while (top > 0) {
    Entry e = stack[--top];
    if (e.d >= best) continue;
    const CsgGroup::Node& nd = g.nodes[e.node];
    if (nd.count > 0) {
      for (uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
        uint32_t c = g.items[i];
        const double* b = &g.box[6 * c];
        if (box_distance(b, b + 3, p) >= best) continue;
        best = std::min(best, run(g.begin_of[c], g.end_of[c], p));
      }
      continue;
    }
    double dl = box_distance(g.nodes[nd.left].lo, g.nodes[nd.left].hi, p);
    double dr = box_distance(g.nodes[nd.right].lo, g.nodes[nd.right].hi, p);
    // the median split halves every level, so the stack holds at most 33 entries
    if (dl <= dr) {
      stack[top++] = {nd.right, dr};
      stack[top++] = {nd.left, dl};
    } else {
      stack[top++] = {nd.left, dl};
      stack[top++] = {nd.right, dr};
    }
  }
  return best;
}

void CsgIndicator::values(const double* pts, std::size_t n, double* out) const {
  parallel_for(n, threads_, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) out[i] = value(Vec3(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]));
  }, 4096);
}

BoxClass CsgIndicator::classify_box(const Vec3& lo, const Vec3& hi) const {
  Vec3 c = 0.5 * (lo + hi);
  double half_diag = 0.5 * norm(hi - lo);
  double v = value(c);
  if (v < -half_diag) return BoxClass::Inside;
  if (v > half_diag) return BoxClass::Outside;
  return BoxClass::Mixed;
}

}  // namespace bcc
