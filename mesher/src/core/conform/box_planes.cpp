#include "conform/box_planes.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>

#include "conform/clipper.hpp"
#include "parallel/gather.hpp"
#include "parallel/parallel.hpp"

namespace bcc {
namespace conformity {

namespace {

// The six box planes (faces 0..5: xmin, xmax, ymin, ymax, zmin, zmax) and the distance within
// which the plane clips snap a node onto a plane.
struct BoxPlanes {
  double c[6];
  double snap;
  explicit BoxPlanes(const Box& box)
      : c{box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z},
        snap(1e-12 * std::max(std::max(box.hi.x - box.lo.x, box.hi.y - box.lo.y), box.hi.z - box.lo.z)) {}
  // Node i is safe for planes f0..5: flagged on none of them, and strictly inside each farther
  // than snap (unsafe: on a face, or within snap of / beyond a plane).
  bool safe_from(const Work& w, int32_t i, int f0) const {
    if (w.flag[i] & NODE_BOX_BITS & ~((1u << f0) - 1)) return false;
    for (int f = f0; f < 6; ++f) {
      const double x = w.P[3 * std::size_t(i) + f / 2];
      if (!((f % 2 == 0 ? x > c[f] : x < c[f]) && std::fabs(x - c[f]) > snap)) return false;
    }
    return true;
  }
};

// Work::outer: the boundary faces beyond the box among the tets of `scope` (the
// template's own outer boundary, and what the drop of the tets wholly beyond a plane left), i.e.
// the faces of one scope tet whose three nodes each lie on or beyond some box plane. Both tets
// of such a face pass that test together, and a boundary face with a node of the zone has all
// its tets in the scope, so the count within the scope is the mesh's.
void mark_outer_boundary(Work& w, const BoxPlanes& bp, const std::vector<int32_t>& scope) {
  auto outside = [&](int32_t i) {
    for (int f = 0; f < 6; ++f) {
      const double x = w.P[3 * std::size_t(i) + f / 2];
      if (f % 2 == 0 ? x <= bp.c[f] : x >= bp.c[f]) return true;
    }
    return false;
  };
  std::vector<uint8_t> out(w.nn(), 2);  // 2: not yet known
  std::vector<std::array<int32_t, 3>> faces;
  for (int32_t t : scope) {
    const int32_t* v = &w.T[4 * std::size_t(t)];
    for (int j = 0; j < 4; ++j) {
      std::array<int32_t, 3> f{};
      int k = 0;
      bool all = true;
      for (int i = 0; i < 4 && all; ++i) {
        if (i == j) continue;
        uint8_t& o = out[v[i]];
        if (o == 2) o = outside(v[i]);
        all = o;
        f[k++] = v[i];
      }
      if (!all) continue;
      std::sort(f.begin(), f.end());
      faces.push_back(f);
    }
  }
  std::sort(faces.begin(), faces.end());
  w.outer.clear();
  for (std::size_t i = 0; i < faces.size();) {
    std::size_t j = i + 1;
    while (j < faces.size() && faces[j] == faces[i]) ++j;
    if (j - i == 1) {
      const auto& f = faces[i];
      w.outer.push_back({f[0], f[1], f[2]});
      w.outer.push_back({f[1], f[0], f[2]});
      w.outer.push_back({f[2], f[0], f[1]});
    }
    i = j;
  }
  std::sort(w.outer.begin(), w.outer.end());
  w.on_outer.assign(w.nn(), 0);
  for (const auto& f : w.outer) w.on_outer[f[0]] = 1;
}

}  // namespace

// A mesh of one material (keep 0 inside, 1 outside) whose material stays clear of the box
// boundary: every tet with a node on, near or beyond a box plane lies wholly in the other material
// (the indicator's classify_box over its bounding box), so the plane clips would only cut pieces
// that the material selection drops, and no node of the kept tets lies on the box. Then those
// tets are dropped now (true); else nothing changes (false) and the planes clip as usual. (The
// object clip then no longer weighs the quality of those pieces when it shifts a node they share
// with a crossing tet; on the spheres, tori and their complements measured, the meshes were the
// same bit for bit.)
bool drop_box_margin(Work& w, const Indicator& obj, const Box& box, int8_t keep, int threads) {
  if (keep < 0) return false;
  const BoxClass other = keep == 0 ? BoxClass::Outside : BoxClass::Inside;
  const BoxPlanes bp(box);
  // the nodes no plane clip would touch
  std::vector<uint8_t> clear(w.nn());
  parallel_for(w.nn(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) clear[i] = bp.safe_from(w, int32_t(i), 0);
  }, 1 << 14);
  std::atomic<bool> ok(true);
  std::atomic<bool> any(false);
  parallel_for(w.nt(), threads, [&](std::size_t b, std::size_t e) {
    bool found = false;
    for (std::size_t t = b; t < e && ok.load(std::memory_order_relaxed); ++t) {
      const int32_t* v = &w.T[4 * t];
      if (clear[v[0]] & clear[v[1]] & clear[v[2]] & clear[v[3]]) continue;
      Vec3 lo = w.p(v[0]), hi = lo;
      for (int j = 1; j < 4; ++j) {
        const Vec3 q = w.p(v[j]);
        for (int d = 0; d < 3; ++d) {
          lo[d] = std::min(lo[d], q[d]);
          hi[d] = std::max(hi[d], q[d]);
        }
      }
      if (obj.classify_box(lo, hi) != other) {
        ok.store(false, std::memory_order_relaxed);
        return;
      }
      found = true;
    }
    if (found) any.store(true, std::memory_order_relaxed);
  }, 1 << 14);
  if (!ok.load()) return false;
  if (any.load()) {
    parallel_for(w.nt(), threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t t = b; t < e; ++t) {
        const int32_t* v = &w.T[4 * t];
        if (!(clear[v[0]] & clear[v[1]] & clear[v[2]] & clear[v[3]])) w.R[t] = TET_GONE;
      }
    }, 1 << 14);
    compact_gone(w, threads);
  }
  return true;
}

