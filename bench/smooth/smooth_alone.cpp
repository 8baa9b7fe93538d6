// Stand-alone run of bcc::smooth on a dump of dump_conformed.py: smoothing time (wall and CPU of
// the process), quality before and after (mean q, min q, min dihedral), inverted tets, and the
// largest |indicator| at interface nodes. For callgrind: --toggle-collect='bcc::smooth(*'.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>
#include <algorithm>
#include "smooth/smooth.hpp"
#include "indicator/voxel_indicator.hpp"
#include "metrics/metrics.hpp"
#include "base/quality.hpp"
using namespace bcc;
template <class T> std::vector<T> rd(const std::string& p, size_t n) {
  std::vector<T> v(n); std::ifstream f(p, std::ios::binary); f.read((char*)v.data(), n * sizeof(T)); return v;
}
int main(int argc, char** argv) {
  std::string d = argv[1];
  int threads = argc > 2 ? atoi(argv[2]) : 0;
  int iters = argc > 3 ? atoi(argv[3]) : 4;
  std::ifstream mf(d + "/meta.txt");
  long nz, ny, nx; double sp[3], org[3], thr; int below; double lo[3], hi[3]; long np, nt, nf;
  mf >> nz >> ny >> nx >> sp[0] >> sp[1] >> sp[2] >> org[0] >> org[1] >> org[2] >> thr >> below
     >> lo[0] >> lo[1] >> lo[2] >> hi[0] >> hi[1] >> hi[2] >> np >> nt >> nf;
  auto vol = rd<uint8_t>(d + "/vol.bin", nz * ny * nx);
  VoxelGrid g; g.data = vol.data(); g.dtype = VoxelDtype::U8;
  g.shape[0] = nz; g.shape[1] = ny; g.shape[2] = nx; g.strides[0] = ny * nx; g.strides[1] = nx; g.strides[2] = 1;
  for (int a = 0; a < 3; ++a) { g.spacing[a] = sp[a]; g.origin[a] = org[a]; }
  VoxelRule r; r.kind = below ? VoxelRuleKind::Below : VoxelRuleKind::Above; r.threshold = thr;
  VoxelIndicator ind(g, r, threads);
  TetMesh m;
  m.points = rd<double>(d + "/points.bin", 3 * np);
  { const auto t = rd<int32_t>(d + "/tets.bin", 4 * nt); m.tets.assign(t.begin(), t.end()); }
  m.faces = rd<int32_t>(d + "/faces.bin", 3 * nf);
  m.face_patch = rd<int8_t>(d + "/face_patch.bin", nf);
  Box box{{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}};
  MeshOptions opt; opt.threads = threads; opt.smooth_iterations = iters;
  if (argc > 4) opt.smooth_exponent = atof(argv[4]);
  auto before = m.points;
  {
    TetMetrics t0m = tet_metrics(m.points.data(), np, m.tets.data(), nt, 36, threads);
    double qs = 0, qmin = 1e9, dmin = 1e9;
    for (long t = 0; t < nt; ++t) { qs += t0m.q[t]; qmin = std::min(qmin, t0m.q[t]); dmin = std::min(dmin, t0m.dihedral_min[t]); }
    printf("before: mean q %.6f min q %.6f min dih %.4f\n", qs / nt, qmin, dmin);
  }
  auto t0 = std::chrono::steady_clock::now();
  clock_t c0 = clock();
  smooth(m, ind, box, opt, Progress());
  double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double cpu = double(clock() - c0) / CLOCKS_PER_SEC;
  TetMetrics tm = tet_metrics(m.points.data(), np, m.tets.data(), nt, 36, threads);
  double qs = 0, qmin = 1e9, dmin = 1e9; long nbad = 0, inv = 0;
  for (long t = 0; t < nt; ++t) { qs += tm.q[t]; qmin = std::min(qmin, tm.q[t]); dmin = std::min(dmin, tm.dihedral_min[t]); nbad += tm.q[t] < 0.2; inv += !(tm.volume[t] > 0); }
  // surface check: interface face nodes indicator value within tolerance (sign change near)
  double maxv = 0;
  for (long f = 0; f < nf; ++f) if (m.face_patch[f] == 0) for (int j = 0; j < 3; ++j) {
    int i = m.faces[3 * f + j]; double v = std::abs(ind.value({m.points[3*i], m.points[3*i+1], m.points[3*i+2]})); maxv = std::max(maxv, v); }
  long movedn = 0; double h = 0;
  for (long i = 0; i < 3 * np; ++i) { if (m.points[i] != before[i]) ++movedn; h = h * 1.0000001 + m.points[i]; }
  printf("smooth wall %.3f cpu %.3f | mean q %.6f min q %.6f min dih %.4f q<0.2 %ld inv %ld | max|ind| at surf %.3g | coords moved %ld hash %.10g\n",
         wall, cpu, qs / nt, qmin, dmin, nbad, inv, maxv, movedn, h);
  for (auto& kv : m.info) printf("  %s=%g", kv.first.c_str(), kv.second);
  for (auto& kv : m.timings_s) printf("  %s=%.3fs", kv.first.c_str(), kv.second);
  printf("\n");
}
