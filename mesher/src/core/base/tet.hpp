// The numbering of a tetrahedron's edges that every part of the core uses.
#pragma once

namespace bcc {

// The six edges by their local vertex pairs; edge e is also bit e of a refinement's midpoint
// pattern (refine/closability.hpp), so the order is part of the lattice's rules.
constexpr int kTetEdges[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};

}  // namespace bcc
