#include "conform/pinch.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "base/quality.hpp"
#include "conform/clipper.hpp"
#include "conform/faces.hpp"
#include "parallel/by_node.hpp"
#include "parallel/gather.hpp"

namespace bcc {
namespace conformity {

std::vector<uint64_t> pinched_edges(const Work& w, int threads, const std::vector<uint8_t>* zone,
                                    bool both_ends) {
  TetMesh tmp;
  if (zone) {
    const std::vector<uint8_t>& z = *zone;
    const int need = both_ends ? 2 : 1;
    const std::vector<int32_t> near = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e,
                                                                           std::vector<int32_t>& local) {
      for (std::size_t t = b; t < e; ++t) {
        const int32_t* v = &w.T[4 * t];
        if (int(z[v[0]]) + z[v[1]] + z[v[2]] + z[v[3]] >= need) local.push_back(int32_t(t));
      }
    });
    extract_faces(w, tmp, threads, &near);
  } else {
    extract_faces(w, tmp, threads);
  }
  // the boundary edges of each region (the interface between the two is the boundary of both),
  // each edge counted by bucketing on its smaller node id rather than by sorting the whole list
  const std::size_t nf = tmp.face_patch.size();
  std::vector<uint64_t> bad;
  for (int r = 0; r < 2; ++r) {
    auto keys = gather_lists<uint64_t>(nf, threads, [&](std::size_t b, std::size_t e, std::vector<uint64_t>& local) {
      for (std::size_t f = b; f < e; ++f) {
        const int fr = tmp.face_region[f];
        if (fr != r && !(r == 1 && fr == 0 && tmp.face_patch[f] == PATCH_INTERFACE)) continue;
        const int32_t* v = &tmp.faces[3 * f];
        for (int j = 0; j < 3; ++j) local.push_back(edge_key(v[j], v[(j + 1) % 3]));
      }
    });
    const std::vector<uint64_t> found = distinct_edges(std::move(keys), w.nn(), threads, 3, [&](uint64_t k) {
      if (!zone) return true;
      const bool a = (*zone)[k >> 32], b = (*zone)[k & 0xffffffffu];
      return both_ends ? a && b : a || b;
    });
    bad.insert(bad.end(), found.begin(), found.end());
  }
  std::sort(bad.begin(), bad.end());
  bad.erase(std::unique(bad.begin(), bad.end()), bad.end());
  return bad;
}

