// The statistics JSON in one call (mesh_stats): one measuring pass over the tets, one light pass for
// the diameters and the order statistics, one over the faces.
#include "metrics/metrics.hpp"

#include <algorithm>
#include <atomic>
#include <cstring>
#include <limits>
#include <utility>
#include <cmath>
#include <string>

#include "base/common.hpp"
#include "base/quality.hpp"
#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

namespace {

// Kahan-Babuska (Neumaier) compensated sum.
struct CompensatedSum {
  double s = 0, c = 0;
  void add(double x) {
    const double t = s + x;
    c += std::fabs(s) >= std::fabs(x) ? (s - t) + x : (x - t) + s;
    s = t;
  }
  double value() const { return s + c; }
};

struct SlotSums {
  int64_t count = 0;
  CompensatedSum volume, q, diameter;
  GroupSums result() const { return {count, volume.value(), q.value(), diameter.value()}; }
};

// Per-tet measures of a batch of tets, with the arithmetic of tet_quality() and tet_metrics()
// (the same values, bit for bit: no contraction), sharing the face normals and edge lengths
// between them. Structure of arrays over kBatch tets, so that the compiler vectorises the square
// roots and divisions (metrics.cpp is built with -fno-math-errno); on x86-64 Linux a second
// AVX2 version is chosen at load time when the processor has it (same values: no FMA).
constexpr int kBatch = 16;

struct Batch {
  double q[kBatch], volume[kBatch], diameter[kBatch];
  double cos_dihedral[6][kBatch];  // clamp(-u_i . u_j) of the unit outward face normals, i < j
};

// tets[idx[k]] for k < count; the rest of the batch repeats the first tet.
template <bool kDihedral>
BCC_SIMD_CLONES void measure_batch(const double* points, const int32_t* tets, const std::size_t* idx,
                                    int count, Batch& out) {
  double X[4][3][kBatch];
  for (int k = 0; k < kBatch; ++k) {
    const int32_t* v = tets + 4 * idx[k < count ? k : 0];
    for (int i = 0; i < 4; ++i) {
      const double* p = points + 3 * static_cast<std::size_t>(v[i]);
      X[i][0][k] = p[0];
      X[i][1][k] = p[1];
      X[i][2][k] = p[2];
    }
  }
  for (int k = 0; k < kBatch; ++k) {
    const Vec3 a(X[0][0][k], X[0][1][k], X[0][2][k]), b(X[1][0][k], X[1][1][k], X[1][2][k]),
        c(X[2][0][k], X[2][1][k], X[2][2][k]), d(X[3][0][k], X[3][1][k], X[3][2][k]);
    const Vec3 ba = b - a, ca = c - a, da = d - a, cb = c - b, db = d - b, dc = d - c;
    // Face normals opposite a, b, c, d (outward for a positively oriented tet); n1 and n3 are
    // the exact negatives of the cross products of tet_quality's face areas: the norms agree.
    const Vec3 n0 = cross(cb, db), n1 = cross(da, ca), n2 = cross(ba, da), n3 = cross(ca, ba);
    const double nn0 = norm(n0), nn1 = norm(n1), nn2 = norm(n2), nn3 = norm(n3);
    const double l_ba = norm(ba), l_ca = norm(ca), l_da = norm(da), l_cb = norm(cb),
                 l_db = norm(db), l_dc = norm(dc);
    const double vol = dot(cross(ba, ca), da) / 6.0;
    out.volume[k] = vol;
    out.diameter[k] = std::max(std::max(std::max(l_ba, l_ca), std::max(l_da, l_cb)), std::max(l_db, l_dc));
    const double area = 0.5 * nn0 + 0.5 * nn1 + 0.5 * nn2 + 0.5 * nn3;
    const double r_in = 3.0 * vol / area;
    const double p1 = l_ba * l_dc, p2 = l_ca * l_db, p3 = l_da * l_cb;
    const double sq = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3);
    const double R = std::sqrt(sq > 0 ? sq : 1.0) / (24.0 * vol);
    const double ratio = r_in / R;
    out.q[k] = ((vol > 0) & (sq > 0)) ? 9.0 * ratio * ratio : 0.0;
    if constexpr (kDihedral) {
      const double i0 = 1.0 / nn0, i1 = 1.0 / nn1, i2 = 1.0 / nn2, i3 = 1.0 / nn3;
      // a zero normal (or one too short for its inverse) is left as it is: a guard on what
      // doubles represent, not on a length, so that tets of any size are measured alike
      constexpr double kMax = std::numeric_limits<double>::max();
      const double s0 = i0 <= kMax ? i0 : 1.0, s1 = i1 <= kMax ? i1 : 1.0,
                   s2 = i2 <= kMax ? i2 : 1.0, s3 = i3 <= kMax ? i3 : 1.0;
      const Vec3 u0 = s0 * n0, u1 = s1 * n1, u2 = s2 * n2, u3 = s3 * n3;
      auto cl = [](double x) { return x < -1.0 ? -1.0 : (x > 1.0 ? 1.0 : x); };
      out.cos_dihedral[0][k] = cl(-dot(u0, u1));
      out.cos_dihedral[1][k] = cl(-dot(u0, u2));
      out.cos_dihedral[2][k] = cl(-dot(u0, u3));
      out.cos_dihedral[3][k] = cl(-dot(u1, u2));
      out.cos_dihedral[4][k] = cl(-dot(u1, u3));
      out.cos_dihedral[5][k] = cl(-dot(u2, u3));
    }
  }
}

