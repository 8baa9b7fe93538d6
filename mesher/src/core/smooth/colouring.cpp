// The greedy colouring of the active nodes (paper §3.4: independent nodes move in parallel).
#include "smooth/smoother.hpp"

#include <algorithm>

namespace bcc {
namespace smoothing {

int colour_nodes(const Smoother& s, std::size_t n_nodes, std::vector<int32_t>& colour) {
  const TetMesh& mesh = s.m;
  const std::size_t na = s.act.size();
  colour.assign(na, -1);
  std::vector<int32_t> node_colour(n_nodes, -1);
  int ncol = 0;
  // colours of the neighbours: a bit mask for the first 64, a list beyond (rare)
  std::vector<uint8_t> used;
  for (std::size_t a = 0; a < na; ++a) {
    // (memory bound: the tets of the node after next, and the vertices of the next one's, are
    // read ahead)
    if (a + 2 < na)
      for (int64_t k = s.node_tets.off[a + 2]; k < s.node_tets.off[a + 3]; ++k) __builtin_prefetch(&mesh.tets[4 * std::size_t(s.node_tets.items[k])]);
    if (a + 1 < na)
      for (int64_t k = s.node_tets.off[a + 1]; k < s.node_tets.off[a + 2]; ++k) {
        const int32_t* v = &mesh.tets[4 * std::size_t(s.node_tets.items[k])];
        for (int j = 0; j < 4; ++j) __builtin_prefetch(&node_colour[v[j]]);
      }
    uint64_t mask = 0;
    bool many = false;
    for (int64_t k = s.node_tets.off[a]; k < s.node_tets.off[a + 1]; ++k) {
      const int32_t* v = &mesh.tets[4 * std::size_t(s.node_tets.items[k])];
      for (int j = 0; j < 4; ++j) {
        const int32_t cb = node_colour[v[j]];
        if (cb < 0) continue;
        if (cb < 64) mask |= uint64_t(1) << cb;
        else many = true;
      }
    }
    int c = 0;
    if (~mask) {
      c = __builtin_ctzll(~mask);
    } else {
      used.assign(ncol + 1, 0);
      if (many)
        for (int64_t k = s.node_tets.off[a]; k < s.node_tets.off[a + 1]; ++k) {
          const int32_t* v = &mesh.tets[4 * std::size_t(s.node_tets.items[k])];
          for (int j = 0; j < 4; ++j)
            if (node_colour[v[j]] >= 64) used[node_colour[v[j]]] = 1;
        }
      c = 64;
      while (used[c]) ++c;
    }
    colour[a] = c;
    node_colour[s.act[a]] = c;
    ncol = std::max(ncol, c + 1);
  }
  return ncol;
}

}  // namespace smoothing
}  // namespace bcc