namespace {

// The midpoint of a pinched edge can lie on the surface itself: where the indicator has a saddle
// line (a trilinear voxel indicator between diagonal voxels) the whole edge is on it. A node put
// there is IN or OUT only by the sign of a zero; every crossing point on its edges then falls on
// it, the forced pass makes it NIO, and its two half-edges are pinched again — a repair that
// doubles its edges every round. The edge's star is re-triangulated from any point that sees all
// of its link faces, so the node is moved off the edge, a third of the way towards the centroid of
// one of the ring tets (kept on the box faces both ends lie on; along the edge when that leaves no
// freedom), to the candidate with a nonzero indicator whose new tets have the best minimum quality.
// pm and val are left as they are when no candidate qualifies.
// The midpoint can also lie just off the surface (near_surface below): the node is pinned, so the
// clip cannot shift it onto the crossing points that then fall close to it on its new edges, and
// splits its tets into slivers as thin as that distance. Then (clear) only the candidates clear of
// the surface qualify, with no fallback along the edge.
// A value v at a point joined to ring node c by a new edge is near the surface when the linear
// estimate of the crossing on that edge, v / (v - val[c]), is within NEAR_SURFACE of the point.
constexpr double NEAR_SURFACE = 0.1;
// A candidate point beats the best so far when its star quality is higher by more than this
// (relative): stars that are mirror images of each other differ only by rounding, which differs
// with the length unit, so the first of them wins (docs/design.md §6).
constexpr double BETTER_Q = 1e-12;
bool near_surface(const Work& w, const std::pair<uint64_t, int32_t>* rb, const std::pair<uint64_t, int32_t>* re,
                  double v) {
  if (v == 0) return true;
  for (const auto* r = rb; r != re; ++r)
    for (int j = 0; j < 4; ++j) {
      const double c = w.val[w.T[4 * std::size_t(r->second) + j]];
      if (v * c < 0 && std::fabs(v) < NEAR_SURFACE * (std::fabs(v) + std::fabs(c))) return true;
    }
  return false;
}
void off_surface_point(const Work& w, const Indicator& obj, int32_t a, int32_t b,
                       const std::pair<uint64_t, int32_t>* rb, const std::pair<uint64_t, int32_t>* re,
                       Vec3& pm, double& val, bool clear = false) {
  const Vec3 pa = w.p(a), pb = w.p(b), mid = pm;
  const uint8_t common = w.flag[a] & w.flag[b] & NODE_BOX_BITS;
  auto star_quality = [&](const Vec3& p) {
    double qmin = 1e300;
    for (const auto* r = rb; r != re; ++r) {
      const int32_t* v = &w.T[4 * std::size_t(r->second)];
      Vec3 qa[4], qb[4];
      for (int j = 0; j < 4; ++j) {
        qa[j] = v[j] == b ? p : w.p(v[j]);  // (a, p, ...)
        qb[j] = v[j] == a ? p : w.p(v[j]);  // (p, b, ...)
      }
      qmin = std::min(qmin, std::min(tet_quality(qa[0], qa[1], qa[2], qa[3]), tet_quality(qb[0], qb[1], qb[2], qb[3])));
      if (qmin <= 0) return 0.0;
    }
    return qmin;
  };
  double best_q = 0;
  auto consider = [&](const Vec3& p) {
    const double v = obj.value(p);
    if (v == 0 || (clear && near_surface(w, rb, re, v))) return;
    const double q = star_quality(p);
    if (q > best_q * (1 + BETTER_Q)) { best_q = q; pm = p; val = v; }
  };
  for (const auto* r = rb; r != re; ++r) {
    const int32_t* v = &w.T[4 * std::size_t(r->second)];
    Vec3 p = mid + (1.0 / 3.0) * (0.25 * (w.p(v[0]) + w.p(v[1]) + w.p(v[2]) + w.p(v[3])) - mid);
    for (int f = 0; f < 6; ++f)
      if (common & (1u << f)) p[f / 2] = mid[f / 2];
    consider(p);
  }
  if (best_q > 0 || clear) return;
  for (double t : {0.25, 0.75}) consider(pa + t * (pb - pa));
}

// Vertices where the surface pinches: a node on the surface around which the boundary
// triangles of one region do not form one cycle (two pieces of the region, or of the other one,
// touch at the node; the edge search cannot see it, as no edge is in more than two boundary
// triangles). Only the nodes in `zone`, from the faces of the tets touching it (which hold every
// face through such a node, with both its tets).
std::vector<int32_t> pinched_vertices(const Work& w, int threads, const std::vector<uint8_t>& zone) {
  const std::vector<int32_t> near = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e,
                                                                         std::vector<int32_t>& local) {
    for (std::size_t t = b; t < e; ++t) {
      const int32_t* v = &w.T[4 * t];
      if (zone[v[0]] | zone[v[1]] | zone[v[2]] | zone[v[3]]) local.push_back(int32_t(t));
    }
  });
  TetMesh tmp;
  extract_faces(w, tmp, threads, &near);
  // (vertex, region, the link edge opposite it) of every boundary triangle of each region at a
  // zone vertex; the interface bounds both regions
  struct Link {
    int32_t v, a, b;
    int32_t r;
  };
  const std::size_t nf = tmp.face_patch.size();
  auto links = gather_lists<Link>(nf, threads, [&](std::size_t b, std::size_t e, std::vector<Link>& local) {
    for (std::size_t f = b; f < e; ++f) {
      const int fr = tmp.face_region[f];
      const bool both = fr == 0 && tmp.face_patch[f] == PATCH_INTERFACE;
      const int32_t* x = &tmp.faces[3 * f];
      for (int j = 0; j < 3; ++j) {
        if (!zone[x[j]]) continue;
        local.push_back({x[j], x[(j + 1) % 3], x[(j + 2) % 3], fr});
        if (both) local.push_back({x[j], x[(j + 1) % 3], x[(j + 2) % 3], 1});
      }
    }
  });
  std::vector<std::vector<int32_t>> part(std::size_t(thread_count(threads)));
  const std::size_t nr = by_node(std::move(links), w.nn(), threads, [](const Link& l) { return l.v; },
                                 [&](std::size_t r, std::size_t lo, std::size_t hi, Link* k, const std::vector<int64_t>& end) {
    std::vector<int32_t> ids, parent;
    auto find = [&](int32_t i) {
      while (parent[std::size_t(i)] != i) i = parent[std::size_t(i)] = parent[std::size_t(parent[std::size_t(i)])];
      return i;
    };
    for (std::size_t v = lo, b = 0; v < hi; ++v) {
      const std::size_t e = std::size_t(end[v - lo]);
      bool pinched = false;
      for (int reg = 0; reg < 2 && !pinched && e - b >= 6; ++reg) {
        // the link of v in region reg's boundary: one cycle where v is manifold
        ids.clear();
        for (std::size_t i = b; i < e; ++i)
          if (k[i].r == reg) { ids.push_back(k[i].a); ids.push_back(k[i].b); }
        if (ids.size() < 12) continue;  // two cycles need six link edges
        std::sort(ids.begin(), ids.end());
        ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
        parent.resize(ids.size());
        for (std::size_t i = 0; i < ids.size(); ++i) parent[i] = int32_t(i);
        auto at = [&](int32_t n) { return int32_t(std::lower_bound(ids.begin(), ids.end(), n) - ids.begin()); };
        std::size_t comps = ids.size();
        for (std::size_t i = b; i < e; ++i) {
          if (k[i].r != reg) continue;
          const int32_t x = find(at(k[i].a)), y = find(at(k[i].b));
          if (x != y) { parent[std::size_t(x)] = y; --comps; }
        }
        pinched = comps > 1;
      }
      if (pinched) part[r].push_back(int32_t(v));
      b = e;
    }
  });
  part.resize(nr);
  return concat(std::move(part));
}