// The bin of tet_metrics' dihedral histogram for an angle of cosine c.
inline int dihedral_bin_of_cos(double c, int bins) {
  const double ang = std::acos(c) * kRadToDeg;
  return std::min(bins - 1, static_cast<int>(ang * (bins / 180.0)));
}

// Doubles as ordered integers (and back), for bisection over all doubles of an interval.
inline int64_t ordered_key(double x) {
  int64_t b;
  std::memcpy(&b, &x, sizeof b);
  return b >= 0 ? b : -(b & INT64_MAX);
}
inline double from_ordered_key(int64_t k) {
  const int64_t b = k >= 0 ? k : ((-k) | INT64_MIN);
  double x;
  std::memcpy(&x, &b, sizeof x);
  return x;
}

// Bins by cosine without an acos per angle. The bin of cosine c is the number of k >= 1 whose
// threshold t_k (the largest cosine of bin >= k, found by bisection on dihedral_bin_of_cos
// itself) is >= c, so the bins are those of tet_metrics exactly. A table over c in [-1, 1] gives
// a lower bound of that number; a step or two up the descending thresholds finish it.
class DihedralBins {
 public:
  explicit DihedralBins(int bins) : desc_(bins) {
    for (int k = 1; k < bins; ++k) {
      int64_t lo = ordered_key(-1.0), hi = ordered_key(1.0);  // bin(lo) >= k > bin(hi)
      while (hi - lo > 1) {
        const int64_t mid = lo + (hi - lo) / 2;
        (dihedral_bin_of_cos(from_ordered_key(mid), bins) >= k ? lo : hi) = mid;
      }
      desc_[k - 1] = from_ordered_key(lo);
    }
    desc_[bins - 1] = -INFINITY;  // sentinel
    // A table fine enough that no cell holds two thresholds: then one step finishes the count.
    for (cells_ = 1024;; cells_ *= 2) {
      table_.assign(cells_ + 1, 0);
      bool fine_enough = true;
      for (int i = 0; i <= cells_; ++i) {
        const double c_lo = -1.0 + i * (2.0 / cells_) - 1e-9, c_up = c_lo + 2.0 / cells_ + 2e-9;
        table_[i] = static_cast<uint8_t>(count(std::min(1.0, c_up)));
        fine_enough &= count(std::max(-1.0, c_lo)) - table_[i] <= 1;
      }
      if (fine_enough || cells_ >= (1 << 20)) break;
    }
  }
  int operator()(double c) const {
    const double x = (c + 1.0) * (cells_ / 2.0);
    const int cell = x > 0 ? (x < cells_ ? static_cast<int>(x) : cells_) : 0;
    const int from = table_[cell];
    return from + (desc_[from] >= c);
  }

 private:
  int count(double c) const {
    int k = 0;
    while (desc_[k] >= c) ++k;
    return k;
  }
  std::vector<double> desc_;
  std::vector<uint8_t> table_;
  int cells_ = 0;
};

