// The boundary triangles of a conforming mesh.
#pragma once
#include <cstdint>
#include <vector>

#include "conform/work.hpp"

namespace bcc {
namespace conformity {

// Boundary triangles of each region (patch by the box face all three nodes lie on, else
// interface), outward for their region; the interface between two regions appears once.
// With `scope`, only the faces of those tets: exact for every face whose two tets are in it.
void extract_faces(const Work& w, TetMesh& out, int threads, const std::vector<int32_t>* scope = nullptr);

}  // namespace conformity
}  // namespace bcc
