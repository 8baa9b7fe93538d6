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
