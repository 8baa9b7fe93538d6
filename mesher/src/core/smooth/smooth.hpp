// Optimization-based smoothing, paper §3.4: minimise P = sum over tets of 1/q^m (Eq. 2) node by
// node, without changing the connectivity.
//
// Constraints: nodes on the object surface stay on it (re-projected by bisection of the indicator
// along the local normal of the incident interface triangles), nodes on one box face stay on that
// plane, on two faces on their box edge, corners and nodes on surface ∩ box face are fixed. A move
// that degenerates or inverts an incident tet, or lowers the minimum q of the incident tets, is
// refused, so the minimum q of the mesh never decreases. Nodes whose incident tets are all
// unsplit BCC tets (q = 0.9) are never moved. Independent nodes (a colouring: no two nodes of one
// colour share a tet) move in parallel.
#pragma once
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"

namespace bcc {

// Smooths mesh.points in place for opt.smooth_iterations sweeps with exponent opt.smooth_exponent.
// Boundary constraints come from the mesh itself: box faces by exact coordinates of box, the
// surface by the interface triangles (face_patch 0). Adds counters to mesh.info
// (smooth_nodes, smooth_moves, smooth_colours) and mesh.timings_s["smooth"].
// Nodes with fixed[i] != 0 (when given) never move (the junctions of a labelled mesh).
void smooth(TetMesh& mesh, const Indicator& obj, const Box& box, const MeshOptions& opt,
            const Progress& progress, const std::vector<uint8_t>* fixed = nullptr);

}  // namespace bcc
