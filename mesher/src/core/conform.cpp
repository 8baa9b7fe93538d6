// Boundary conformity, paper §3.3 (pass 1 shifting §3.3.1, pass 2 splitting §3.3.2, Fig. 7).
//
// One clip routine runs once per boundary piece: the six box planes (exact crossing points; a
// plane no tet straddles costs one scan) and then the object (zeros of the indicator along the
// edges, Indicator::segment_zero). Each clip labels the nodes IN / OUT / NIO, shifts candidates
// onto their nearest crossing point in order of ascending distance when no incident tet falls
// below shift_quality (or, for the object, down to half of it when splitting would leave the
// node's tets much worse), forces a shift when a crossing point falls numerically on a vertex,
// and splits what still crosses.
#include "conform.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <cstdlib>
#include <cstring>

#include "quality.hpp"

namespace bcc {
namespace {

using Clock = std::chrono::steady_clock;

// A crossing point closer than this fraction of its edge to a vertex makes that vertex NIO
// (forced shift): splitting there would leave slivers of numerically zero volume.
constexpr double FORCE_EPS = 1e-3;

// Pass 1 against the object: a shift whose tets fall below shift_quality, but not below this
// fraction of it, is still taken when the pieces pass 2 would otherwise make at the node are
// worse than the shifted node's pieces by more than SHIFT_OVER_SPLIT. Near a box face the
// surface often crosses the face edges a fifth of an edge from a face node: the shift onto the
// surface there leaves q of about 0.17, the split a face triangle with an angle near 160 degrees
// and a tet of q 0.0004.
constexpr double SHIFT_FLOOR = 0.5;
constexpr double SHIFT_OVER_SPLIT = 2.0;

// A node inserted to undo a pinch of the surface (below): never shifted onto the surface.
constexpr uint8_t NODE_PINNED = 0x80;

// Region code of a tet removed by a clip whose array is compacted later (scoped clips).
constexpr int8_t TET_GONE = -2;

struct Work {
  std::vector<double> P;      // #nodes by 3
  FillVector<int32_t> T;      // #tets by 4 (the template's tets array)
  std::vector<int8_t> R;      // #tets region (0 inside, 1 outside; -1 not yet assigned)
  std::vector<uint8_t> flag;  // #nodes constraint bits (conform.hpp)
  std::vector<double> val;    // #nodes object indicator; NaN when stale (node moved or new)
  // node -> candidate index of the running clip, -1 elsewhere (kept between clips, so that a clip
  // touching a few nodes does not fill an array over all of them)
  std::vector<int32_t> cand_of;
  Vec3 p(int32_t i) const { return {P[3 * i], P[3 * i + 1], P[3 * i + 2]}; }
  void set(int32_t i, const Vec3& v) { P[3 * i] = v.x; P[3 * i + 1] = v.y; P[3 * i + 2] = v.z; }
  int32_t add(const Vec3& v, uint8_t f, double value) {
    P.push_back(v.x); P.push_back(v.y); P.push_back(v.z);
    flag.push_back(f);
    val.push_back(value);
    return int32_t(flag.size() - 1);
  }
  std::size_t nn() const { return flag.size(); }
  std::size_t nt() const { return R.size(); }
};

struct Counters {
  double shifted = 0, shifted_over_split = 0, forced = 0, split = 0, steiner = 0, centre = 0;
  double crossing = 0, pieces = 0, degenerate = 0, pinches = 0, pinches_left = 0;
};

// What the clip is clipped by: a box plane (axis, value, side) or the object's indicator.
struct Surface {
  bool is_plane = false;
  int face = -1;     // box face 0..5 for planes
  int axis = 0;
  double c = 0;      // plane coordinate
  bool lo = true;    // inside is x_axis > c (lo face) or x_axis < c (hi face)
  double snap = 0;   // nodes this close to the plane are moved onto it
  const Indicator* obj = nullptr;
  uint8_t bit() const { return is_plane ? uint8_t(1u << face) : NODE_SURFACE; }
};

inline uint64_t edge_key(int32_t a, int32_t b) {
  if (a > b) std::swap(a, b);
  return (uint64_t(uint32_t(a)) << 32) | uint32_t(b);
}

constexpr int TET_EDGES[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};

// Runs fn(begin, end, out) over [0, n) in contiguous chunks on `threads` threads, each chunk
// appending to its own list; the lists are concatenated in chunk order, so the result is the same
// for any thread count.
template <class T, class Fn>
std::vector<std::vector<T>> gather_lists(std::size_t n, int threads, Fn&& fn, std::size_t grain = 1 << 14) {
  const std::size_t nt = std::max<std::size_t>(1, std::min<std::size_t>(std::max(1, threads), (n + grain - 1) / grain));
  std::vector<std::vector<T>> part(nt);
  if (nt == 1) {
    if (n) fn(std::size_t(0), n, part[0]);
    return part;
  }
  run_tasks(int(nt), [&](int k) { fn(n * std::size_t(k) / nt, n * std::size_t(k + 1) / nt, part[k]); });
  return part;
}
template <class T>
std::vector<T> concat(std::vector<std::vector<T>>&& part) {
  if (part.size() == 1) return std::move(part[0]);
  std::size_t total = 0;
  for (auto& p : part) total += p.size();
  std::vector<T> out;
  out.reserve(total);
  for (auto& p : part) {
    out.insert(out.end(), p.begin(), p.end());
    std::vector<T>().swap(p);
  }
  return out;
}
template <class T, class Fn>
std::vector<T> gather(std::size_t n, int threads, Fn&& fn, std::size_t grain = 1 << 14) {
  return concat(gather_lists<T>(n, threads, std::forward<Fn>(fn), grain));
}

// A counting sort by node id on all threads, for items that come a few per node: the items of
// `lists` (in list order, then in order within a list) with node(item) in [0, n), stably sorted by
// that node. The node ids are split into contiguous ranges of about equal numbers of items (by a
// coarse histogram), one task each: the task counts the items of its range per node, moves them
// into an array of its own in that order, and calls
// fn(range, lo, hi, items, end), where items[end[i - lo - 1] (0 for i = lo) .. end[i - lo]) are the
// items of node i. Concatenating what fn makes of each range in range order gives the same result
// for any number of threads whenever fn's result for a node depends only on that node's items.
// Returns the number of ranges.
template <class T, class Node, class Fn>
std::size_t by_node(std::vector<std::vector<T>>&& lists, std::size_t n, int threads, Node&& node, Fn&& fn) {
  const std::size_t nr = std::max<std::size_t>(1, std::min<std::size_t>(thread_count(threads), n >> 15));
  std::vector<std::size_t> bound(nr + 1, n);
  bound[0] = 0;
  if (nr > 1) {
    constexpr int kShift = 12;  // nodes per histogram cell
    const std::size_t nb = (n >> kShift) + 1;
    std::vector<std::vector<std::size_t>> hist(lists.size());
    run_tasks(int(lists.size()), [&](int l) {
      hist[l].assign(nb, 0);
      for (const T& it : lists[l]) ++hist[l][std::size_t(node(it)) >> kShift];
    });
    std::size_t total = 0;
    for (const auto& h : hist)
      for (std::size_t c : h) total += c;
    std::size_t acc = 0, r = 1;
    for (std::size_t b = 0; b < nb && r < nr; ++b) {
      for (const auto& h : hist) acc += h[b];
      while (r < nr && acc * nr >= total * r) bound[r++] = std::min(n, (b + 1) << kShift);
    }
  }
  run_tasks(int(nr), [&](int r) {
    const std::size_t lo = bound[std::size_t(r)], hi = bound[std::size_t(r) + 1];
    std::vector<int64_t> end(hi - lo + 1, 0);
    for (const auto& l : lists)
      for (const T& it : l) {
        const std::size_t k = std::size_t(node(it));
        if (k >= lo && k < hi) ++end[k - lo + 1];
      }
    for (std::size_t i = 0; i < hi - lo; ++i) end[i + 1] += end[i];
    FillVector<T> items(static_cast<std::size_t>(end[hi - lo]));
    for (const auto& l : lists)
      for (const T& it : l) {
        const std::size_t k = std::size_t(node(it));
        if (k >= lo && k < hi) items[std::size_t(end[k - lo]++)] = it;
      }
    end.pop_back();  // end[i] is now the end of node lo + i's items
    fn(std::size_t(r), lo, hi, items.data(), end);
  });
  return nr;
}

// The distinct edge keys (edge_key) of `lists` in ascending order, those of at least min_copies
// copies for which keep(key) holds, counted on all threads (by_node on the smaller end).
template <class Keep>
std::vector<uint64_t> distinct_edges(std::vector<std::vector<uint64_t>>&& lists, std::size_t n, int threads,
                                     std::size_t min_copies, Keep&& keep) {
  std::vector<std::vector<uint64_t>> part(std::size_t(thread_count(threads)));
  const std::size_t nr = by_node(std::move(lists), n, threads, [](uint64_t k) { return k >> 32; },
                                 [&](std::size_t r, std::size_t lo, std::size_t hi, uint64_t* k, const std::vector<int64_t>& end) {
    auto& out = part[r];
    for (std::size_t a = lo, b = 0; a < hi; ++a) {
      const std::size_t e = std::size_t(end[a - lo]);
      if (e - b >= min_copies) {
        std::sort(k + b, k + e);
        for (std::size_t i = b; i < e;) {
          std::size_t j = i + 1;
          while (j < e && k[j] == k[i]) ++j;
          if (j - i >= min_copies && keep(k[i])) out.push_back(k[i]);
          i = j;
        }
      }
      b = e;
    }
  });
  part.resize(nr);
  return concat(std::move(part));
}

// Sorts v by a strict total order `less` (no two elements equal) that orders first by a key
// key(x) >= 0, so the result is the one sorted order whatever the thread count. The elements are
// distributed into about v.size() / 16 buckets of equal key width (bucket of key k:
// floor(k * scale), monotonic in k), then each bucket is sorted on its own: a few passes over
// memory and sorts of a few elements instead of one sort of the whole array.
template <class T, class Key, class Less>
void sort_by_key(FillVector<T>& v, Key&& key, Less&& less, int threads) {
  const std::size_t n = v.size();
  const std::size_t nt = std::size_t(std::max(1, thread_count(threads)));
  if (n < 1024) {  // as fast as the buckets' set-up
    std::sort(v.begin(), v.end(), less);
    return;
  }
  // one task per contiguous range of v: [n c / nt, n (c + 1) / nt)
  auto first = [&](std::size_t c) { return n * c / nt; };
  std::vector<double> kmax(nt, 0.0);
  std::atomic<bool> finite(true);
  run_tasks(int(nt), [&](int c) {
    double m = 0;
    bool ok = true;
    for (std::size_t i = first(c); i < first(c + 1); ++i) {
      const double k = key(v[i]);
      ok &= k >= 0 && k <= std::numeric_limits<double>::max();
      m = std::max(m, k);
    }
    kmax[c] = m;
    if (!ok) finite = false;
  });
  const double top = *std::max_element(kmax.begin(), kmax.end());
  std::size_t nb = 1;
  while (nb < n / 16) nb <<= 1;
  const double scale = double(nb) / top;
  if (!finite || !(top > 0) || !(scale <= std::numeric_limits<double>::max())) {
    std::sort(v.begin(), v.end(), less);
    return;
  }
  auto bucket = [&](const T& x) { return std::min(nb - 1, std::size_t(key(x) * scale)); };
  // per task and bucket: the count, then where the task writes
  std::vector<std::size_t> at(nt * nb, 0);
  run_tasks(int(nt), [&](int c) {
    std::size_t* cnt = &at[std::size_t(c) * nb];
    for (std::size_t i = first(c); i < first(c + 1); ++i) ++cnt[bucket(v[i])];
  });
  std::vector<std::size_t> start(nb + 1, 0);
  for (std::size_t b = 0, sum = 0; b < nb; ++b) {
    start[b] = sum;
    for (std::size_t c = 0; c < nt; ++c) {
      const std::size_t k = at[c * nb + b];
      at[c * nb + b] = sum;
      sum += k;
    }
  }
  start[nb] = n;
  FillVector<T> out(n);
  run_tasks(int(nt), [&](int c) {
    std::size_t* pos = &at[std::size_t(c) * nb];
    for (std::size_t i = first(c); i < first(c + 1); ++i) out[pos[bucket(v[i])]++] = v[i];
  });
  dynamic_for(nb, threads, 256, [&](std::size_t b0, std::size_t b1, int) {
    for (std::size_t b = b0; b < b1; ++b)
      std::sort(out.begin() + std::ptrdiff_t(start[b]), out.begin() + std::ptrdiff_t(start[b + 1]), less);
  });
  v.swap(out);
}

// Removes the tets marked TET_GONE, keeping the order of the others: each chunk is compacted in
// place in parallel, then the chunks are moved down in order.
void compact_gone(Work& w, int threads) {
  const std::size_t m = w.nt(), grain = std::size_t(1) << 16;
  const std::size_t nc = std::max<std::size_t>(1, std::min<std::size_t>(std::max(1, threads), (m + grain - 1) / grain));
  std::vector<std::size_t> kept(nc, 0);
  parallel_for(nc, int(nc), [&](std::size_t c0, std::size_t c1) {
    for (std::size_t c = c0; c < c1; ++c) {
      const std::size_t b = m * c / nc, e = m * (c + 1) / nc;
      std::size_t wpos = b;
      for (std::size_t t = b; t < e; ++t) {
        if (w.R[t] == TET_GONE) continue;
        if (wpos != t) {
          std::copy(&w.T[4 * t], &w.T[4 * t] + 4, &w.T[4 * wpos]);
          w.R[wpos] = w.R[t];
        }
        ++wpos;
      }
      kept[c] = wpos - b;
    }
  }, 1);
  std::size_t wpos = 0;
  for (std::size_t c = 0; c < nc; ++c) {
    const std::size_t b = m * c / nc;
    if (wpos != b) {
      std::memmove(&w.T[4 * wpos], &w.T[4 * b], 4 * kept[c] * sizeof(int32_t));
      std::memmove(&w.R[wpos], &w.R[b], kept[c]);
    }
    wpos += kept[c];
  }
  w.T.resize(4 * wpos);
  w.R.resize(wpos);
}

// Shorter diagonal of the planar quad p0 p1 p2 p3 (cyclic order); ties go to the diagonal
// through the smallest node id, so that both tets sharing the quad choose the same one.
inline bool diag02(const Work& w, int32_t p0, int32_t p1, int32_t p2, int32_t p3) {
  const Vec3 d02 = w.p(p2) - w.p(p0), d13 = w.p(p3) - w.p(p1);
  const double l02 = dot(d02, d02), l13 = dot(d13, d13);
  if (l02 < l13) return true;
  if (l13 < l02) return false;
  const int32_t m = std::min(std::min(p0, p1), std::min(p2, p3));
  return m == p0 || m == p2;
}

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
    for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1]; ++k) fn(inc_[k]);
  }

  void run() {
    pieces_begin_ = w_.nt();
    classify();
    if (!any_out_ && s_.is_plane) return;  // no node beyond the plane: nothing crosses or drops
    find_crossing();
    if (cross_tets_.empty() && !any_out_) return;  // nothing straddles, nothing to drop
    compute_points();
    shift_pass();
    force_pass();
    split_pass();
  }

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
  std::vector<int64_t> inc_off_;
  FillVector<int32_t> inc_;       // (every slot written by the parallel fill)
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

  void classify() {
    const std::size_t n = w_.nn();
    side_.assign(n, 0);
    std::atomic<bool> any_out(false);
    parallel_for(n, threads_, [&](std::size_t b, std::size_t e) {
      bool out = false;
      for (std::size_t i = b; i < e; ++i) {
        int8_t s;
        if (w_.flag[i] & s_.bit()) {
          s = 0;
        } else if (s_.is_plane) {
          double& x = w_.P[3 * i + s_.axis];
          if (x != s_.c && std::fabs(x - s_.c) <= s_.snap) {  // numerically on the plane
            x = s_.c;
            w_.val[i] = std::numeric_limits<double>::quiet_NaN();
          }
          s = x == s_.c ? 0 : ((s_.lo ? x > s_.c : x < s_.c) ? -1 : 1);
          if (s == 0) w_.flag[i] |= s_.bit();
        } else {
          s = side_of_value(w_.val[i]);
          if (s == 0) w_.flag[i] |= NODE_SURFACE;
        }
        side_[i] = s;
        out |= s > 0;
      }
      if (out) any_out = true;
    });
    any_out_ = any_out;
  }

  void find_crossing() {
    cross_tets_ = gather_tets<int32_t>([&](std::size_t t, std::vector<int32_t>& local) {
      const int32_t* v = &w_.T[4 * t];
      const int s0 = side_[v[0]], s1 = side_[v[1]], s2 = side_[v[2]], s3 = side_[v[3]];
      const bool in = (s0 < 0) | (s1 < 0) | (s2 < 0) | (s3 < 0), out = (s0 > 0) | (s1 > 0) | (s2 > 0) | (s3 > 0);
      if (in & out) local.push_back(int32_t(t));
    });
    // Each crossing edge comes from several tets: bucket the other ends by the smaller node id
    // (counting sort, a few per bucket), then sort and deduplicate each bucket; the same sorted
    // unique list as one sort of all keys, without sorting millions of them.
    edges_.clear();
    if (6 * cross_tets_.size() < w_.nn() / 4) {  // few (a plane, a re-clip): one sort of the keys
      for (int32_t t : cross_tets_) {
        const int32_t* v = &w_.T[4 * std::size_t(t)];
        for (auto& ed : TET_EDGES) {
          const int32_t a = v[ed[0]], b = v[ed[1]];
          if (side_[a] * side_[b] < 0) edges_.push_back(edge_key(a, b));
        }
      }
      std::sort(edges_.begin(), edges_.end());
      edges_.erase(std::unique(edges_.begin(), edges_.end()), edges_.end());
    } else {
      auto keys = gather_lists<uint64_t>(cross_tets_.size(), threads_, [&](std::size_t b, std::size_t e,
                                                                          std::vector<uint64_t>& local) {
        for (std::size_t i = b; i < e; ++i) {
          const int32_t* v = &w_.T[4 * std::size_t(cross_tets_[i])];
          for (auto& ed : TET_EDGES) {
            const int32_t a = v[ed[0]], b = v[ed[1]];
            if (side_[a] * side_[b] < 0) local.push_back(edge_key(a, b));
          }
        }
      });
      edges_ = distinct_edges(std::move(keys), w_.nn(), threads_, 1, [](uint64_t) { return true; });
    }
    cnt_.crossing += double(edges_.size());
  }

  std::size_t edge_index(int32_t a, int32_t b) const {
    const uint64_t k = edge_key(a, b);
    return std::size_t(std::lower_bound(edges_.begin(), edges_.end(), k) - edges_.begin());
  }

  // Crossing point of the edge (a, b) with side(a) < 0 < side(b): parameter t from a.
  double crossing(int32_t a, int32_t b, Vec3& out) const {
    const Vec3 pa = w_.p(a), pb = w_.p(b), d = pb - pa;
    if (s_.is_plane) {
      double t = (s_.c - pa[s_.axis]) / (pb[s_.axis] - pa[s_.axis]);
      t = std::min(1.0, std::max(0.0, t));
      out = pa + t * d;
      out[s_.axis] = s_.c;  // exactly on the plane
      return t;
    }
    // the ends' indicator values (their signs are the sides), else only the signs
    double fa = w_.val[a], fb = w_.val[b];
    if (!(fa < 0 && fb > 0)) fa = -1, fb = 1;
    const double t = s_.obj->segment_zero(pa, pb, fa, fb);
    out = pa + t * d;
    return t;
  }

  void compute_points() {
    const std::size_t ne = edges_.size();
    et_.assign(ne, 0);
    ep_.assign(ne, Vec3());
    enode_.assign(ne, -1);
    parallel_for(ne, s_.is_plane ? 1 : threads_, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        const int32_t u = int32_t(edges_[i] >> 32), v = int32_t(edges_[i] & 0xffffffffu);
        Vec3 p;
        if (side_[u] < 0) {
          et_[i] = crossing(u, v, p);
        } else {
          et_[i] = 1.0 - crossing(v, u, p);
        }
        ep_[i] = p;
      }
    }, 256);
  }

  // min q of the tets incident to candidate ci with node x at position p; 0 if any inverts
  // min q of the tets incident to candidate ci with node x at position p; 0 if any inverts. Stops
  // at the first tet below `limit` (its q is returned: the decision q >= limit is unchanged).
  double min_q_with(int32_t x, int32_t ci, const Vec3& p, double limit = 0) const {
    // memory bound (random reads of the tets' vertices): issue the reads of all the candidate's
    // tets, then of their vertices, before the first quality
    for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1]; ++k) __builtin_prefetch(&w_.T[4 * std::size_t(inc_[k])]);
    for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1]; ++k) {
      const int32_t* v = &w_.T[4 * std::size_t(inc_[k])];
      for (int j = 0; j < 4; ++j) __builtin_prefetch(&w_.P[3 * std::size_t(v[j])]);
    }
    // in batches of tets (the qualities vectorise), taken in order as one at a time
    double qmin = 1e300;
    double X[4][3][kQualityBatch], q[kQualityBatch];
    for (int64_t k0 = inc_off_[ci]; k0 < inc_off_[ci + 1]; k0 += kQualityBatch) {
      const int n = int(std::min<int64_t>(kQualityBatch, inc_off_[ci + 1] - k0));
      for (int i = 0; i < kQualityBatch; ++i) {
        const int32_t* v = &w_.T[4 * std::size_t(inc_[k0 + (i < n ? i : 0)])];
        for (int j = 0; j < 4; ++j) {
          const Vec3 c = v[j] == x ? p : w_.p(v[j]);
          X[j][0][i] = c.x;
          X[j][1][i] = c.y;
          X[j][2][i] = c.z;
        }
      }
      tet_quality_batch(X, q);
      for (int i = 0; i < n; ++i) {
        qmin = std::min(qmin, q[i]);
        if (qmin <= 0) return 0;
        if (qmin < limit) return qmin;
      }
    }
    return qmin;
  }

  void build_candidate_incidence() {
    const std::size_t n = w_.nn();
    for (int32_t x : cand_nodes_) cand_of_[x] = -1;
    cand_of_.resize(n, -1);
    cand_nodes_.clear();
    for (uint64_t k : edges_) {
      for (int32_t x : {int32_t(k >> 32), int32_t(k & 0xffffffffu)}) {
        if (cand_of_[x] < 0) {
          cand_of_[x] = int32_t(cand_nodes_.size());
          cand_nodes_.push_back(x);
        }
      }
    }
    const std::size_t nc = cand_nodes_.size();
    // the tets touching a candidate, found by one parallel scan, then the CSR over those only
    // a whole-mesh scan reads one byte per node (a candidate or not), not the 4-byte index
    std::vector<uint8_t> is_cand;
    if (!scope_) {
      is_cand.assign(n, 0);
      for (int32_t x : cand_nodes_) is_cand[x] = 1;
    }
    const std::vector<std::vector<int32_t>> near = gather_tets_lists<int32_t>([&](std::size_t t, std::vector<int32_t>& local) {
      const int32_t* v = &w_.T[4 * t];
      // (indices: the AND of four is negative only when none is a candidate)
      const bool hit = scope_ ? (cand_of_[v[0]] & cand_of_[v[1]] & cand_of_[v[2]] & cand_of_[v[3]]) >= 0
                              : (is_cand[v[0]] | is_cand[v[1]] | is_cand[v[2]] | is_cand[v[3]]) != 0;
      if (hit) local.push_back(int32_t(t));
    });
    std::vector<uint8_t>().swap(is_cand);
    // CSR by the lists of `near` (in tet order): per list and candidate a count, then each list
    // fills its slots, so every candidate's tets stay in ascending order for any thread count
    const std::size_t nk = near.size();
    std::vector<std::vector<int64_t>> pos(nk, std::vector<int64_t>(nc, 0));
    auto chunk = [&](std::size_t k, auto&& fn) {
      for (int32_t t : near[k]) {
        const int32_t* v = &w_.T[4 * std::size_t(t)];
        for (int j = 0; j < 4; ++j) {
          const int32_t c = cand_of_[v[j]];
          if (c >= 0) fn(c, t);
        }
      }
    };
    parallel_for(nk, int(nk), [&](std::size_t k0, std::size_t k1) {
      for (std::size_t k = k0; k < k1; ++k) chunk(k, [&](int32_t c, int32_t) { ++pos[k][c]; });
    }, 1);
    inc_off_.assign(nc + 1, 0);
    for (std::size_t c = 0; c < nc; ++c) {
      int64_t o = inc_off_[c];
      for (std::size_t k = 0; k < nk; ++k) {
        const int64_t n = pos[k][c];
        pos[k][c] = o;
        o += n;
      }
      inc_off_[c + 1] = o;
    }
    inc_.resize(std::size_t(inc_off_[nc]));
    parallel_for(nk, int(nk), [&](std::size_t k0, std::size_t k1) {
      for (std::size_t k = k0; k < k1; ++k) chunk(k, [&](int32_t c, int32_t t) { inc_[std::size_t(pos[k][c]++)] = t; });
    }, 1);
  }

  // May node x move along the edge to y without leaving the faces it is constrained to?
  bool may_move(int32_t x, int32_t y) const {
    if (w_.flag[x] & NODE_PINNED) return false;
    const uint8_t c = w_.flag[x] & uint8_t(NODE_BOX_BITS | NODE_SURFACE) & uint8_t(~s_.bit());
    return (w_.flag[y] & c) == c;
  }

  void move_to_surface(int32_t x, const Vec3& p) {
    w_.set(x, p);
    side_[x] = 0;
    w_.flag[x] |= s_.bit();
    if (s_.is_plane) w_.val[x] = std::numeric_limits<double>::quiet_NaN();
    else w_.val[x] = 0.0;
  }

  // Pass 1 (§3.3.1): candidates in ascending distance to their nearest crossing point.
  void shift_pass() {
    build_candidate_incidence();
    struct Entry { double d; int32_t node; int32_t edge; };
    const std::size_t ne = edges_.size();
    FillVector<Entry> entries(2 * ne);
    parallel_for(ne, threads_, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        const int32_t u = int32_t(edges_[i] >> 32), v = int32_t(edges_[i] & 0xffffffffu);
        entries[2 * i] = {norm(ep_[i] - w_.p(u)), u, int32_t(i)};
        entries[2 * i + 1] = {norm(ep_[i] - w_.p(v)), v, int32_t(i)};
      }
    }, 1 << 14);
    // ascending (d, node, edge), compared as one 128-bit integer: d >= 0, so the bits of d are
    // in the order of d, and one comparison costs no branch per field
    auto rank = [](const Entry& a) {
      uint64_t bits;
      std::memcpy(&bits, &a.d, sizeof bits);
      return static_cast<unsigned __int128>(bits) << 64 | (uint64_t(uint32_t(a.node)) << 32 | uint32_t(a.edge));
    };
    sort_by_key(entries, [](const Entry& a) { return a.d; }, [&](const Entry& a, const Entry& b) {
      return rank(a) < rank(b);
    }, threads_);
    // the commit loops below run serially over the entries in order: their node, candidate and
    // other end are gathered first (in parallel) so that those loops read them in sequence
    struct Move { int32_t x, ci, y, edge; };
    FillVector<Move> mv(entries.size());  // (every slot written by the parallel fill)
    parallel_for(entries.size(), threads_, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        const Entry& en = entries[i];
        const uint64_t k = edges_[std::size_t(en.edge)];
        const int32_t u = int32_t(k >> 32), v = int32_t(k & 0xffffffffu);
        mv[i] = {en.node, cand_of_[en.node], en.node == u ? v : u, en.edge};
      }
    }, 1 << 14);
    FillVector<Entry>().swap(entries);
    // The entries are committed strictly in order (the result is the sequential one). Per block
    // of entries, the quality test of each candidate's first eligible entry is evaluated first in
    // parallel on the positions at the block's start; at commit it is reused unless a vertex of
    // one of the candidate's tets moved earlier in the block, and recomputed then. A move marks
    // the candidates of its tets (`dirty`): exactly those whose tets have a vertex that moved.
    const double limit = opt_.shift_quality, floor = SHIFT_FLOOR * limit;
    std::vector<uint8_t> tried(cand_nodes_.size(), 0);
    std::vector<uint32_t> seen(cand_nodes_.size(), 0), dirty(cand_nodes_.size(), 0);
    constexpr std::size_t kBlock = 8192;
    std::vector<double> qspec;
    std::vector<uint32_t> spec;  // entry offsets within the block
    for (std::size_t b0 = 0, block = 1; b0 < mv.size(); b0 += kBlock, ++block) {
      const std::size_t b1 = std::min(mv.size(), b0 + kBlock);
      const uint32_t stamp = uint32_t(block);
      spec.clear();
      qspec.assign(b1 - b0, std::numeric_limits<double>::quiet_NaN());
      for (std::size_t i = b0; i < b1; ++i) {
        if (i + 16 < b1) {  // memory bound: the per-node and per-candidate bytes read ahead
          const Move& f = mv[i + 16];
          __builtin_prefetch(&tried[f.ci]);
          __builtin_prefetch(&seen[f.ci]);
          __builtin_prefetch(&side_[f.x]);
          __builtin_prefetch(&side_[f.y]);
          __builtin_prefetch(&w_.flag[f.x]);
          __builtin_prefetch(&w_.flag[f.y]);
        }
        const Move& e = mv[i];
        if (tried[e.ci] || seen[e.ci] == stamp || side_[e.x] == 0 || side_[e.y] == 0 || !may_move(e.x, e.y)) continue;
        seen[e.ci] = stamp;
        spec.push_back(uint32_t(i - b0));
      }
      parallel_for(spec.size(), threads_, [&](std::size_t b, std::size_t e) {
        for (std::size_t k = b; k < e; ++k) {
          const Move& en = mv[b0 + spec[k]];
          qspec[spec[k]] = min_q_with(en.x, en.ci, ep_[en.edge], limit);
        }
      }, 256);
      for (std::size_t i = b0; i < b1; ++i) {
        if (i + 16 < b1) {
          const Move& f = mv[i + 16];
          __builtin_prefetch(&tried[f.ci]);
          __builtin_prefetch(&dirty[f.ci]);
          __builtin_prefetch(&side_[f.x]);
          __builtin_prefetch(&side_[f.y]);
        }
        // an entry whose speculative test passed will most likely move its node, and a move marks
        // the candidates of its tets: the candidate's list bounds, then the list, then the tets'
        // vertex rows, then their candidate ids are read ahead, each stage a few entries later
        if (i + 16 < b1 && qspec[i + 16 - b0] >= limit) __builtin_prefetch(&inc_off_[mv[i + 16].ci]);
        if (i + 12 < b1 && qspec[i + 12 - b0] >= limit) {
          const int32_t c = mv[i + 12].ci;
          const int32_t* l = inc_.data() + inc_off_[c];
          __builtin_prefetch(l);
          if (inc_off_[c + 1] - inc_off_[c] > 16) __builtin_prefetch(l + 16);
        }
        if (i + 8 < b1 && qspec[i + 8 - b0] >= limit) {
          const int32_t c = mv[i + 8].ci;
          for (int64_t k = inc_off_[c]; k < inc_off_[c + 1]; ++k) __builtin_prefetch(&w_.T[4 * std::size_t(inc_[k])]);
        }
        if (i + 3 < b1 && qspec[i + 3 - b0] >= limit) {
          const int32_t c = mv[i + 3].ci;
          for (int64_t k = inc_off_[c]; k < inc_off_[c + 1]; ++k) {
            const int32_t* v = &w_.T[4 * std::size_t(inc_[k])];
            for (int j = 0; j < 4; ++j) __builtin_prefetch(&cand_of_[v[j]]);
          }
        }
        const Move& e = mv[i];
        const int32_t x = e.x, ci = e.ci, y = e.y;
        if (tried[ci] || side_[x] == 0) continue;
        if (side_[y] == 0) continue;  // the other end moved: this edge no longer crosses
        if (!may_move(x, y)) continue;
        tried[ci] = 1;
        double q = qspec[i - b0];
        const bool fresh = !std::isnan(q) && dirty[ci] != stamp;
        if (!fresh) q = min_q_with(x, ci, ep_[e.edge], limit);
        const bool over_split = !s_.is_plane && q < limit && q >= floor &&
                                min_q_with(x, ci, ep_[e.edge], floor) >= floor && shift_beats_split(x, ci, ep_[e.edge]);
        if (over_split) cnt_.shifted_over_split += 1;
        if (q >= limit || over_split) {
          move_to_surface(x, ep_[e.edge]);
          moved_.push_back(x);
          for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1]; ++k) {
            const int32_t* v = &w_.T[4 * inc_[k]];
            for (int j = 0; j < 4; ++j) {
              const int32_t c = cand_of_[v[j]];
              if (c >= 0) dirty[c] = stamp;
            }
          }
          cnt_.shifted += 1;
        }
      }
    }
  }

  // Would node x at p (on the surface) leave better pieces than the split of its tets as the
  // mesh stands? Both sides are the pieces at x after pass 2: its tets that cross are split (a
  // dry run of split_tet, taken back), the others count as they are.
  bool shift_beats_split(int32_t x, int32_t ci, const Vec3& p) {
    const double split_q = pieces_min_q(x, ci);
    const Vec3 px = w_.p(x);
    const int8_t sx = side_[x];
    w_.set(x, p);
    side_[x] = 0;
    const double shift_q = pieces_min_q(x, ci, SHIFT_OVER_SPLIT * split_q);
    w_.set(x, px);
    side_[x] = sx;
    return shift_q > SHIFT_OVER_SPLIT * split_q;
  }

  // min q of the tets at node x that pass 2 would leave, with the sides as they stand: the pieces
  // that contain x of candidate ci's tets that cross, and its other tets as they are; it stops
  // early at `stop` or below. The nodes, pieces and counts split_tet adds are taken back.
  double pieces_min_q(int32_t x, int32_t ci, double stop = 0) {
    double qmin = 1e300;
    auto q_of = [&](const int32_t* v) { return tet_quality(w_.p(v[0]), w_.p(v[1]), w_.p(v[2]), w_.p(v[3])); };
    // the tets that stay as they are first: no split is tried when one of them decides
    for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1] && qmin > stop; ++k) {
      const int32_t* v = &w_.T[4 * std::size_t(inc_[k])];
      if (!crosses(v)) qmin = std::min(qmin, q_of(v));
    }
    const std::size_t nn = w_.nn(), nt = out_T_.size(), nr = out_R_.size();
    const Counters saved = cnt_;
    dry_run_ = true;
    for (int64_t k = inc_off_[ci]; k < inc_off_[ci + 1] && qmin > stop; ++k) {
      const int32_t t = inc_[k];
      if (!crosses(&w_.T[4 * std::size_t(t)])) continue;
      const std::size_t first = out_T_.size();
      split_tet(t);
      for (std::size_t i = first; i < out_T_.size(); i += 4) {
        const int32_t* v = &out_T_[i];
        if (v[0] == x || v[1] == x || v[2] == x || v[3] == x) qmin = std::min(qmin, q_of(v));
      }
    }
    dry_run_ = false;
    out_T_.resize(nt);
    out_R_.resize(nr);
    w_.P.resize(3 * nn);
    w_.flag.resize(nn);
    w_.val.resize(nn);
    for (std::size_t i : dry_cuts_) enode_[i] = -1;
    dry_cuts_.clear();
    cnt_ = saved;
    return qmin;
  }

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
  void force_pass() {
    for (std::size_t i = 0; i < edges_.size(); ++i) {
      const int32_t u = int32_t(edges_[i] >> 32), v = int32_t(edges_[i] & 0xffffffffu);
      if (side_[u] * side_[v] >= 0) continue;
      const double t = et_[i];
      int32_t x = -1, y = -1;
      if (t < FORCE_EPS) { x = u; y = v; }
      else if (t > 1.0 - FORCE_EPS) { x = v; y = u; }
      else continue;
      const int32_t ci = cand_of_[x];
      if (may_move(x, y) && min_q_with(x, ci, ep_[i]) > 0) {
        move_to_surface(x, ep_[i]);
        moved_.push_back(x);
      } else if (s_.is_plane) {
        // must lie exactly on the plane: keep the node where it is and split normally
        continue;
      } else {
        side_[x] = 0;  // within FORCE_EPS of the surface: NIO where it stands
        w_.flag[x] |= NODE_SURFACE;
        w_.val[x] = 0.0;
      }
      cnt_.forced += 1;
    }
  }

  // ---- pass 2 (§3.3.2) -------------------------------------------------------------------
  std::vector<int32_t> out_T_;
  std::vector<int8_t> out_R_;
  int8_t parent_region_ = 0;

  int32_t cut(int32_t a, int32_t b) {
    const std::size_t i = edge_index(a, b);
    if (enode_[i] < 0) {
      const uint8_t f = uint8_t((w_.flag[a] & w_.flag[b] & NODE_BOX_BITS) | s_.bit());
      enode_[i] = w_.add(ep_[i], f, s_.is_plane ? std::numeric_limits<double>::quiet_NaN() : 0.0);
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
    out_R_.push_back(s_.is_plane ? parent_region_ : int8_t(sd < 0 ? 0 : 1));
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
  void emit_wedge(const int32_t bt[3], const int32_t tp[3], int sd) {
    if (sd < 0 ? !keep_in_ : !keep_out_) return;
    // diagonal of quad k (pairs k, k+1): true = b_k–t_{k+1}, false = b_{k+1}–t_k
    bool dg[3];
    for (int k = 0; k < 3; ++k) {
      const int j = (k + 1) % 3;
      dg[k] = diag02(w_, bt[k], bt[j], tp[j], tp[k]);
    }
    // a vertex where two diagonals meet: b_k if dg[k] and !dg[k-1] (quad k-1 joins b_k–t_{k-1})
    for (int k = 0; k < 3; ++k) {
      const int j = (k + 1) % 3, i = (k + 2) % 3;  // pairs in order i, k, j
      // quads touching vertex pair k: quad k (pairs k,j) and quad i (pairs i,k)
      const bool bk = dg[k] && !dg[i];   // b_k–t_j and b_k–t_i
      const bool tk = !dg[k] && dg[i];   // t_k–b_j and t_k–b_i
      if (bk) {
        emit(bt[k], tp[0], tp[1], tp[2], sd);
        emit_pyramid(bt[k], bt[j], bt[i], tp[i], tp[j], sd);
        return;
      }
      if (tk) {
        emit(tp[k], bt[0], bt[1], bt[2], sd);
        emit_pyramid(tp[k], bt[j], bt[i], tp[i], tp[j], sd);
        return;
      }
    }
    // cyclic diagonals: Steiner point at the centroid, 8 tets
    Vec3 c(0, 0, 0);
    for (int k = 0; k < 3; ++k) c = c + w_.p(bt[k]) + w_.p(tp[k]);
    c = (1.0 / 6.0) * c;
    const int32_t s = w_.add(c, 0, std::numeric_limits<double>::quiet_NaN());
    cnt_.steiner += 1;
    emit(s, bt[0], bt[1], bt[2], sd);
    emit(s, tp[0], tp[1], tp[2], sd);
    for (int k = 0; k < 3; ++k) emit_pyramid(s, bt[k], bt[(k + 1) % 3], tp[(k + 1) % 3], tp[k], sd);
  }

  // centre M of the four crossing points (case 2,2,0), on the surface when segment_root finds it
  int32_t centre(const int32_t c[4], int32_t i1, int32_t i2, int32_t o1, int32_t o2) {
    Vec3 m(0, 0, 0);
    for (int k = 0; k < 4; ++k) m = m + w_.p(c[k]);
    m = 0.25 * m;
    uint8_t f = s_.bit();
    if (s_.is_plane) {
      m[s_.axis] = s_.c;
    } else {
      // project onto the surface along a segment from m to a point of the other sign inside the
      // tet: first towards the midpoint of the opposite edge, else towards its vertices (whose
      // sign is known), so that a surface point is always found and m stays strictly inside
      const double vm = s_.obj->value(m);
      if (vm != 0) {
        const bool in = vm < 0;
        const int32_t e0 = in ? o1 : i1, e1 = in ? o2 : i2;
        const Vec3 targets[3] = {0.5 * (w_.p(e0) + w_.p(e1)), w_.p(e0), w_.p(e1)};
        for (int k = 0; k < 3; ++k) {
          const Vec3 far = k == 0 ? m + 0.95 * (targets[k] - m) : targets[k];
          const double vf = s_.obj->value(far);
          if (in ? !(vf > 0) : !(vf < 0)) continue;
          const Vec3 lo_p = in ? m : far, hi_p = in ? far : m;
          const Vec3 d = hi_p - lo_p;
          const double t = s_.obj->segment_zero(lo_p, hi_p, in ? vm : vf, in ? vf : vm);
          m = lo_p + t * d;
          break;
        }
      }
    }
    cnt_.centre += 1;
    return w_.add(m, f, s_.is_plane ? std::numeric_limits<double>::quiet_NaN() : 0.0);
  }

  void split_tet(int32_t t) {
    const int32_t* v0 = &w_.T[4 * t];
    int32_t I[4], O[4], N[4];
    int ni = 0, no = 0, nn = 0;
    for (int k = 0; k < 4; ++k) {
      const int32_t x = v0[k];
      if (side_[x] < 0) I[ni++] = x;
      else if (side_[x] > 0) O[no++] = x;
      else N[nn++] = x;
    }
    parent_region_ = w_.R[t];
    if (ni == 1 && no == 3) {
      const int32_t c[3] = {cut(I[0], O[0]), cut(I[0], O[1]), cut(I[0], O[2])};
      emit(I[0], c[0], c[1], c[2], -1);
      emit_wedge(c, O, +1);
    } else if (ni == 3 && no == 1) {
      const int32_t c[3] = {cut(I[0], O[0]), cut(I[1], O[0]), cut(I[2], O[0])};
      emit(O[0], c[0], c[1], c[2], +1);
      emit_wedge(c, I, -1);
    } else if (ni == 1 && no == 2) {
      const int32_t a = cut(I[0], O[0]), b = cut(I[0], O[1]);
      emit(I[0], a, b, N[0], -1);
      emit_pyramid(N[0], a, b, O[1], O[0], +1);
    } else if (ni == 2 && no == 1) {
      const int32_t a = cut(I[0], O[0]), b = cut(I[1], O[0]);
      emit(O[0], a, b, N[0], +1);
      emit_pyramid(N[0], a, b, I[1], I[0], -1);
    } else if (ni == 1 && no == 1) {
      const int32_t a = cut(I[0], O[0]);
      emit(I[0], a, N[0], N[1], -1);
      emit(O[0], a, N[0], N[1], +1);
    } else {  // 2, 2, 0
      const int32_t c11 = cut(I[0], O[0]), c12 = cut(I[0], O[1]), c21 = cut(I[1], O[0]), c22 = cut(I[1], O[1]);
      const int32_t cc[4] = {c11, c12, c21, c22};
      const int32_t m = centre(cc, I[0], I[1], O[0], O[1]);
      // inside: triangles (I1 c11 c12), (I2 c21 c22); quads (I1 I2 c21 c11), (I1 I2 c22 c12)
      emit(m, I[0], c11, c12, -1);
      emit(m, I[1], c21, c22, -1);
      emit_pyramid(m, I[0], I[1], c21, c11, -1);
      emit_pyramid(m, I[0], I[1], c22, c12, -1);
      // outside: triangles (O1 c11 c21), (O2 c12 c22); quads (O1 O2 c12 c11), (O1 O2 c22 c21)
      emit(m, O[0], c11, c21, +1);
      emit(m, O[1], c12, c22, +1);
      emit_pyramid(m, O[0], O[1], c12, c11, +1);
      emit_pyramid(m, O[0], O[1], c22, c21, +1);
    }
    cnt_.split += 1;
  }

  // all-NIO tet: inside or outside by the indicator at its centroid (planes: cannot happen)
  int8_t all_nio_side(const int32_t* v) const {
    if (s_.is_plane) return -1;
    const Vec3 c = 0.25 * (w_.p(v[0]) + w_.p(v[1]) + w_.p(v[2]) + w_.p(v[3]));
    return s_.obj->value(c) <= 0 ? -1 : 1;
  }

  // -1: the tet is dropped or replaced by its pieces; else its region after the clip
  int8_t tet_code(const int32_t* v, int8_t region) const {
    int ni = 0, no = 0;
    for (int j = 0; j < 4; ++j) {
      ni += side_[v[j]] < 0;
      no += side_[v[j]] > 0;
    }
    if (ni && no) return -1;  // crossing now: replaced by its pieces
    const int8_t sd = ni ? -1 : (no ? 1 : all_nio_side(v));
    if (sd < 0 ? !keep_in_ : !keep_out_) return -1;
    return s_.is_plane ? region : int8_t(sd < 0 ? 0 : 1);
  }

  void split_pass() {
    out_T_.clear();
    out_R_.clear();
    for (std::size_t k = 0; k < cross_tets_.size(); ++k) {
      const int32_t t = cross_tets_[k];
      if (crosses(&w_.T[4 * std::size_t(t)])) split_tet(t);
    }
    if (scope_) {
      // only tets of the scope can change: label them in place, mark the removed ones
      const std::vector<int32_t>& sc = *scope_;
      relabelled_ = gather<int32_t>(sc.size(), threads_, [&](std::size_t b, std::size_t e, std::vector<int32_t>& local) {
        for (std::size_t i = b; i < e; ++i) {
          const std::size_t t = std::size_t(sc[i]);
          int8_t c = tet_code(&w_.T[4 * t], w_.R[t]);
          if (c < 0) c = TET_GONE;
          if (c != w_.R[t]) local.push_back(int32_t(t));
          w_.R[t] = c;
        }
      }, 1 << 12);
      pieces_begin_ = w_.nt();
      w_.T.insert(w_.T.end(), out_T_.begin(), out_T_.end());
      w_.R.insert(w_.R.end(), out_R_.begin(), out_R_.end());
      return;
    }
    // keep / drop / label the rest in place (in parallel; dropped or replaced tets marked
    // TET_GONE and removed by a parallel compaction), then append the pieces
    const std::size_t m = w_.nt();
    std::atomic<bool> any_gone(false);
    parallel_for(m, threads_, [&](std::size_t b, std::size_t e) {
      bool gone = false;
      for (std::size_t t = b; t < e; ++t) {
        const int8_t c = tet_code(&w_.T[4 * t], w_.R[t]);
        w_.R[t] = c < 0 ? TET_GONE : c;
        gone |= c < 0;
      }
      if (gone) any_gone = true;
    }, 1 << 14);
    if (any_gone) compact_gone(w_, threads_);
    pieces_begin_ = w_.nt();
    w_.T.insert(w_.T.end(), out_T_.begin(), out_T_.end());
    w_.R.insert(w_.R.end(), out_R_.begin(), out_R_.end());
  }
};

void refresh_values(Work& w, const Indicator& obj, int threads) {
  std::vector<int32_t> stale;
  for (std::size_t i = 0; i < w.nn(); ++i)
    if (std::isnan(w.val[i])) stale.push_back(int32_t(i));
  parallel_for(stale.size(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) w.val[stale[k]] = obj.value(w.p(stale[k]));
  }, 512);
}