// A pinched vertex is moved off the surface, like the midpoint of a pinched edge
// (off_surface_point): to a point a third of the way towards the centroid of one of its tets (on
// the box faces it lies on), the candidate clear of the surface whose star has the best minimum
// quality, and pinned there with the indicator's value; the clip by the object then cuts its
// tets again, so that the node belongs to the region the input has there. Only a candidate
// whose star keeps q above min_q is taken; else the node stays pinched and is counted. Nodes on three box faces, and nodes whose
// tets another vertex of the round claims, wait. Returns the number of
// nodes moved; `changed` receives their tets.
// The star quality a pinched vertex's move must keep: any valid star. (A floor of 0.05 kept the
// min dihedral of the MRI test volumes at 4-10 degrees but left 9-26 pinched vertices on each;
// without it 0-2 are left and the min dihedral of some falls to 3.6 degrees.)
constexpr double UNPIN_MIN_Q = 0.0;
std::size_t unpin_vertices(Work& w, const std::vector<int32_t>& vertices, const Indicator& obj, int threads,
                           double min_q, std::vector<int32_t>& changed) {
  std::vector<uint8_t> mark(w.nn(), 0);
  for (int32_t v : vertices) mark[std::size_t(v)] = 1;
  using StarEntry = std::pair<uint64_t, int32_t>;  // (vertex, tet), as the rings of split_edges_at_midpoints
  std::vector<StarEntry> star = gather<StarEntry>(w.nt(), threads, [&](std::size_t b, std::size_t e,
                                                                       std::vector<StarEntry>& local) {
    for (std::size_t t = b; t < e; ++t) {
      const int32_t* v = &w.T[4 * t];
      for (int j = 0; j < 4; ++j)
        if (mark[std::size_t(v[j])]) local.push_back({uint64_t(v[j]), int32_t(t)});
    }
  });
  std::sort(star.begin(), star.end());
  std::vector<uint8_t> claimed(w.nt(), 0);
  std::size_t done = 0;
  for (std::size_t i = 0; i < star.size();) {
    std::size_t j = i;
    while (j < star.size() && star[j].first == star[i].first) ++j;
    bool free = true;
    for (std::size_t k = i; k < j; ++k) free &= !claimed[std::size_t(star[k].second)];
    const int32_t a = int32_t(star[i].first);
    const uint8_t box = w.flag[std::size_t(a)] & NODE_BOX_BITS;
    if (free && __builtin_popcount(box) < 3) {
      const Vec3 x = w.p(a);
      // the star with a at p: its smallest quality (0 when a tet would invert)
      auto star_quality = [&](const Vec3& p) {
        double qmin = 1e300;
        for (std::size_t k = i; k < j; ++k) {
          const int32_t* v = &w.T[4 * std::size_t(star[k].second)];
          Vec3 q[4];
          for (int c = 0; c < 4; ++c) q[c] = v[c] == a ? p : w.p(v[c]);
          qmin = std::min(qmin, tet_quality(q[0], q[1], q[2], q[3]));
          if (qmin <= 0) return 0.0;
        }
        return qmin;
      };
      // candidates a third of the way towards each star tet's centroid, on the box faces the
      // node lies on; the one clear of the surface with the best star
      double best_q = min_q, best_val = 0;
      Vec3 best = x;
      for (std::size_t k = i; k < j; ++k) {
        const int32_t* v = &w.T[4 * std::size_t(star[k].second)];
        Vec3 p = x + (1.0 / 3.0) * (0.25 * (w.p(v[0]) + w.p(v[1]) + w.p(v[2]) + w.p(v[3])) - x);
        for (int f = 0; f < 6; ++f)
          if (box & (1u << f)) p[f / 2] = x[f / 2];
        const double val = obj.value(p);
        if (val == 0 || near_surface(w, &star[i], &star[j], val)) continue;
        const double q = star_quality(p);
        if (q > best_q * (1 + BETTER_Q)) { best_q = q; best = p; best_val = val; }
      }
      if (best_q > min_q) {
        w.P[3 * std::size_t(a)] = best.x;
        w.P[3 * std::size_t(a) + 1] = best.y;
        w.P[3 * std::size_t(a) + 2] = best.z;
        w.val[std::size_t(a)] = best_val;
        w.flag[std::size_t(a)] = uint8_t((w.flag[std::size_t(a)] & ~NODE_SURFACE) | NODE_PINNED);
        for (std::size_t k = i; k < j; ++k) {
          claimed[std::size_t(star[k].second)] = 1;
          changed.push_back(star[k].second);
        }
        ++done;
      }
    }
    i = j;
  }
  return done;
}

}  // namespace