// numpy.histogram's bins over ascending edges: -1 outside [edges[0], edges.back()].
class EdgeBins {
 public:
  explicit EdgeBins(const std::vector<double>& edges)
      : e_(edges.data()), nb_(static_cast<int>(edges.size()) - 1) {
    const double w = edges.back() - edges.front();
    scale_ = w > 0 ? nb_ / w : 0.0;
  }
  int operator()(double x) const {
    if (!(x >= e_[0] && x <= e_[nb_])) return -1;
    const double f = (x - e_[0]) * scale_;
    int i = f < nb_ ? static_cast<int>(f) : nb_ - 1;
    while (i > 0 && x < e_[i]) --i;
    while (i < nb_ - 1 && x >= e_[i + 1]) ++i;
    return i;
  }
  int bins() const { return nb_; }

 private:
  const double* e_;
  int nb_;
  double scale_;
};

// numpy.linspace(start, stop, num) (endpoint included), value for value.
std::vector<double> linspace(double start, double stop, int num) {
  std::vector<double> y(num);
  const int div = num - 1;
  const double delta = stop - start;
  const double step = delta / div;
  for (int i = 0; i < num; ++i) y[i] = (step == 0 ? (double(i) / div) * delta : double(i) * step) + start;
  y[num - 1] = stop;
  return y;
}

constexpr int kFineBins = 1 << 16;  // the q histogram that locates order statistics
constexpr std::size_t kBlock = 1 << 14;  // tets (faces) per block of the floating sums

inline uint16_t fine_bin(double q) {
  if (!(q >= 0)) return 0;
  const double f = q * kFineBins;
  return f < kFineBins - 1 ? static_cast<uint16_t>(f) : static_cast<uint16_t>(kFineBins - 1);
}

// Per block: the sums of each slot (uint8 of the group id) present in it, in slot order.
using BlockSums = std::vector<std::pair<uint8_t, GroupSums>>;

// Merges per-block sums in block order (compensated), then slots in id order.
void merge_blocks(const std::vector<BlockSums>& blocks, GroupSums* total,
                  std::vector<std::pair<int, GroupSums>>& groups) {
  SlotSums slot[256];
  for (const auto& b : blocks)
    for (const auto& [s, g] : b) {
      slot[s].count += g.count;
      slot[s].volume.add(g.volume);
      slot[s].q.add(g.q);
      slot[s].diameter.add(g.diameter);
    }
  SlotSums all;
  for (int id = -128; id < 128; ++id) {
    const SlotSums& s = slot[static_cast<uint8_t>(static_cast<int8_t>(id))];
    if (s.count == 0) continue;
    groups.emplace_back(id, s.result());
    all.count += s.count;
    all.volume.add(s.volume.value());
    all.q.add(s.q.value());
    all.diameter.add(s.diameter.value());
  }
  if (total) *total = all.result();
}

// Collects the block's slot sums and clears the slots it touched.
void flush_block(SlotSums* slot, std::vector<uint8_t>& touched, BlockSums& out) {
  std::sort(touched.begin(), touched.end());
  out.clear();
  for (uint8_t s : touched) {
    out.emplace_back(s, slot[s].result());
    slot[s] = SlotSums();
  }
  touched.clear();
}

// One task's share of the first pass.
struct Local {
  std::vector<uint32_t> fine;
  std::vector<int64_t> q_counts, dihedral_counts;
  double q_min = INFINITY, d_min = INFINITY, d_max = -INFINITY, c_min = INFINITY, c_max = -INFINITY;
  int64_t inverted = 0, zero = 0;
};

// What the first pass leaves for the second: the fine q bin and D of every tet (every slot
// written by the first pass, or the stats throw), and the fine histogram of q.
struct TetScratch {
  FillVector<uint16_t> qbin;
  FillVector<double> diam;
  std::vector<uint64_t> fine;
};

// The fine bins holding the requested ranks, and each rank's place inside its bin.
struct RankTargets {
  std::vector<int16_t> target_of;           // per fine bin: its target, or -1
  std::vector<int> targets;                 // fine bin of each target
  std::vector<std::pair<int, uint64_t>> rank_at;  // per rank: (target, rank in bin)
};

