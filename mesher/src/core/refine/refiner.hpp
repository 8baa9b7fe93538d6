// The red-green refinement's state (refine.hpp): the node set V, the red tets and their
// bookkeeping. Its steps live in their own files: refiner.cpp (the driver and the sizing rounds),
// red.cpp (red refinement), two_to_one.cpp (the 2:1 rule and green closability), green.cpp
// (the green closure and the output).
#pragma once
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "base/common.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"
#include "indicator/indicator.hpp"
#include "lattice/lattice.hpp"
#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"
#include "refine/hashset.hpp"
#include "refine/sizing.hpp"
#include "refine/stamp_grid.hpp"

namespace bcc {
namespace refinement {

using Tet = std::array<uint32_t, 4>;
using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

class Refiner {
 public:
  Refiner(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress)
      : obj_(obj),
        progress_(progress),
        sz_(resolve_sizing(opt, obj, box)),
        frame_(box, sz_.h_max, sz_.levels(sz_.h_max), opt.orientation),
        threads_(thread_count(opt.threads)),
        max_tets_(opt.max_tets) {}

  TemplateMesh run();

 private:
  // The node of a key, added to V when new (without touching the stamp grids: touch_new does).
  uint32_t insert_node(uint64_t key) {
    const auto r = V_.insert(key, uint32_t(nkey_.size()));
    if (r.second) {
      if (nkey_.size() >= std::size_t(std::numeric_limits<int32_t>::max()))
        throw LimitError("the template mesh exceeds 2^31 nodes", "max_nodes", double(int64_t(1) << 31));
      nkey_.push_back(key);
    }
    return r.first;
  }
  uint32_t node(uint64_t key) {
    const std::size_t n = nkey_.size();
    const uint32_t i = insert_node(key);
    if (nkey_.size() > n) {
      const auto raw = morton::decode(key);
      for (auto& g : grids_) g.touch(raw, stamp_ + 1);
    }
    return i;
  }
  // Stamps the cells of the nodes from index `first` on as changed now (stamp_ + 1), one task per
  // grid.
  void touch_new(std::size_t first) {
    const std::size_t n = nkey_.size();
    if (n == first) return;
    dynamic_for(grids_.size(), threads_, 1, [&](std::size_t g0, std::size_t g1, int) {
      for (std::size_t g = g0; g < g1; ++g)
        for (std::size_t i = first; i < n; ++i) grids_[g].touch(morton::decode(nkey_[i]), stamp_ + 1);
    });
  }
  double diameter(int level) const { return frame_.a() / double(int64_t(1) << level); }
  void evaluate_new_nodes();
  void red(uint32_t ti, const uint64_t m[6]);
  void write_red(uint32_t ti, const uint32_t m[6], std::size_t at);
  // The tet arrays at n entries (new ones uninitialised: write_red fills them).
  void resize_tets(std::size_t n) {
    T_.resize(n);
    L_.resize(n);
    sized_.resize(n);
    hmask_.resize(n);
    checked_.resize(n);
  }
  uint8_t half_mask(const Tet& t, uint64_t m[6]) const;
  bool has_quarter_point(const Tet& t, uint8_t h, const uint64_t m[6]) const;
  uint8_t judge(uint32_t ti, int l);
  void apply(uint32_t ti, uint8_t action);
  void refine_level(int l);
  bool size_round(int l, int round);
  // TooBig of the tets F of diameter D (too_big.cpp): bit 8 set for those to red-refine
  std::vector<uint8_t> too_big_flags(const std::vector<uint32_t>& F, double D);
  void classify_for_size(const std::vector<uint32_t>& F, std::vector<uint8_t>& flag) const;
  void mark_near_surface(const std::vector<uint32_t>& F, double D, double reach, std::vector<uint8_t>& flag);
  void mark_rough(const std::vector<uint32_t>& F, double D, std::vector<uint8_t>& flag);
  void mark_thin(const std::vector<uint32_t>& F, double D, std::vector<uint8_t>& flag);
  void red_refine(const std::vector<uint32_t>& R, int l);
  void closure_loop(int l, double f0);
  // tets per block of a closure sweep (blocks of 1 024: the sphere's 13 602 candidates at its
  // finest level make 14 blocks, which two threads share about evenly, where blocks of 4 096
  // split them 8 192 to 5 410)
  static constexpr std::size_t kBlock = 1024;
  void judge_sweep(std::vector<uint64_t>& C, int l, std::vector<std::vector<uint64_t>>& acts);
  bool apply_sweep(std::vector<uint64_t>& C, int l, const std::vector<std::vector<uint64_t>>& acts);
  void check_limit() const {
    if (max_tets_ > 0 && int64_t(T_.size()) > max_tets_)
      throw LimitError("the template mesh has " + std::to_string(T_.size()) + " tets, more than max_tets = " +
                       std::to_string(max_tets_) + "; raise h_min or h_surface, or max_tets",
                       "max_tets", double(max_tets_));
  }
  void report(int l, double f) const {
    const int n = std::max(1, frame_.levels());
    progress_("refine", std::min(1.0, (double(l - 1) + f) / double(n + 1)));
  }
  // The green closure's plan: per block of tets, where its output tets and its midpoints start.
  struct GreenPlan {
    static constexpr std::size_t kBlock = 1 << 16;  // tets per block
    std::size_t blocks = 0;
    std::vector<std::size_t> out_at, mid_at;  // blocks + 1 prefix sums
    double n_green_a = 0, n_green_d = 0;      // tets split by (a), by (d)
  };
  uint8_t green_pattern(std::size_t ti) const;
  GreenPlan green_plan() const;
  std::vector<uint32_t> green_midpoints(const GreenPlan& g) const;
  void write_green(const GreenPlan& g, const std::vector<uint32_t>& green_mid, TemplateMesh& M) const;
  TemplateMesh output();

  const Indicator& obj_;
  const Progress& progress_;
  Sizing sz_;
  LatticeFrame frame_;
  int threads_;
  int64_t max_tets_;

  KeyIndexMap V_;                // node key -> node index
  std::vector<uint64_t> nkey_;   // node index -> key
  std::vector<double> npos_;     // 3 per evaluated node, physical
  std::vector<double> nval_;     // indicator per evaluated node
  std::size_t n_evaluated_ = 0;
  // (FillVector: the red refinements write every new entry, on all threads)
  FillVector<Tet> T_;            // red tets (node indices), long edges (0,1) and (2,3)
  FillVector<int8_t> L_;         // their levels
  FillVector<uint8_t> sized_;    // 1 once TooBig has judged the tet (at its level)
  FillVector<uint8_t> hmask_;    // half points in V at the tet's last 2:1 / closability check
  FillVector<uint32_t> checked_;  // stamp of that check (kNever: not yet)
  std::vector<StampGrid> grids_;   // per tet level below n
  uint32_t stamp_ = 1;             // nodes added now get stamp_ + 1; checks now get stamp_
  static constexpr uint32_t kNever = 0;
  std::vector<float> dist_;
  double t_indicator_ = 0, t_sizing_ = 0, t_rules_ = 0;
  double n_toobig_ = 0, n_rule_red_ = 0, n_extended_ = 0, n_sweeps_ = 0, n_sigma_ = 0;
  double n_thin_tested_ = 0, n_thin_ = 0;
};

}  // namespace refinement
}  // namespace bcc