// Boundary triangles of each region (patch by the box face all three nodes lie on, else
// interface), outward for their region; the interface between two regions appears once.
// With `scope`, only the faces of those tets: exact for every face whose two tets are in it.
void extract_faces(const Work& w, TetMesh& out, int threads, const std::vector<int32_t>* scope = nullptr) {
  static const int F[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward faces
  struct Face { int32_t k[3]; int32_t tet; int8_t local; };
  const std::size_t m = scope ? scope->size() : w.nt();
  // candidate faces (all three nodes constrained), gathered in tet order
  auto found = gather_lists<Face>(m, threads, [&](std::size_t b, std::size_t e, std::vector<Face>& local) {
    for (std::size_t i = b; i < e; ++i) {
      const std::size_t t = scope ? std::size_t((*scope)[i]) : i;
      const int32_t* v = &w.T[4 * t];
      const int nf = (w.flag[v[0]] != 0) + (w.flag[v[1]] != 0) + (w.flag[v[2]] != 0) + (w.flag[v[3]] != 0);
      if (nf < 3) continue;
      for (int f = 0; f < 4; ++f) {
        const int32_t a = v[F[f][0]], b = v[F[f][1]], c = v[F[f][2]];
        if (!w.flag[a] || !w.flag[b] || !w.flag[c]) continue;
        Face fc{{a, b, c}, int32_t(t), int8_t(f)};
        std::sort(fc.k, fc.k + 3);
        local.push_back(fc);
      }
    }
  });
  // by the smallest node id (stable: tet order kept), then each node's faces by (k1, k2, tet): the
  // order of one comparison sort on (k0, k1, k2, tet); a face's copies are then adjacent
  struct Part {
    std::vector<int32_t> faces;
    std::vector<int8_t> patch, region;
    double nonmanifold = 0;
  };
  std::vector<Part> parts(std::size_t(thread_count(threads)));
  const std::size_t nr = by_node(std::move(found), w.nn(), threads, [](const Face& fc) { return fc.k[0]; },
                                 [&](std::size_t r, std::size_t lo, std::size_t hi, Face* faces, const std::vector<int64_t>& end) {
    Part& out = parts[r];
    auto push = [&](const Face& fc, int8_t patch, int8_t region) {
      const int32_t* v = &w.T[4 * fc.tet];
      for (int j = 0; j < 3; ++j) out.faces.push_back(v[F[fc.local][j]]);
      out.patch.push_back(patch);
      out.region.push_back(region);
    };
    for (std::size_t node = lo, b = 0; node < hi; ++node) {
      const std::size_t e = std::size_t(end[node - lo]);
      if (e - b > 1)
        std::sort(faces + b, faces + e, [](const Face& x, const Face& y) {
          if (x.k[1] != y.k[1]) return x.k[1] < y.k[1];
          if (x.k[2] != y.k[2]) return x.k[2] < y.k[2];
          return x.tet < y.tet;
        });
      for (std::size_t i = b; i < e;) {
        std::size_t j = i + 1;
        while (j < e && std::equal(faces[j].k, faces[j].k + 3, faces[i].k)) ++j;
        if (j - i == 1) {
          const Face& fc = faces[i];
          const uint8_t common = w.flag[fc.k[0]] & w.flag[fc.k[1]] & w.flag[fc.k[2]] & NODE_BOX_BITS;
          int8_t patch = PATCH_INTERFACE;
          if (common) {
            int bit = 0;
            while (!(common & (1u << bit))) ++bit;
            patch = int8_t(PATCH_XMIN + bit);
          }
          push(fc, patch, w.R[fc.tet]);
        } else if (j - i == 2) {
          const int8_t r0 = w.R[faces[i].tet], r1 = w.R[faces[i + 1].tet];
          if (r0 != r1) push(r0 == 0 ? faces[i] : faces[i + 1], PATCH_INTERFACE, 0);
        } else {
          out.nonmanifold += 1;
        }
        i = j;
      }
      b = e;
    }
  });
  double nonmanifold = 0;
  std::size_t total = 0;
  for (std::size_t r = 0; r < nr; ++r) total += parts[r].patch.size();
  out.faces.reserve(out.faces.size() + 3 * total);
  out.face_patch.reserve(out.face_patch.size() + total);
  out.face_region.reserve(out.face_region.size() + total);
  for (std::size_t r = 0; r < nr; ++r) {
    Part& p = parts[r];
    out.faces.insert(out.faces.end(), p.faces.begin(), p.faces.end());
    out.face_patch.insert(out.face_patch.end(), p.patch.begin(), p.patch.end());
    out.face_region.insert(out.face_region.end(), p.region.begin(), p.region.end());
    nonmanifold += p.nonmanifold;
    p = Part();
  }
  out.info["nonmanifold_faces"] = nonmanifold;
}



// Region boundary edges in more than two boundary triangles: the surface pinches along a tet edge
// whose two ends are on it (a saddle of the indicator between lattice nodes), so the tets around
// the edge alternate between the regions. The edge is split at its midpoint, a pinned IN or OUT
// node by the indicator there, and the clip by the object runs again on what now crosses.
// With `zone`, only the edges with an end in it, from the faces of the tets touching it: all faces
// through such an edge are found there, with both their tets. With both_ends, only the edges with
// both ends in it, from the tets with two nodes in it (which hold every face through such an
// edge), a smaller set.
std::vector<uint64_t> pinched_edges(const Work& w, int threads, const std::vector<uint8_t>* zone = nullptr,
                                    bool both_ends = false) {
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
    if (q > best_q) { best_q = q; pm = p; val = v; }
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

// Splits every tet around each edge of `edges` (skipping edges whose tets another edge of this
// round already splits) at the edge midpoint; returns the number of edges split. `changed`
// receives the tets rewritten or added.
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
      for (auto& ed : TET_EDGES) {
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
  for (int f = 0; f < 6; ++f) {
    Surface s;
    s.is_plane = true;
    s.face = f;
    s.axis = f / 2;
    s.c = bp.c[f];
    s.lo = (f % 2) == 0;
    s.snap = bp.snap;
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
}

}  // namespace

TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress) {
  const auto t0 = Clock::now();
  const int threads = thread_count(opt.threads);
  const std::size_t n0 = tmpl.n_points(), m0 = tmpl.n_tets();
  if (tmpl.node_value.size() != n0) throw InputError("template mesh: node_value has the wrong length");
  if (!tmpl.node_box.empty() && tmpl.node_box.size() != n0)
    throw InputError("template mesh: node_box has the wrong length");
  {
    std::atomic<bool> bad(false);
    parallel_for(tmpl.tets.size(), threads, [&](std::size_t b, std::size_t e) {
      bool any = false;
      for (std::size_t k = b; k < e; ++k) any |= uint32_t(tmpl.tets[k]) >= uint32_t(n0);
      if (any) bad = true;
    }, 1 << 16);
    if (bad) throw InputError("template mesh: tet node id out of range");
  }

  Work w;
  w.P = std::move(tmpl.points);
  w.T = std::move(tmpl.tets);
  w.val = std::move(tmpl.node_value);
  w.flag.assign(n0, 0);
  if (!tmpl.node_box.empty())
    for (std::size_t i = 0; i < n0; ++i) w.flag[i] = tmpl.node_box[i] & NODE_BOX_BITS;
  w.R.reserve(m0 + m0 / 4);  // room for the pieces (pages never written are never resident)
  w.R.assign(m0, 0);
  {
    std::vector<uint8_t>().swap(tmpl.node_box);
    std::vector<int8_t>().swap(tmpl.tet_level);
  }
  // nodes flagged on a box face lie exactly on it
  const double planes[6] = {box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z};
  for (std::size_t i = 0; i < n0; ++i)
    if (w.flag[i])
      for (int f = 0; f < 6; ++f)
        if (w.flag[i] & (1u << f)) {
          double& x = w.P[3 * i + f / 2];
          if (x != planes[f]) { x = planes[f]; w.val[i] = std::numeric_limits<double>::quiet_NaN(); }
        }
  progress("conform", 0.0);

  Counters cnt;
  auto lap = [t = Clock::now()]() mutable {
    const auto now = Clock::now();
    const double s = std::chrono::duration<double>(now - t).count();
    t = now;
    return s;
  };
  double t_box, t_clip, t_pinch = 0, t_out;
  const int8_t keep = opt.material == Material::Inside ? 0 : (opt.material == Material::Outside ? 1 : -1);
  const bool box_clear = drop_box_margin(w, obj, box, keep, threads);
  if (!box_clear) clip_box_planes(w, cnt, box, opt, threads, progress);
  refresh_values(w, obj, threads);
  t_box = lap();
  progress("conform", 0.65);
  {
    Surface s;
    s.obj = &obj;
    // both sides are kept until pinches are undone, then the material selects
    // the pieces of the last clip are at the end of the array
    std::size_t pieces = 0;
    {
      Clipper first(w, cnt, s, opt, threads, true, true);
      first.run();
      pieces = w.nt() - first.pieces_begin();
    }  // its buffers (the pieces among them) are freed here
    t_clip = lap();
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
    constexpr int MAX_PINCH_ROUNDS = 16;
    for (int round = 0;; ++round) {
      // (before the first round, touched = the surface nodes and every pinched edge has both ends
      // there)
      const std::vector<uint64_t> bad = pinched_edges(w, threads, &touched, round == 0);
      if (bad.empty()) break;
      if (round == MAX_PINCH_ROUNDS) {
        cnt.pinches_left = double(bad.size());
        break;
      }
      const std::size_t p1 = w.nt(), p0 = p1 - pieces;
      cnt.pinches += double(split_edges_at_midpoints(w, bad, obj, threads, changed));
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
      for (int32_t t : again.relabelled())
        for (int j = 0; j < 4; ++j) zone[w.T[4 * std::size_t(t) + j]] = 1;
      for (std::size_t t = again.pieces_begin(); t < w.nt(); ++t)
        for (int j = 0; j < 4; ++j) zone[w.T[4 * t + j]] = 1;
      touched = std::move(zone);
      compact_gone(w, threads);
    }
    t_pinch = lap();
    if (keep >= 0) {
      // the other material's tets marked, then removed in order
      std::atomic<bool> any(false);
      parallel_for(w.nt(), threads, [&](std::size_t b, std::size_t e) {
        bool gone = false;
        for (std::size_t t = b; t < e; ++t)
          if (w.R[t] != keep) {
            w.R[t] = TET_GONE;
            gone = true;
          }
        if (gone) any = true;
      }, 1 << 16);
      if (any) compact_gone(w, threads);
    }
  }
  progress("conform", 0.9);

  // compact: only used nodes, in their original order (the used ones flagged, numbered by a
  // prefix count over chunks of nodes, then copied and the tets renumbered, on all threads)
  TetMesh out;
  {
    const std::size_t nn = w.nn(), nt4 = w.T.size();
    std::vector<int32_t> remap(nn, -1);
    int32_t next = 0;  // used nodes
    {
      std::vector<std::atomic<uint8_t>> used(nn);  // (value-initialised: zero)
      parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
        for (std::size_t k = b; k < e; ++k) used[std::size_t(w.T[k])].store(1, std::memory_order_relaxed);
      }, 1 << 16);
      const std::size_t grain = std::size_t(1) << 16, nc = std::max<std::size_t>(1, (nn + grain - 1) / grain);
      std::vector<int32_t> first(nc + 1, 0);
      parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
        for (std::size_t c = c0; c < c1; ++c) {
          int32_t k = 0;
          for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i) k += used[i].load(std::memory_order_relaxed);
          first[c + 1] = k;
        }
      }, 1);
      for (std::size_t c = 0; c < nc; ++c) first[c + 1] += first[c];
      next = first[nc];
      parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
        for (std::size_t c = c0; c < c1; ++c) {
          int32_t k = first[c];
          for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i)
            if (used[i].load(std::memory_order_relaxed)) remap[i] = k++;
        }
      }, 1);
    }
    Work c;
    c.P.resize(3 * std::size_t(next));
    c.flag.resize(next);
    parallel_for(nn, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i)
        if (remap[i] >= 0) {
          const int32_t j = remap[i];
          std::copy(&w.P[3 * i], &w.P[3 * i] + 3, &c.P[3 * std::size_t(j)]);
          c.flag[j] = w.flag[i];
          if (w.val[i] == 0) c.flag[j] |= NODE_SURFACE;
        }
    }, 1 << 15);
    parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k) w.T[k] = remap[std::size_t(w.T[k])];
    }, 1 << 16);
    c.T = std::move(w.T);
    c.R = std::move(w.R);
    w = Work();
    extract_faces(c, out, threads);
    out.points = std::move(c.P);
    out.tets = std::move(c.T);
    out.region = std::move(c.R);
    // the tets of the other material and beyond the box were written once: give their pages back
    release_tail(out.tets);
    release_tail(out.region);
  }
  out.info["nodes_shifted"] = cnt.shifted;
  out.info["nodes_shifted_over_split"] = cnt.shifted_over_split;  // of them, below shift_quality
  out.info["nodes_forced"] = cnt.forced;
  out.info["tets_split"] = cnt.split;
  out.info["split_pieces"] = cnt.pieces;
  out.info["steiner_points"] = cnt.steiner;
  out.info["centre_points"] = cnt.centre;
  out.info["crossing_edges"] = cnt.crossing;
  out.info["degenerate_pieces"] = cnt.degenerate;
  out.info["pinches_split"] = cnt.pinches;
  out.info["pinches_left"] = cnt.pinches_left;
  out.info["box_clear"] = box_clear ? 1.0 : 0.0;
  t_out = lap();
  out.timings_s["conform_box"] = t_box;      // the six box-plane clips (or the box-clear test) and the indicator at their new nodes
  out.timings_s["conform_clip"] = t_clip;    // the object clip: shifting and splitting
  out.timings_s["conform_pinch"] = t_pinch;  // the pinch search and repair rounds
  out.timings_s["conform_output"] = t_out;   // material selection, node compaction, boundary faces
  out.timings_s["conform"] = std::chrono::duration<double>(Clock::now() - t0).count();
  progress("conform", 1.0);
  return out;
}

}  // namespace bcc