void check_input(const StatsInput& in) {
  const std::size_t n = in.n_tets;
  if (n == 0) throw InputError("the mesh has no tetrahedra");
  if (in.dihedral_bins < 1 || in.dihedral_bins > 255)
    throw InputError("dihedral_bins must be between 1 and 255");
  if (in.diameter_bins < 1) throw InputError("diameter_bins must be at least 1");
  if (in.q_edges.size() < 2) throw InputError("q_edges: at least two edges");
  for (std::size_t i = 1; i < in.q_edges.size(); ++i)
    if (!(in.q_edges[i - 1] <= in.q_edges[i])) throw InputError("q_edges must ascend");
  for (int64_t r : in.q_ranks)
    if (r < 0 || static_cast<std::size_t>(r) >= n) throw InputError("q_ranks: a rank is outside 0..n_tets-1");
  if (n >= (std::size_t(1) << 32)) throw InputError("too many tets for the statistics");
}

// The tasks' shares merged (in task order) into st and the fine histogram.
void merge_locals(const std::vector<Local>& local, const StatsInput& in, int q_bins, MeshStats& st, TetScratch& sc) {
  std::vector<uint64_t>& fine = sc.fine;
  fine.assign(kFineBins, 0);
  st.q_counts.assign(q_bins, 0);
  st.dihedral_counts.assign(in.dihedral_bins, 0);
  st.q_min = st.diameter_min = st.dihedral_max = INFINITY;
  st.diameter_max = -INFINITY;
  double c_min = INFINITY, c_max = -INFINITY;
  for (const Local& L : local) {
    for (int i = 0; i < kFineBins; ++i) fine[i] += L.fine[i];
    for (int i = 0; i < q_bins; ++i) st.q_counts[i] += L.q_counts[i];
    for (int i = 0; i < in.dihedral_bins; ++i) st.dihedral_counts[i] += L.dihedral_counts[i];
    st.q_min = std::min(st.q_min, L.q_min);
    st.diameter_min = std::min(st.diameter_min, L.d_min);
    st.diameter_max = std::max(st.diameter_max, L.d_max);
    c_min = std::min(c_min, L.c_min);
    c_max = std::max(c_max, L.c_max);
    st.inverted += L.inverted;
    st.zero_volume += L.zero;
  }
  st.dihedral_min = std::acos(c_max) * kRadToDeg;
  st.dihedral_max = std::acos(c_min) * kRadToDeg;
}

// The first pass: q, volume, dihedral angles and D of every tet, summed per region, counted in
// the histograms of q and of the dihedral angles, and the fine bin of q.
void measure_tets(const StatsInput& in, int nt, MeshStats& st, TetScratch& sc) {
  const std::size_t n = in.n_tets;
  const DihedralBins dihedral_bins(in.dihedral_bins);
  const EdgeBins q_bins(in.q_edges);
  const std::size_t n_blocks = (n + kBlock - 1) / kBlock;
  sc.qbin.resize(n);
  sc.diam.resize(n);
  FillVector<uint16_t>& qbin = sc.qbin;
  FillVector<double>& diam = sc.diam;
  std::vector<Local> local(nt);
  std::vector<BlockSums> block_sums(n_blocks);
  std::atomic<std::size_t> next_block{0};
  std::atomic<bool> bad_id{false};
  const uint32_t n_points32 = static_cast<uint32_t>(std::min<std::size_t>(in.n_points, UINT32_MAX));

  run_tasks(nt, [&](int w) {
    Local& L = local[w];
    L.fine.assign(kFineBins, 0);
    L.q_counts.assign(q_bins.bins(), 0);
    L.dihedral_counts.assign(in.dihedral_bins, 0);
    std::vector<SlotSums> slot(256);
    std::vector<uint8_t> touched;
    Batch m;
    std::size_t idx[kBatch];
    for (std::size_t blk; (blk = next_block.fetch_add(1)) < n_blocks && !bad_id;) {
      const std::size_t begin = blk * kBlock, end = std::min(n, begin + kBlock);
      uint32_t out_of_range = 0;  // node ids as unsigned: negative ones are large
      for (std::size_t i = 4 * begin; i < 4 * end; ++i)
        out_of_range |= static_cast<uint32_t>(in.tets[i]) >= n_points32;
      if (out_of_range) {
        bad_id = true;
        return;
      }
      for (std::size_t t0 = begin; t0 < end; t0 += kBatch) {
        const int count = static_cast<int>(std::min<std::size_t>(kBatch, end - t0));
        for (int k = 0; k < kBatch; ++k) idx[k] = t0 + k;
        measure_batch<true>(in.points, in.tets, idx, count, m);
        for (int k = 0; k < count; ++k) {
          const std::size_t t = t0 + k;
          const double q = m.q[k], vol = m.volume[k], dm = m.diameter[k];
          const uint8_t s = static_cast<uint8_t>(in.region[t]);
          SlotSums& g = slot[s];
          if (g.count++ == 0) touched.push_back(s);
          g.volume.add(std::fabs(vol));
          g.q.add(q);
          g.diameter.add(dm);
          L.inverted += vol < 0;
          L.zero += vol == 0;
          L.q_min = std::min(L.q_min, q);
          L.d_min = std::min(L.d_min, dm);
          L.d_max = std::max(L.d_max, dm);
          const uint16_t fb = fine_bin(q);
          ++L.fine[fb];
          qbin[t] = fb;
          diam[t] = dm;
          const int qb = q_bins(q);
          if (qb >= 0) ++L.q_counts[qb];
          for (int j = 0; j < 6; ++j) {
            const double c = m.cos_dihedral[j][k];
            L.c_min = std::min(L.c_min, c);
            L.c_max = std::max(L.c_max, c);
            ++L.dihedral_counts[dihedral_bins(c)];
          }
        }
      }
      flush_block(slot.data(), touched, block_sums[blk]);
    }
  });
  if (bad_id) throw InputError("tets: a node id is outside 0.." + std::to_string(in.n_points));
  merge_locals(local, in, q_bins.bins(), st, sc);
  merge_blocks(block_sums, &st.total, st.regions);
}

