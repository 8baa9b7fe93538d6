// One clip of the template by one boundary piece (paper §3.3): a box plane or the object.
// It labels the nodes IN / OUT / NIO, finds the crossing edges and their crossing points,
// shifts nodes onto the boundary (pass 1, shift.cpp), forces a shift where a crossing point falls
// on a vertex, and splits what still crosses (pass 2, split.cpp, with the wedges and the centre
// points of wedge.cpp).
#pragma once
#include <algorithm>
#include <array>
#include <climits>
#include <cstdint>
#include <limits>
#include <vector>

#include "base/options.hpp"
#include "base/quality.hpp"
#include "conform/work.hpp"
#include "parallel/gather.hpp"
#include "parallel/incidence.hpp"

namespace bcc {
namespace conformity {

class Clipper {
 public:
  Clipper(Work& w, Counters& cnt, const Surface& s, const MeshOptions& opt, int threads, bool keep_in,
          bool keep_out)
      : w_(w), cnt_(cnt), s_(s), opt_(opt), threads_(threads), keep_in_(keep_in), keep_out_(keep_out) {}
  ~Clipper() {
    for (int32_t x : cand_nodes_) cand_of_[x] = -1;
  }
  Clipper(const Clipper&) = delete;
  Clipper& operator=(const Clipper&) = delete;

  // Restricts the clip to the tets of `scope` (ascending, none removed): every tet that can cross
  // the surface, every tet touching one of their nodes, and nothing outside it changes. Removed
  // tets are then marked TET_GONE in place instead of compacting the array; the pieces are
  // appended as before (indices from pieces_begin() on).
  void set_scope(const std::vector<int32_t>* scope) { scope_ = scope; }
  std::size_t pieces_begin() const { return pieces_begin_; }
  // scoped clips: the tets of the scope whose region changed or that were removed
  const std::vector<int32_t>& relabelled() const { return relabelled_; }
  // nodes moved onto the surface by this clip (pass 1 and forced shifts)
  const std::vector<int32_t>& moved() const { return moved_; }
  // tets incident to node x when x was a shift candidate (else empty)
  template <class Fn>
  void for_incident(int32_t x, Fn&& fn) const {
    if (std::size_t(x) >= cand_of_.size() || cand_of_[x] < 0) return;
    const int32_t ci = cand_of_[x];
    for (int64_t k = inc_.off[ci]; k < inc_.off[ci + 1]; ++k) fn(inc_.items[k]);
  }

  void run();

 private:
  Work& w_;
  Counters& cnt_;
  const Surface& s_;
  const MeshOptions& opt_;
  int threads_;
  bool keep_in_, keep_out_;
  std::vector<int8_t> side_;          // -1 IN, +1 OUT, 0 NIO
  bool any_out_ = false;
  std::vector<int32_t> cross_tets_;   // tets with an IN and an OUT vertex
  std::vector<uint64_t> edges_;       // sorted unique crossing edges
  std::vector<double> et_;            // crossing parameter from the lower id end
  std::vector<Vec3> ep_;              // crossing point
  std::vector<int32_t> enode_;        // node created for the edge in pass 2 (-1)
  bool dry_run_ = false;              // pass 2 on trial (pieces_min_q): the edges it cut
  std::vector<std::size_t> dry_cuts_;
  // incident tets of candidate nodes (CSR)
  std::vector<int32_t>& cand_of_ = w_.cand_of;  // node -> candidate index or -1
  std::vector<int32_t> cand_nodes_;
  Incidence inc_;  // candidate index -> its tets, ascending
  const std::vector<int32_t>* scope_ = nullptr;
  std::vector<int32_t> relabelled_;
  std::size_t pieces_begin_ = 0;
  std::vector<int32_t> moved_;

  // gather over the tets of the scope (all tets without one), in ascending tet order: one list
  // per chunk of tets, or (gather_tets) those lists concatenated
  template <class T, class Fn>
  std::vector<std::vector<T>> gather_tets_lists(Fn&& fn) const {
    if (!scope_)
      return gather_lists<T>(w_.nt(), threads_, [&](std::size_t b, std::size_t e, std::vector<T>& local) {
        for (std::size_t t = b; t < e; ++t) fn(t, local);
      });
    const std::vector<int32_t>& sc = *scope_;
    return gather_lists<T>(sc.size(), threads_, [&](std::size_t b, std::size_t e, std::vector<T>& local) {
      for (std::size_t i = b; i < e; ++i) fn(std::size_t(sc[i]), local);
    });
  }
  template <class T, class Fn>
  std::vector<T> gather_tets(Fn&& fn) const {
    return concat(gather_tets_lists<T>(std::forward<Fn>(fn)));
  }

  int8_t side_of_value(double v) const { return v < 0 ? -1 : (v > 0 ? 1 : 0); }

  void classify();

  void find_crossing();

  std::size_t edge_index(int32_t a, int32_t b) const {
    const uint64_t k = edge_key(a, b);
    return std::size_t(std::lower_bound(edges_.begin(), edges_.end(), k) - edges_.begin());
  }

