// Boundary conformity (paper §3.3): pass 1 shifts nodes onto the boundary, pass 2 splits the
// tetrahedra still crossing it (Fig. 7; our table of its cases in docs/design.md §2 item 4).
//
// The boundary of the meshed region is (object surface) ∪ (box faces): the template is clipped
// by the six box planes first (exact analytic crossing points), then by the object's indicator
// (crossing points by Indicator::segment_zero, never a derivative). Each clip runs both passes.
// A mesh of one material that stays clear of the box (every tet with a node on or beyond a box
// plane lies wholly in the other material, by Indicator::classify_box) has no box faces: those
// tets are dropped instead of clipped (info box_clear = 1): the same mesh, except that a node
// shift next to such a tet no longer weighs the quality of its pieces, which the selection drops
// anyway.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "indicator/indicator.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"

namespace bcc {

// Node constraint bits used by conform and smooth: bits 0..5 = the node lies exactly on box face
// f (0 xmin, 1 xmax, 2 ymin, 3 ymax, 4 zmin, 5 zmax, as TemplateMesh.node_box), bit 6 = on the
// object surface (NIO for the indicator).
constexpr uint8_t NODE_BOX_BITS = 0x3F;
constexpr uint8_t NODE_SURFACE = 0x40;

// The final, boundary-conforming mesh of (object ∩ box) for opt.material: points (compacted,
// only used nodes), positively oriented tets, region per tet (0 inside, 1 outside), boundary
// triangles with patch tags, outward for their region (the interface of material both appears
// once, face_region 0). info: counters (nodes_shifted, nodes_forced, tets_split, steiner_points,
// centre_points, crossing_edges). Consumes the template.
TetMesh conform(TemplateMesh&& tmpl, const Indicator& obj, const Box& box, const MeshOptions& opt,
                const Progress& progress);

}  // namespace bcc