RankTargets rank_targets(const std::vector<uint64_t>& fine, const std::vector<int64_t>& q_ranks) {
  RankTargets rt;
  std::vector<uint64_t> start(kFineBins + 1, 0);  // start[b]: rank of the first q of bin b
  for (int b = 0; b < kFineBins; ++b) start[b + 1] = start[b] + fine[b];
  std::vector<int16_t>& target_of = rt.target_of;
  target_of.assign(kFineBins, -1);
  std::vector<int>& targets = rt.targets;
  std::vector<std::pair<int, uint64_t>>& rank_at = rt.rank_at;
  rank_at.resize(q_ranks.size());
  for (std::size_t i = 0; i < q_ranks.size(); ++i) {
    const uint64_t r = static_cast<uint64_t>(q_ranks[i]);
    const int b = static_cast<int>(std::upper_bound(start.begin(), start.end(), r) - start.begin()) - 1;
    if (target_of[b] < 0) {
      target_of[b] = static_cast<int16_t>(targets.size());
      targets.push_back(b);
    }
    rank_at[i] = {target_of[b], r - start[b]};
  }
  return rt;
}

// The second pass: D into its histogram (whose edges depend on the minimum and maximum), the q
// of the target bins collected, and the q at each requested rank.
void diameters_and_ranks(const StatsInput& in, int nt, MeshStats& st, TetScratch& sc, const RankTargets& rt) {
  const std::size_t n = in.n_tets;
  const FillVector<uint16_t>& qbin = sc.qbin;
  const FillVector<double>& diam = sc.diam;
  const std::vector<int16_t>& target_of = rt.target_of;
  const std::vector<int>& targets = rt.targets;
  const std::vector<std::pair<int, uint64_t>>& rank_at = rt.rank_at;
  st.diameter_edges = linspace(st.diameter_min,
                               st.diameter_max > st.diameter_min ? st.diameter_max : st.diameter_min + 1.0,
                               in.diameter_bins + 1);
  const EdgeBins d_bins(st.diameter_edges);
  std::vector<std::vector<int64_t>> d_counts(nt, std::vector<int64_t>(in.diameter_bins, 0));
  std::vector<std::vector<std::vector<double>>> collected(nt, std::vector<std::vector<double>>(targets.size()));
  run_tasks(nt, [&](int w) {
    const std::size_t begin = n * w / nt, end = n * (w + 1) / nt;
    auto& dc = d_counts[w];
    auto& col = collected[w];
    Batch m;
    std::size_t idx[kBatch];
    int tk[kBatch];
    int count = 0;
    auto flush = [&] {
      measure_batch<false>(in.points, in.tets, idx, count, m);
      for (int k = 0; k < count; ++k) col[tk[k]].push_back(m.q[k]);
      count = 0;
    };
    for (std::size_t t = begin; t < end; ++t) {
      const int db = d_bins(diam[t]);
      if (db >= 0) ++dc[db];
      const int k = target_of[qbin[t]];
      if (k >= 0) {
        idx[count] = t;
        tk[count] = k;
        if (++count == kBatch) flush();
      }
    }
    if (count) flush();
  });
  FillVector<uint16_t>().swap(sc.qbin);
  FillVector<double>().swap(sc.diam);
  st.diameter_counts.assign(in.diameter_bins, 0);
  for (const auto& dc : d_counts)
    for (int i = 0; i < in.diameter_bins; ++i) st.diameter_counts[i] += dc[i];
  st.q_at_ranks.resize(in.q_ranks.size());
  for (std::size_t k = 0; k < targets.size(); ++k) {
    std::vector<double> values = std::move(collected[0][k]);
    for (int w = 1; w < nt; ++w) values.insert(values.end(), collected[w][k].begin(), collected[w][k].end());
    for (auto& cw : collected) std::vector<double>().swap(cw[k]);
    for (std::size_t i = 0; i < rank_at.size(); ++i) {
      if (rank_at[i].first != static_cast<int>(k)) continue;
      auto nth = values.begin() + static_cast<std::ptrdiff_t>(rank_at[i].second);
      std::nth_element(values.begin(), nth, values.end());
      st.q_at_ranks[i] = *nth;
    }
  }
}

