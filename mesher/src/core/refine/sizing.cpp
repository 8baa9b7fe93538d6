#include "refine/sizing.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace bcc {

int Sizing::levels(double a) const {
  int n = 0;
  while (a / double(int64_t(1) << n) > finest() * (1 + kTol)) ++n;
  return n;
}

Sizing resolve_sizing(const MeshOptions& opt, const Indicator& obj, const Box& box) {
  auto bad = [](const char* name, double v, const char* need) {
    throw InputError(std::string(name) + " = " + std::to_string(v) + ": " + need);
  };
  Sizing s;
  const Vec3 L = box.extent();
  if (!(L.x > 0 && L.y > 0 && L.z > 0)) throw InputError("the domain box is empty (box_hi must exceed box_lo)");
  // The defaults of h_max and h_min are the mesher's (mesher/sizing.py), which the service's
  // estimate shares without the core: the core takes them resolved.
  if (opt.h_max == 0) throw InputError("h_max is not set (mesher.sizing derives it from the input)");
  if (opt.h_max < 0 || !std::isfinite(opt.h_max)) bad("h_max", opt.h_max, "must be positive");
  s.h_max = opt.h_max;
  if (opt.h_min == 0) throw InputError("h_min is not set (mesher.sizing derives it from the input)");
  if (opt.h_min < 0 || !std::isfinite(opt.h_min)) bad("h_min", opt.h_min, "must be positive");
  s.h_min = opt.h_min;
  if (s.h_min > s.h_max * (1 + Sizing::kTol)) bad("h_min", s.h_min, "must not exceed h_max");
  if (opt.h_surface < 0 || !std::isfinite(opt.h_surface)) bad("h_surface", opt.h_surface, "must be positive");
  s.h_surface = std::max(opt.h_surface, s.h_min);  // no surface tet below h_min (0: unset, h_min)
  if (opt.grading < 0 || !std::isfinite(opt.grading)) bad("grading", opt.grading, "must be >= 0");
  s.grading = opt.grading;
  if (opt.roughness < 0 || !std::isfinite(opt.roughness)) bad("roughness", opt.roughness, "must be >= 0 (0 = off)");
  s.roughness = opt.roughness;
  if (opt.roughness_voxel < 0 || !std::isfinite(opt.roughness_voxel))
    bad("roughness_voxel", opt.roughness_voxel, "must be positive");
  if (opt.roughness > 0 && opt.roughness_voxel == 0)
    throw InputError("roughness_voxel is not set (mesher.sizing derives it from the input)");
  s.roughness_voxel = opt.roughness_voxel;
  return s;
}

void edge_path_distance(const std::array<uint32_t, 4>* tets, const std::vector<uint32_t>& ids,
                        double long_len, double short_len, double reach, std::vector<float>& dist) {
  const float lo = float(long_len), sh = float(short_len);
  const float cut = std::isfinite(reach) ? float(reach) : std::numeric_limits<float>::infinity();
  // Gauss-Seidel sweeps, alternating direction: the tets are in a space-filling order (children
  // follow their parents), so forward and backward sweeps carry the front far each time.
  auto relax = [&](uint32_t ti) {
    const auto& t = tets[ti];
    float d[4] = {dist[t[0]], dist[t[1]], dist[t[2]], dist[t[3]]};
    const float m = std::min(std::min(d[0], d[1]), std::min(d[2], d[3]));
    if (!(m < cut)) return false;
    bool changed = false;
    for (int i = 0; i < 4; ++i) {
      float best = d[i];
      for (int j = 0; j < 4; ++j) {
        if (j == i) continue;
        const bool is_long = (i < 2) == (j < 2);  // (0,1) and (2,3)
        const float c = d[j] + (is_long ? lo : sh);
        if (c < best) best = c;
      }
      if (best < d[i]) {
        d[i] = best;
        dist[t[i]] = best;
        changed = true;
      }
    }
    return changed;
  };
  for (int sweep = 0; sweep < 200; ++sweep) {
    bool changed = false;
    if (sweep % 2 == 0) {
      for (std::size_t k = 0; k < ids.size(); ++k) changed |= relax(ids[k]);
    } else {
      for (std::size_t k = ids.size(); k-- > 0;) changed |= relax(ids[k]);
    }
    if (!changed) break;
  }
}

}  // namespace bcc
