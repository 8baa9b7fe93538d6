// The pinch repair: boundary edges in more than two boundary triangles, found and split.
#pragma once
#include <cstdint>
#include <vector>

#include "base/options.hpp"
#include "conform/work.hpp"

namespace bcc {
namespace conformity {

// Region boundary edges in more than two boundary triangles: the surface pinches along a tet edge
// whose two ends are on it (a saddle of the indicator between lattice nodes), so the tets around
// the edge alternate between the regions. The edge is split at its midpoint, a pinned IN or OUT
// node by the indicator there, and the clip by the object runs again on what now crosses.
// With `zone`, only the edges with an end in it, from the faces of the tets touching it: all faces
// through such an edge are found there, with both their tets. With both_ends, only the edges with
// both ends in it, from the tets with two nodes in it (which hold every face through such an
// edge), a smaller set.
std::vector<uint64_t> pinched_edges(const Work& w, int threads, const std::vector<uint8_t>* zone = nullptr,
                                    bool both_ends = false);

// Splits every tet around each edge of `edges` (skipping edges whose tets another edge of this
// round already splits) at the edge midpoint; returns the number of edges split. `changed`
// receives the tets rewritten or added.
std::size_t split_edges_at_midpoints(Work& w, const std::vector<uint64_t>& edges, const Indicator& obj,
                                     int threads, std::vector<int32_t>& changed);


// The rounds of the pinch repair after the first object clip (whose `pieces` last tets are its
// pieces): each splits the pinched edges found, and clips by the object again where that can
// change anything, until no pinch is left or the rounds run out (cnt.pinches_left).
void repair_pinches(Work& w, Counters& cnt, const Indicator& obj, const MeshOptions& opt, int threads,
                    std::size_t pieces);
}  // namespace conformity
}  // namespace bcc
