// The refinement's driver: the initial lattice, the levels and their sizing rounds (TooBig,
// paper §3.2.1 and §4), then the green closure.
#include "refine/refine.hpp"

#include <cmath>
#include <stdexcept>

#include "refine/closability.hpp"
#include "refine/refiner.hpp"

namespace bcc {
namespace refinement {

void Refiner::evaluate_new_nodes() {
  const std::size_t N = nkey_.size(), b0 = n_evaluated_;
  if (N == b0) return;
  const auto t0 = Clock::now();
  npos_.resize(3 * N);
  nval_.resize(N);
  // one value() per node on this loop's tasks: the indicators' batched values() run parallel
  // loops of their own, which inside a task of this one would start threads of their own
  dynamic_for(N - b0, threads_, 16384, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t i = b0 + b; i < b0 + e; ++i) {
      const Vec3 p = frame_.point(nkey_[i]);
      npos_[3 * i] = p.x;
      npos_[3 * i + 1] = p.y;
      npos_[3 * i + 2] = p.z;
      nval_[i] = obj_.value(p);
    }
  });
  n_evaluated_ = N;
  t_indicator_ += seconds_since(t0);
}

void Refiner::refine_level(int l) {
  // TooBig judges the tets of diameter a/2^(l-1); the 2:1 rule and closability may red-refine
  // coarser tets into new ones of that diameter, which are judged in a further round.
  for (int round = 0; size_round(l, round); ++round) {
  }
}

bool Refiner::size_round(int l, int round) {
  const int jf = l - 1;
  const double D = diameter(jf);
  evaluate_new_nodes();
  const auto t0 = Clock::now();
  std::vector<uint32_t> F;
  std::size_t n_new = 0;
  for (uint32_t ti = 0; ti < T_.size(); ++ti)
    if (L_[ti] == jf) {
      F.push_back(ti);
      n_new += !sized_[ti];
    }
  if (n_new == 0) return false;
  std::vector<uint8_t> flag = too_big_flags(F, D);
  t_sizing_ += seconds_since(t0);
  report(l, round == 0 ? 0.4 : 0.95);
  const auto t1 = Clock::now();
  ++stamp_;
  std::vector<uint32_t> R;  // the tets to red-refine, in order
  for (std::size_t k = 0; k < F.size(); ++k) {
    if (sized_[F[k]]) continue;
    sized_[F[k]] = 1;
    if (flag[k] & 8) R.push_back(F[k]);
  }
  std::vector<uint8_t>().swap(flag);
  std::vector<uint32_t>().swap(F);
  red_refine(R, l);
  n_toobig_ += double(R.size());
  check_limit();
  report(l, round == 0 ? 0.5 : 0.95);
  // After the first round, a round that refined nothing leaves V and the coarser tets as the last
  // closure loop left them, which had converged: a sweep would find nothing to do.
  if (round == 0 || !R.empty()) closure_loop(l, round == 0 ? 0.5 : 0.95);
  t_rules_ += seconds_since(t1);
  check_limit();
  return true;
}

TemplateMesh Refiner::run() {
  const auto t_start = Clock::now();
  progress_("refine", 0.0);
  std::vector<KeyTet> init = frame_.initial_tets();
  if (max_tets_ > 0 && int64_t(init.size()) > max_tets_)
    throw LimitError("the initial lattice has " + std::to_string(init.size()) + " tets, more than max_tets = " +
                     std::to_string(max_tets_) + "; raise h_max", "max_tets", double(max_tets_));
  {
    int64_t ext[3];
    for (int d = 0; d < 3; ++d) ext[d] = frame_.raw_extent(d);
    grids_.resize(std::size_t(frame_.levels()));
    for (int j = 0; j < frame_.levels(); ++j) grids_[j].init(ext, frame_.levels() - j + 1);
  }
  V_.reserve(init.size() / 2 + 1024);
  T_.reserve(init.size() * 2);
  L_.reserve(init.size() * 2);
  for (const KeyTet& k : init) {
    // positive orientation (swapping v2, v3 keeps the long-edge pairs)
    const auto c0 = frame_.coords(k[0]), c1 = frame_.coords(k[1]), c2 = frame_.coords(k[2]), c3 = frame_.coords(k[3]);
    int64_t e[3][3];
    for (int d = 0; d < 3; ++d) {
      e[0][d] = c1[d] - c0[d];
      e[1][d] = c2[d] - c0[d];
      e[2][d] = c3[d] - c0[d];
    }
    const int64_t det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1]) - e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0]) +
                        e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
    if (det == 0) throw std::logic_error("internal: flat lattice tet");
    if (det > 0)
      T_.push_back({node(k[0]), node(k[1]), node(k[2]), node(k[3])});
    else
      T_.push_back({node(k[0]), node(k[1]), node(k[3]), node(k[2])});
    L_.push_back(0);
    sized_.push_back(0);
    hmask_.push_back(0);
    checked_.push_back(kNever);
  }
  std::vector<KeyTet>().swap(init);
  const double t_lattice = seconds_since(t_start);
  for (int l = 1; l <= frame_.levels(); ++l) refine_level(l);
  TemplateMesh M = output();
  M.timings_s["refine_lattice"] = t_lattice;
  M.timings_s["refine_indicator"] = t_indicator_;
  M.timings_s["refine_sizing"] = t_sizing_;
  M.timings_s["refine_rules"] = t_rules_;
  M.timings_s["refine"] = seconds_since(t_start);
  progress_("refine", 1.0);
  return M;
}

}  // namespace refinement


TemplateMesh build_template(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress) {
  refinement::Refiner r(obj, box, opt, progress);
  return r.run();
}

}  // namespace bcc
