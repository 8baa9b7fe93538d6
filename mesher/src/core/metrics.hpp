// Per-tetrahedron measures for the statistics (DESIGN §2, paper Table III, Fig. 12-13):
// q = 9 (r/R)^2 (quality.hpp), signed volume, smallest and largest dihedral angle, and the
// element diameter D = longest edge. The same definitions as ../shared/tools/meshcheck.py.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace bcc {

struct TetMetrics {
  std::vector<double> q;             // #tets, 0 for inverted or degenerate tets
  std::vector<double> volume;        // #tets, signed (> 0 for positively oriented tets)
  std::vector<double> dihedral_min;  // #tets, degrees
  std::vector<double> dihedral_max;  // #tets, degrees
  std::vector<double> diameter;      // #tets, longest edge, physical units
  std::vector<int64_t> dihedral_counts;  // histogram of all six dihedral angles of every tet,
                                         // dihedral_bins equal bins over [0, 180] degrees
};

// points: n_points by 3 (x, y, z); tets: n_tets by 4 node ids (0-based). Node ids are checked
// (InputError when out of range). Runs on thread_count(threads) threads.
TetMetrics tet_metrics(const double* points, std::size_t n_points, const int32_t* tets,
                       std::size_t n_tets, int dihedral_bins, int threads);

// Only q per tet (the writers' cell data), without the other measures' memory.
std::vector<double> tet_qualities(const double* points, std::size_t n_points, const int32_t* tets,
                                  std::size_t n_tets, int threads);

}  // namespace bcc