// The faces' areas per patch.
void face_areas(const StatsInput& in, int nt, MeshStats& st) {
  std::atomic<std::size_t> next_block{0};
  std::atomic<bool> bad_id{false};
  const std::size_t n_face_blocks = (in.n_faces + kBlock - 1) / kBlock;
  std::vector<BlockSums> face_sums(n_face_blocks);
  const int nf_threads = std::max<int>(1, std::min<std::size_t>(nt, n_face_blocks));
  run_tasks(nf_threads, [&](int) {
    std::vector<SlotSums> slot(256);
    std::vector<uint8_t> touched;
    for (std::size_t blk; (blk = next_block.fetch_add(1)) < n_face_blocks && !bad_id;) {
      const std::size_t begin = blk * kBlock, end = std::min(in.n_faces, begin + kBlock);
      for (std::size_t f = begin; f < end; ++f) {
        const int32_t* v = in.faces + 3 * f;
        bool ok = true;
        for (int i = 0; i < 3; ++i) ok &= v[i] >= 0 && static_cast<std::size_t>(v[i]) < in.n_points;
        if (!ok) {
          bad_id = true;
          return;
        }
        auto P = [&](int i) {
          const double* p = in.points + 3 * static_cast<std::size_t>(v[i]);
          return Vec3(p[0], p[1], p[2]);
        };
        const Vec3 a = P(0), b = P(1), c = P(2);
        const uint8_t s = static_cast<uint8_t>(in.face_patch[f]);
        SlotSums& g = slot[s];
        if (g.count++ == 0) touched.push_back(s);
        g.volume.add(0.5 * norm(cross(b - a, c - a)));
      }
      flush_block(slot.data(), touched, face_sums[blk]);
    }
  });
  if (bad_id) throw InputError("faces: a node id is outside 0.." + std::to_string(in.n_points));
  merge_blocks(face_sums, nullptr, st.patches);
}

}  // namespace

MeshStats mesh_stats(const StatsInput& in) {
  check_input(in);
  const std::size_t n = in.n_tets;
  MeshStats st;
  st.n_tets = static_cast<int64_t>(n);
  const std::size_t n_blocks = (n + kBlock - 1) / kBlock;
  const int nt = std::max<int>(1, std::min<std::size_t>(thread_count(in.threads), n_blocks));
  TetScratch sc;
  measure_tets(in, nt, st, sc);
  diameters_and_ranks(in, nt, st, sc, rank_targets(sc.fine, in.q_ranks));
  face_areas(in, nt, st);
  return st;
}

}  // namespace bcc