  // Crossing point of the edge (a, b) with side(a) < 0 < side(b): parameter t from a.
  double crossing(int32_t a, int32_t b, Vec3& out) const;

  void compute_points();

  // min q of the tets incident to candidate ci with node x at position p; 0 if any inverts
  // min q of the tets incident to candidate ci with node x at position p; 0 if any inverts. Stops
  // at the first tet below `limit` (its q is returned: the decision q >= limit is unchanged).
  double min_q_with(int32_t x, int32_t ci, const Vec3& p, double limit = 0) const;

  void build_candidate_incidence();

  // May node x move along the edge to y without leaving the faces it is constrained to?
  bool may_move(int32_t x, int32_t y) const {
    if (w_.flag[x] & NODE_PINNED) return false;
    if (s_.labels && s_.labels->earlier_node(x) && !on_label_rim(x, y)) return false;
    const uint8_t c = w_.flag[x] & uint8_t(NODE_BOX_BITS | NODE_SURFACE) & uint8_t(~s_.bit());
    return (w_.flag[y] & c) == c;
  }

  // Is the edge (x, y) in an open tet and in an assigned one (an edge of the interface between
  // the assigned materials and the rest)? x is a shift candidate.
  bool on_label_rim(int32_t x, int32_t y) const {
    bool open = false, done = false;
    for_incident(x, [&](int32_t t) {
      const int32_t* v = &w_.T[4 * std::size_t(t)];
      if (v[0] != y && v[1] != y && v[2] != y && v[3] != y) return;
      (w_.R[std::size_t(t)] == s_.labels->open ? open : done) = true;
    });
    return open && done;
  }

  // Does node x at p leave its faces of the boundary beyond the box (Work::outer) outside the
  // box's interior? A node of that jagged boundary moved onto this plane could otherwise drag
  // the boundary into the box: a dent of one tet at a box edge. (Such a node stays, and its
  // tets are split.)
  bool keeps_outer(int32_t x, const Vec3& p) const {
    if (w_.outer.empty() || !w_.on_outer[x]) return true;
    auto it = std::lower_bound(w_.outer.begin(), w_.outer.end(), std::array<int32_t, 3>{x, INT32_MIN, INT32_MIN});
    if (it == w_.outer.end() || (*it)[0] != x) return false;  // a cut node: its faces are not listed
    for (; it != w_.outer.end() && (*it)[0] == x; ++it)
      if (enters_box(p, w_.p((*it)[1]), w_.p((*it)[2]))) return false;
    return true;
  }

  // Does the triangle (a, b, c) meet the open box (planes Surface::box_c)? Separating axes: the
  // box's, the triangle's normal, and the nine crosses of its edges with the box's; touching the
  // box's boundary is not meeting it.
  bool enters_box(const Vec3& a, const Vec3& b, const Vec3& c) const {
    const double* bc = s_.box_c;
    const Vec3 ctr(0.5 * (bc[0] + bc[1]), 0.5 * (bc[2] + bc[3]), 0.5 * (bc[4] + bc[5]));
    const Vec3 half(0.5 * (bc[1] - bc[0]), 0.5 * (bc[3] - bc[2]), 0.5 * (bc[5] - bc[4]));
    const Vec3 v0 = a - ctr, v1 = b - ctr, v2 = c - ctr;
    auto separated = [&](const Vec3& L) {
      const double p0 = dot(v0, L), p1 = dot(v1, L), p2 = dot(v2, L);
      const double r = half.x * std::fabs(L.x) + half.y * std::fabs(L.y) + half.z * std::fabs(L.z);
      return std::min(p0, std::min(p1, p2)) >= r || std::max(p0, std::max(p1, p2)) <= -r;
    };
    const Vec3 e[3] = {v1 - v0, v2 - v1, v0 - v2};
    for (int k = 0; k < 3; ++k) {
      Vec3 u(0, 0, 0);
      u[k] = 1;
      if (separated(u)) return false;
      for (const Vec3& ed : e) {
        const Vec3 L = cross(ed, u);
        if (dot(L, L) > 0 && separated(L)) return false;
      }
    }
    const Vec3 n = cross(e[0], e[1]);
    return !(dot(n, n) > 0 && separated(n));
  }

  void move_to_surface(int32_t x, const Vec3& p) {
    w_.set(x, p);
    side_[x] = 0;
    w_.flag[x] |= s_.bit();
    if (s_.is_plane) w_.val[x] = std::numeric_limits<double>::quiet_NaN();
    else w_.val[x] = 0.0;
  }

  // A shift candidate x on crossing edge `edge`, with its candidate index ci and the other end y.
  struct Move { int32_t x, ci, y, edge; };
  // The entries of pass 1 in the order of their commit: (node, edge) by ascending distance from
  // the node to the edge's crossing point (then node, then edge). The commit loop runs serially
  // over them, so their node, candidate and other end are gathered first.
  FillVector<Move> shift_order() const;
  // Pass 1 (§3.3.1): candidates in ascending distance to their nearest crossing point.
  void shift_pass();

