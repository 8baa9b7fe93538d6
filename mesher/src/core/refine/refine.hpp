// Red-green refinement of the initial BCC mesh (paper §3.2, Fig. 5) into the template mesh.
//
// Per level l = 1..n: red-refine every tet of the current finest diameter a/2^(l-1) for which
// TooBig holds (sizing.hpp); then, until nothing changes, red-refine tets with a quarter point in
// V (2:1 rule) and establish green closability with the repertoire {(a) one edge midpoint,
// (d) the three midpoints of one face}: two midpoints on one face get the third added to V, any
// other pattern makes the tet red. Each sweep of these rules judges its tets on all threads
// against V as the sweep found it, then applies the decisions in order; the rules are monotone,
// so the sweeps end at the one smallest closed V whatever the order. Finally green closure: each
// tet with midpoints in V is split by (a) into 2 or by (d) into 4. Connectivity is inferred only
// from which half points and quarter points of a tet are in the node set V (a flat hash set of
// 64-bit keys); there is no adjacency.
#pragma once
#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"

namespace bcc {

TemplateMesh build_template(const Indicator& obj, const Box& box, const MeshOptions& opt, const Progress& progress);

}  // namespace bcc
