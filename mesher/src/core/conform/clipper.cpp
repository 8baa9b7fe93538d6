// The clip's labelling: node sides, crossing tets and edges, crossing points.
#include "conform/clipper.hpp"

#include <atomic>
#include <cmath>

#include "parallel/by_node.hpp"
#include "parallel/parallel.hpp"

namespace bcc {
namespace conformity {

void Clipper::run() {
  pieces_begin_ = w_.nt();
  classify();
  if (!any_out_ && s_.is_plane) return;  // no node beyond the plane: nothing crosses or drops
  find_crossing();
  // nothing straddles, nothing to drop (a label clip still assigns its open tets)
  if (cross_tets_.empty() && !any_out_ && !s_.labels) return;
  compute_points();
  shift_pass();
  force_pass();
  split_pass();
}

void Clipper::classify() {
  const std::size_t n = w_.nn();
  side_.assign(n, 0);
  std::atomic<bool> any_out(false);
  parallel_for(n, threads_, [&](std::size_t b, std::size_t e) {
    bool out = false;
    for (std::size_t i = b; i < e; ++i) {
      int8_t s;
      if (s_.labels && (*s_.labels->frozen)[i]) {
        s = 0;
      } else if (w_.flag[i] & s_.bit()) {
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

void Clipper::find_crossing() {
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
      for (auto& ed : kTetEdges) {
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
        for (auto& ed : kTetEdges) {
          const int32_t a = v[ed[0]], b = v[ed[1]];
          if (side_[a] * side_[b] < 0) local.push_back(edge_key(a, b));
        }
      }
    });
    edges_ = distinct_edges(std::move(keys), w_.nn(), threads_, 1, [](uint64_t) { return true; });
  }
  cnt_.crossing += double(edges_.size());
}

double Clipper::crossing(int32_t a, int32_t b, Vec3& out) const {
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

void Clipper::compute_points() {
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

}  // namespace conformity
}  // namespace bcc