  // Would node x at p (on the surface) leave better pieces than the split of its tets as the
  // mesh stands? Both sides are the pieces at x after pass 2: its tets that cross are split (a
  // dry run of split_tet, taken back), the others count as they are.
  bool shift_beats_split(int32_t x, int32_t ci, const Vec3& p);

  // min q of the tets at node x that pass 2 would leave, with the sides as they stand: the pieces
  // that contain x of candidate ci's tets that cross, and its other tets as they are; it stops
  // early at `stop` or below. The nodes, pieces and counts split_tet adds are taken back.
  double pieces_min_q(int32_t x, int32_t ci, double stop = 0);

  // Does the tet with vertices v have vertices on both sides (pass 2 splits it)?
  bool crosses(const int32_t* v) const {
    int ni = 0, no = 0;
    for (int j = 0; j < 4; ++j) {
      ni += side_[v[j]] < 0;
      no += side_[v[j]] > 0;
    }
    return ni && no;
  }

  // A crossing point that falls (numerically) on a vertex: that vertex becomes NIO.
  void force_pass();

  // ---- pass 2 (§3.3.2) -------------------------------------------------------------------
  std::vector<int32_t> out_T_;
  std::vector<RegionCode> out_R_;
  RegionCode parent_region_ = 0;

  int32_t cut(int32_t a, int32_t b) {
    const std::size_t i = edge_index(a, b);
    if (enode_[i] < 0) {
      const uint8_t f = uint8_t((w_.flag[a] & w_.flag[b] & NODE_BOX_BITS) | s_.bit());
      enode_[i] = w_.add(ep_[i], f, s_.is_plane ? std::numeric_limits<double>::quiet_NaN() : 0.0);
      if (!w_.on_outer.empty()) w_.on_outer.push_back(uint8_t(w_.on_outer[a] & w_.on_outer[b]));
      if (dry_run_) dry_cuts_.push_back(i);
    }
    return enode_[i];
  }

  void emit(int32_t a, int32_t b, int32_t c, int32_t d, int sd) {
    if (sd < 0 ? !keep_in_ : !keep_out_) return;
    const double vol = signed_volume(w_.p(a), w_.p(b), w_.p(c), w_.p(d));
    if (vol == 0) cnt_.degenerate += 1;
    if (vol < 0) std::swap(c, d);
    out_T_.insert(out_T_.end(), {a, b, c, d});
    out_R_.push_back(piece_region(sd));
    cnt_.pieces += 1;
  }

  // pyramid apex over the planar quad q0 q1 q2 q3 (cyclic)
  void emit_pyramid(int32_t apex, int32_t q0, int32_t q1, int32_t q2, int32_t q3, int sd) {
    if (diag02(w_, q0, q1, q2, q3)) {
      emit(apex, q0, q1, q2, sd);
      emit(apex, q0, q2, q3, sd);
    } else {
      emit(apex, q1, q2, q3, sd);
      emit(apex, q1, q3, q0, sd);
    }
  }

  // wedge: triangle b0 b1 b2 and triangle t0 t1 t2, bi joined to ti; quads (bi, bj, tj, ti)
  void emit_wedge(const int32_t bt[3], const int32_t tp[3], int sd);

  // centre M of the four crossing points (case 2,2,0), on the surface when segment_root finds it
  int32_t centre(const int32_t c[4], int32_t i1, int32_t i2, int32_t o1, int32_t o2);

  void split_tet(int32_t t);

  // all-NIO tet: inside or outside by the indicator at its centroid (planes: cannot happen)
  int8_t all_nio_side(const int32_t* v) const {
    if (s_.is_plane) return -1;
    const Vec3 c = 0.25 * (w_.p(v[0]) + w_.p(v[1]) + w_.p(v[2]) + w_.p(v[3]));
    return s_.obj->value(c) <= 0 ? -1 : 1;
  }

  // -1: the tet is dropped or replaced by its pieces; else its region after the clip
  RegionCode tet_code(const int32_t* v, RegionCode region) const {
    // a tet assigned by an earlier label clip keeps its material (and is split only to stay
    // conforming with its neighbours)
    if (s_.labels && region != s_.labels->open && !crosses(v)) return region;
    int ni = 0, no = 0;
    for (int j = 0; j < 4; ++j) {
      ni += side_[v[j]] < 0;
      no += side_[v[j]] > 0;
    }
    if (ni && no) return -1;  // crossing now: replaced by its pieces
    const int8_t sd = ni ? -1 : (no ? 1 : all_nio_side(v));
    if (sd < 0 ? !keep_in_ : !keep_out_) return -1;
    if (s_.labels) return sd < 0 ? s_.labels->in : s_.labels->open;
    return s_.is_plane ? region : RegionCode(sd < 0 ? 0 : 1);
  }

  // region of a piece on side sd of the split tet (parent_region_)
  RegionCode piece_region(int sd) const {
    if (s_.is_plane) return parent_region_;
    if (s_.labels) return parent_region_ != s_.labels->open ? parent_region_ : (sd < 0 ? s_.labels->in : s_.labels->open);
    return RegionCode(sd < 0 ? 0 : 1);
  }

  void split_pass();
};

}  // namespace conformity
}  // namespace bcc
