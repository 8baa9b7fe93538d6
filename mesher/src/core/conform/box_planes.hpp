// The box as part of the boundary: its six planes clipped exactly, or the box margin dropped
// where the kept material stays clear of it.
#pragma once
#include <cstdint>

#include "base/common.hpp"
#include "base/options.hpp"
#include "conform/work.hpp"
#include "indicator/indicator.hpp"

namespace bcc {
namespace conformity {

// A mesh of one material (keep 0 inside, 1 outside) whose material stays clear of the box
// boundary: every tet with a node on, near or beyond a box plane lies wholly in the other material
// (the indicator's classify_box over its bounding box), so the plane clips would only cut pieces
// that the material selection drops, and no node of the kept tets lies on the box. Then those
// tets are dropped now (true); else nothing changes (false) and the planes clip as usual. (The
// object clip then no longer weighs the quality of those pieces when it shifts a node they share
// with a crossing tet; on the spheres, tori and their complements measured, the meshes were the
// same bit for bit.)
bool drop_box_margin(Work& w, const Indicator& obj, const Box& box, int8_t keep, int threads);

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
                     const Progress& progress);

}  // namespace conformity
}  // namespace bcc