std::size_t split_edges_at_midpoints(Work& w, const std::vector<uint64_t>& edges, const Indicator& obj,
                                     int threads, std::vector<int32_t>& changed) {
  std::vector<uint8_t> mark(w.nn(), 0);
  for (uint64_t k : edges) { mark[k >> 32] = 1; mark[k & 0xffffffffu] = 1; }
  // ring tets per edge
  using RingEntry = std::pair<uint64_t, int32_t>;
  const std::size_t m = w.nt();
  std::vector<RingEntry> ring = gather<RingEntry>(m, threads, [&](std::size_t b, std::size_t e,
                                                                  std::vector<RingEntry>& local) {
    for (std::size_t t = b; t < e; ++t) {
      const int32_t* v = &w.T[4 * t];
      if (int(mark[v[0]]) + mark[v[1]] + mark[v[2]] + mark[v[3]] < 2) continue;
      for (auto& ed : kTetEdges) {
        const uint64_t k = edge_key(v[ed[0]], v[ed[1]]);
        if (std::binary_search(edges.begin(), edges.end(), k)) local.push_back({k, int32_t(t)});
      }
    }
  });
  std::sort(ring.begin(), ring.end());
  changed.clear();
  std::vector<uint8_t> claimed(m, 0);
  std::size_t done = 0;
  for (std::size_t i = 0; i < ring.size();) {
    std::size_t j = i;
    while (j < ring.size() && ring[j].first == ring[i].first) ++j;
    bool free = true;
    for (std::size_t k = i; k < j; ++k) free &= !claimed[ring[k].second];
    if (free) {
      const int32_t a = int32_t(ring[i].first >> 32), b = int32_t(ring[i].first & 0xffffffffu);
      Vec3 pm = w.p(a) + 0.5 * (w.p(b) - w.p(a));
      double val = obj.value(pm);
      // on the surface (a saddle line) or just off it: moved off the edge
      if (near_surface(w, &ring[i], &ring[j], val)) off_surface_point(w, obj, a, b, &ring[i], &ring[j], pm, val, val != 0);
      if (val == 0) val = -1e-300;
      const int32_t mid = w.add(pm, uint8_t((w.flag[a] & w.flag[b] & NODE_BOX_BITS) | NODE_PINNED), val);
      for (std::size_t k = i; k < j; ++k) {
        const int32_t t = ring[k].second;
        claimed[t] = 1;
        const int32_t* row = &w.T[4 * std::size_t(t)];
        int32_t v[4] = {row[0], row[1], row[2], row[3]};
        int32_t u[4] = {row[0], row[1], row[2], row[3]};
        for (int q = 0; q < 4; ++q) {
          if (v[q] == b) v[q] = mid;  // (a, mid, ...) keeps the orientation
          if (u[q] == a) u[q] = mid;  // (mid, b, ...)
        }
        std::copy(v, v + 4, &w.T[4 * t]);
        changed.push_back(t);
        changed.push_back(int32_t(w.nt()));
        w.T.insert(w.T.end(), u, u + 4);
        w.R.push_back(w.R[t]);
      }
      ++done;
    }
    i = j;
  }
  return done;
}



