// The smoothing's state and its constants; relax.cpp moves one node, smooth.cpp drives the
// sweeps.
#pragma once
#include <atomic>
#include <cmath>
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "base/mesh.hpp"
#include "indicator/indicator.hpp"
#include "parallel/incidence.hpp"
#include "smooth/star.hpp"

namespace bcc {
namespace smoothing {

// A tet with q at least this is an unsplit BCC tet (q = 0.9 exactly up to rounding).
constexpr double BCC_Q = 0.9 - 1e-9;

// After the sweeps, nodes whose worst tet is below this q get rescue sweeps (min q must rise).
// Sixteen sweeps: the slivers at box faces and edges need several rounds of their neighbours'
// moves (a sphere cut by a rotated lattice's box: min dihedral 1.5 degrees after 4 sweeps, 6.5
// after 16, the same after 40); the sweeps visit only the nodes of tets below RESCUE_Q.
constexpr double RESCUE_Q = 0.2;
constexpr int RESCUE_SWEEPS = 16;

// Moves shorter than this fraction of the node's shortest edge count as converged: they do not
// wake the neighbours, and the node itself sleeps until a neighbour moves further.
constexpr double IDLE_MOVE = 0.1;

// Largest trial step, as a fraction of the node's shortest edge; halvings of the line search.
constexpr double MAX_STEP = 0.3;
constexpr int LINE_STEPS = 10;
// Outside the rescue sweeps the line search stops below this fraction of the shortest edge: the
// moves it would still find are too short to matter (about 1 % of the accepted moves).
constexpr double MIN_STEP = MAX_STEP / 64;
// After a node's first visit, the ordinary sweeps skip it while the worst q of its star at its
// last visit was at least this: on Berea and blob volumes such nodes give about a twentieth of
// the gain in the sum of q of the later sweeps for a tenth of their trials (a lower bound, 0.5,
// costs a little of the minimum q the rescue sweeps reach).
constexpr double QUIET_Q = 0.6;
// Surface nodes: trials along a projected chord that does not descend, before giving up.
constexpr int CHORD_TRIALS = 2;

// The step direction keeps at least this cosine with the gradients of the sum of q and of the
// minimum q (steepest descent of P turned into their half-spaces when it leaves them), so that
// the line search finds moves that also keep the sum and the minimum.
constexpr double TURN_MARGIN = 0.3;

// even permutations bringing local vertex j to the front
constexpr int EVEN[4][4] = {{0, 1, 2, 3}, {1, 0, 3, 2}, {2, 3, 0, 1}, {3, 2, 1, 0}};

// Per-thread scratch of relax(): no allocation per node.
struct Scratch {
  Star star;
};

struct Smoother {
  TetMesh& m;
  const Indicator& obj;
  double expo;
  std::vector<uint8_t> cons;          // constraint bits per node (conform.hpp)
  std::vector<int32_t> act;           // active nodes
  Incidence node_tets;                // per active node: its tets
  Incidence node_faces;               // per active node: its interface faces
  // per node: time stamp of the last move of a node of one of its tets (0 never), written by the
  // moving node (the nodes of one colour that write one entry all write the same stamp)
  std::vector<std::atomic<int32_t>> woken_at;
  std::vector<int32_t> idle_at;       // per active node: time stamp of its last refused relax
  std::vector<int32_t> rescue_idle_at;  // the same in the rescue sweeps (which accept otherwise)
  std::vector<double> step0;          // per active node: length of the next first trial step
  std::vector<float> qlast;           // per active node: worst q of its star at its last visit
  // The box: no node leaves it. A node on the interface near a box face may have no tet face on
  // that face to stop it (its star is open on the interface side), so the trials are held to it.
  Box box{};

  bool in_box(const Vec3& y) const {
    return y.x >= box.lo.x && y.x <= box.hi.x && y.y >= box.lo.y && y.y <= box.hi.y &&
           y.z >= box.lo.z && y.z <= box.hi.z;
  }

  Vec3 p(int32_t i) const { return {m.points[3 * i], m.points[3 * i + 1], m.points[3 * i + 2]}; }

  double inv_pow(double q) const { return expo == 3.0 ? 1.0 / (q * q * q) : std::pow(q, -expo); }

  // inv_pow of each q of the star into f[FQ] (a loop that vectorises for the default exponent)
  void star_inv_pow(Star& S) const {
    const double* __restrict q = S.f[Star::Q];
    double* __restrict fq = S.f[Star::FQ];
    if (expo == 3.0) {
  NO_ALIAS_LOOP
      for (std::size_t i = 0; i < S.n; ++i) fq[i] = 1.0 / (q[i] * q[i] * q[i]);
    } else {
      for (std::size_t i = 0; i < S.n; ++i) fq[i] = std::pow(q[i], -expo);
    }
  }

  // Local objective at x over the gathered tets with gradients: F = sum q^-m, its gradient gF,
  // the sum of q and its gradient gS, the minimum q and the gradient gM of that tet's q. false
  // if a tet degenerates or inverts.
  bool eval_grad(Star& S, const Vec3& x, double& F, Vec3& gF, double& qsum, Vec3& gS, double& qmin, Vec3& gM) const;

  // A trial position y: false if a tet's q falls below q_floor (or to it when strict) or
  // degenerates, or the objective reaches F_ceiling.
  bool eval_trial(Star& S, const Vec3& y, double q_floor, bool strict, double F_ceiling, double& F, double& qmin,
                  double& qsum) const;

  Vec3 normal(int32_t a) const;

  // The indicator's zero on the segment x - s n, x + s n (false without a sign change), by
  // Indicator::segment_zero.
  bool project(const Vec3& x, const Vec3& n, double s, Vec3& out) const;

  // one node, at time stamp `now`: up to `steps` steps along the constrained descent direction
  // with backtracking; returns the number of accepted moves
  int relax(int32_t a, int steps, int32_t now, bool rescue, Scratch& sc);
  void gather_star(int32_t a, int32_t node, Star& S) const;
  bool surface_frame(int32_t a, int plane_axis, Vec3& n, Vec3& t, int& mode) const;
  void wake_or_sleep(int32_t a, int moves, const Vec3& d0, double L2, int32_t now, bool rescue);

  // The unit descent direction: -gF, turned into the half-spaces dot(d, gS) >= 0 (when keep_sum)
  // and dot(d, gM) >= 0 if it leaves them (gradients already projected into the allowed
  // subspace). false when no direction descends and keeps both to first order.
  template <class Proj>
  static bool direction(const Vec3& gF, const Vec3& gS, const Vec3& gM, bool keep_sum, Proj&& P, Vec3& d);
};


// Greedy colouring of the active nodes of s: no two of one colour share a tet (the colours also
// stored per node, so that a neighbour's colour is one look-up). colour: per active node;
// returns the number of colours.
int colour_nodes(const Smoother& s, std::size_t n_nodes, std::vector<int32_t>& colour);
}  // namespace smoothing
}  // namespace bcc
