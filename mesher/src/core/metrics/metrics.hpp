// Per-tetrahedron measures for the statistics (docs/design.md §2, paper Table III, Fig. 12-13):
// q = 9 (r/R)^2 (quality.hpp), signed volume, smallest and largest dihedral angle, and the
// element diameter D = longest edge. The same definitions as tests/tools/meshcheck.py.
#pragma once
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace bcc {

constexpr double kRadToDeg = 57.29577951308232;  // degrees per radian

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

// The statistics JSON in one call, without per-tet arrays (docs/design.md §4, mesher/stats.py). One
// parallel pass over the tets measures q, signed volume, dihedral angles and D of each tet with
// the formulas of tet_metrics (the same values, bit for bit) and accumulates: sums per region,
// minima and maxima, the histograms, and a fine histogram of q that locates the requested order
// statistics (median, quantiles); a second, light pass bins D (whose bin edges depend on the
// minimum and maximum) and collects the q values of the few fine bins that hold the requested
// ranks. One pass over the faces sums the areas per patch. Scratch: 10 bytes per tet.
// Deterministic: integer counts are merged per thread, floating sums are made per block of
// tets in a fixed order (compensated), so the results do not depend on the thread count.
struct StatsInput {
  const double* points = nullptr;   // n_points by 3
  std::size_t n_points = 0;
  const int32_t* tets = nullptr;    // n_tets by 4 node ids (0-based)
  std::size_t n_tets = 0;
  const int8_t* region = nullptr;   // n_tets region ids
  const int32_t* faces = nullptr;   // n_faces by 3 node ids
  std::size_t n_faces = 0;
  const int8_t* face_patch = nullptr;  // n_faces patch ids
  std::vector<double> q_edges;      // histogram of q over these ascending edges
  int dihedral_bins = 36;           // equal bins over [0, 180] degrees (all six angles of a tet)
  int diameter_bins = 20;           // equal bins over [min D, max D] (numpy.linspace edges)
  std::vector<int64_t> q_ranks;     // 0-based ranks into the sorted q whose values are wanted
  int threads = 0;
};

// Sums of one region id (tets) or patch id (faces).
struct GroupSums {
  int64_t count = 0;
  double volume = 0;    // tets: sum of |volume|; faces: sum of areas
  double q = 0;         // tets: sum of q
  double diameter = 0;  // tets: sum of D
};

// Histograms count as numpy.histogram does: bin i holds edges[i] <= x < edges[i+1], the last
// bin also x == edges.back(); values outside the edges are not counted.
struct MeshStats {
  int64_t n_tets = 0;
  GroupSums total;                       // all tets
  std::vector<std::pair<int, GroupSums>> regions;  // by region id, ascending, present ids only
  std::vector<std::pair<int, GroupSums>> patches;  // by patch id, ascending, present ids only
  double q_min = 0, diameter_min = 0, diameter_max = 0, dihedral_min = 0, dihedral_max = 0;
  int64_t inverted = 0, zero_volume = 0;  // signed volume < 0, == 0
  std::vector<int64_t> q_counts, dihedral_counts, diameter_counts;
  std::vector<double> diameter_edges;    // numpy.linspace(min D, max D or min D + 1, bins + 1)
  std::vector<double> q_at_ranks;        // the q value at each of q_ranks
};

MeshStats mesh_stats(const StatsInput& in);

// Only q per tet (the writers' cell data), without the other measures' memory.
std::vector<double> tet_qualities(const double* points, std::size_t n_points, const int32_t* tets,
                                  std::size_t n_tets, int threads);

}  // namespace bcc