void repair_pinches(Work& w, Counters& cnt, const Indicator& obj, const MeshOptions& opt, int threads,
                    std::size_t pieces) {
  Surface s;
  s.obj = &obj;
  std::vector<int32_t> changed, scope;
  // after a round, only edges with an end in `touched` can have become or stayed pinched: the
  // ends of the round's pinched edges and the nodes of every tet the round split, added or
  // relabelled (a boundary face changes only with one of its two tets)
  // Before the first round, a pinched edge has both ends on the surface: every tet with an IN
  // (OUT) node is inside (outside) after the clip, so around an edge with such an end there is no
  // interface and only the box boundary, which the plane clips left closed.
  std::vector<uint8_t> touched(w.nn());
  parallel_for(w.nn(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) touched[i] = (w.flag[i] & NODE_SURFACE) != 0;
  }, 1 << 16);
  // Each round splits the pinched edges whose rings no other edge of the round claims; the
  // search after the last split always runs, so a mesh that leaves the loop with pinches says so
  // (pinches_left). A round's splits can pinch a neighbouring edge; the rounds converge quickly
  // once no split node lands on the surface (off_surface_point), the cap only guards against a
  // repair that would not.
  // Pinched vertices are searched once no edge is pinched, among the nodes any round touched
  // since the last vertex search (at first: every surface node), and moved off the surface
  // (unpin_vertices); a round that can move none of those found ends the repair with them left
  // (pinched_vertices_left).
  constexpr int MAX_PINCH_ROUNDS = 16;
  std::vector<uint8_t> vzone(w.nn());
  parallel_for(w.nn(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) vzone[i] = touched[i] || w.val[i] == 0;
  }, 1 << 16);
  for (int round = 0;; ++round) {
    // (before the first round, touched = the surface nodes and every pinched edge has both ends
    // there)
    const std::vector<uint64_t> bad = pinched_edges(w, threads, &touched, round == 0);
    std::vector<int32_t> bad_v;
    if (bad.empty() || round == MAX_PINCH_ROUNDS) {
      vzone.resize(w.nn(), 1);
      bad_v = pinched_vertices(w, threads, vzone);
      vzone.assign(w.nn(), 0);
    }
    if (bad.empty() && bad_v.empty()) break;
    if (round == MAX_PINCH_ROUNDS) {
      cnt.pinches_left = double(bad.size());
      cnt.pinched_vertices_left = double(bad_v.size());
      break;
    }
    const std::size_t p1 = w.nt(), p0 = p1 - pieces;
    if (!bad.empty()) {
      cnt.pinches += double(split_edges_at_midpoints(w, bad, obj, threads, changed));
    } else {
      changed.clear();
      const std::size_t moved = unpin_vertices(w, bad_v, obj, threads, UNPIN_MIN_Q, changed);
      cnt.vertices_unpinned += double(moved);
      if (moved == 0) {
        cnt.pinched_vertices_left = double(bad_v.size());
        break;
      }
    }
    // Re-clip only where it can change anything. Before the split nothing crosses, so the
    // crossing tets are among the changed ones; their nodes (zone) hold every shift candidate,
    // and the tets touching the zone every candidate's tets. Elsewhere a tet keeps its region,
    // except a piece of the last clip whose nodes are all on the surface: the clip labels it by
    // the indicator at its centroid, not by the side it was cut on, so those are included too.
    std::vector<uint8_t> zone(w.nn(), 0);
    for (int32_t t : changed)
      for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
    auto nio = [&](int32_t i) { const double x = w.val[i]; return !(x < 0) && !(x > 0); };
    scope = gather<int32_t>(w.nt(), threads, [&](std::size_t b, std::size_t e, std::vector<int32_t>& local) {
      for (std::size_t t = b; t < e; ++t) {
        const int32_t* v = &w.T[4 * t];
        if ((zone[v[0]] | zone[v[1]] | zone[v[2]] | zone[v[3]]) ||
            (t >= p0 && t < p1 && nio(v[0]) && nio(v[1]) && nio(v[2]) && nio(v[3])))
          local.push_back(int32_t(t));
      }
    });
    Clipper again(w, cnt, s, opt, threads, true, true);
    again.set_scope(&scope);
    again.run();
    pieces = w.nt() - again.pieces_begin();
    zone.resize(w.nn(), 1);  // the clip's new nodes
    for (uint64_t k : bad) { zone[k >> 32] = 1; zone[k & 0xffffffffu] = 1; }
    for (int32_t v : bad_v) zone[std::size_t(v)] = 1;
    for (int32_t t : again.relabelled())
      for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
    for (std::size_t t = again.pieces_begin(); t < w.nt(); ++t)
      for (int j = 0; j < 4; ++j) zone[w.T[4 * t + j]] = 1;
    touched = std::move(zone);
    vzone.resize(w.nn(), 0);
    for (std::size_t i = 0; i < touched.size(); ++i) vzone[i] |= touched[i];
    compact_gone(w, threads);
  }
}
}  // namespace conformity
}  // namespace bcc