// The six box-plane clips, each restricted to the tets near the box faces. A node is "safe" for a
// plane when it is not on it and lies strictly inside it farther than the snap distance: it is IN
// for that clip and does not move. The zone Z holds every node of every tet with a node not safe
// for a plane still to come; the scope is every tet touching Z, so that the crossing tets, their
// shift candidates and all the candidates' tets lie in it. Nodes moved by a clip onto its plane
// may be unsafe for a later plane: their tets' nodes join Z (and the scope is gathered again if
// Z grew). The result is the one of six whole-mesh clips: tets outside the scope are all-IN for
// every plane, kept with their region, and relative tet order is unchanged (removed tets are
// marked and dropped once at the end).
void clip_box_planes(Work& w, Counters& cnt, const Box& box, const MeshOptions& opt, int threads,
                     const Progress& progress) {
  const BoxPlanes bp(box);
  // One pass over the tets drops those wholly outside one box plane (no vertex strictly inside
  // it, one strictly outside: the lattice's margin), marked TET_GONE and removed with the clips'
  // own removals at the end, and finds the tets with a node unsafe for some plane. Per node, bits
  // 0-5: strictly inside face f and not on it, 6-11: strictly outside and not on it, 12: unsafe;
  // so the pass reads two bytes per node instead of its coordinates.
  std::vector<uint8_t> zone(w.nn(), 0);
  bool any_gone = false;
  {
    std::vector<uint16_t> code(w.nn(), 0);
    parallel_for(w.nn(), threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        uint16_t c = bp.safe_from(w, int32_t(i), 0) ? 0 : uint16_t(1u << 12);
        for (int f = 0; f < 6; ++f) {
          if (w.flag[i] & (1u << f)) continue;
          const double x = w.P[3 * i + f / 2];
          const bool in = f % 2 == 0 ? x > bp.c[f] : x < bp.c[f];
          const bool out = f % 2 == 0 ? x < bp.c[f] : x > bp.c[f];
          c |= uint16_t((in ? 1u : 0u) << f) | uint16_t((out ? 1u : 0u) << (6 + f));
        }
        code[i] = c;
      }
    }, 1 << 14);
    std::atomic<bool> gone(false);
    const std::vector<int32_t> near = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e,
                                                                           std::vector<int32_t>& local) {
      bool g = false;
      for (std::size_t t = b; t < e; ++t) {
        const int32_t* v = &w.T[4 * t];
        const unsigned c = unsigned(code[v[0]]) | code[v[1]] | code[v[2]] | code[v[3]];
        if ((c >> 6) & ~c & 0x3Fu) {
          w.R[t] = TET_GONE;
          g = true;
        } else if (c & (1u << 12)) {
          local.push_back(int32_t(t));
        }
      }
      if (g) gone = true;
    });
    any_gone = gone;
    for (int32_t t : near)
      for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
  }
  std::vector<int32_t> scope;
  auto gather_scope = [&] {
    scope = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e, std::vector<int32_t>& local) {
      for (std::size_t t = b; t < e; ++t) {
        if (w.R[t] == TET_GONE) continue;
        const int32_t* v = &w.T[4 * t];
        if (zone[v[0]] | zone[v[1]] | zone[v[2]] | zone[v[3]]) local.push_back(int32_t(t));
      }
    });
  };
  gather_scope();
  mark_outer_boundary(w, bp, scope);
  for (int f = 0; f < 6; ++f) {
    Surface s;
    s.is_plane = true;
    s.face = f;
    s.axis = f / 2;
    s.c = bp.c[f];
    s.lo = (f % 2) == 0;
    s.snap = bp.snap;
    s.box_c = bp.c;
    Clipper clip(w, cnt, s, opt, threads, true, false);
    clip.set_scope(&scope);
    clip.run();
    // the new nodes lie only in the pieces, whose nodes are all in Z
    zone.resize(w.nn(), 1);
    bool grew = false;
    if (f < 5)
      for (int32_t x : clip.moved())
        if (!bp.safe_from(w, x, f + 1))
          clip.for_incident(x, [&](int32_t t) {
            for (int j = 0; j < 4; ++j) {
              uint8_t& z = zone[w.T[4 * std::size_t(t) + j]];
              grew |= !z;
              z = 1;
            }
          });
    const std::size_t p0 = clip.pieces_begin();
    std::size_t k = 0;
    for (int32_t t : scope)
      if (w.R[t] != TET_GONE) scope[k++] = t;
    any_gone |= k < scope.size();
    scope.resize(k);
    if (grew) gather_scope();
    else for (std::size_t t = p0; t < w.nt(); ++t) scope.push_back(int32_t(t));
    progress("conform", 0.1 * (f + 1));
  }
  if (any_gone) compact_gone(w, threads);
  std::vector<std::array<int32_t, 3>>().swap(w.outer);
  std::vector<uint8_t>().swap(w.on_outer);
}


}  // namespace conformity
}  // namespace bcc
