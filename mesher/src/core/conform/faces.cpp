#include "conform/faces.hpp"

#include <algorithm>

#include "parallel/by_node.hpp"
#include "parallel/gather.hpp"
#include "parallel/parallel.hpp"

namespace bcc {
namespace conformity {

void extract_faces(const Work& w, TetMesh& out, int threads, const std::vector<int32_t>* scope) {
  static const int F[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward faces
  struct Face { int32_t k[3]; int32_t tet; int8_t local; };
  const std::size_t m = scope ? scope->size() : w.nt();
  // candidate faces (all three nodes constrained), gathered in tet order
  auto found = gather_lists<Face>(m, threads, [&](std::size_t b, std::size_t e, std::vector<Face>& local) {
    for (std::size_t i = b; i < e; ++i) {
      const std::size_t t = scope ? std::size_t((*scope)[i]) : i;
      const int32_t* v = &w.T[4 * t];
      const int nf = (w.flag[v[0]] != 0) + (w.flag[v[1]] != 0) + (w.flag[v[2]] != 0) + (w.flag[v[3]] != 0);
      if (nf < 3) continue;
      for (int f = 0; f < 4; ++f) {
        const int32_t a = v[F[f][0]], b = v[F[f][1]], c = v[F[f][2]];
        if (!w.flag[a] || !w.flag[b] || !w.flag[c]) continue;
        Face fc{{a, b, c}, int32_t(t), int8_t(f)};
        std::sort(fc.k, fc.k + 3);
        local.push_back(fc);
      }
    }
  });
  // by the smallest node id (stable: tet order kept), then each node's faces by (k1, k2, tet): the
  // order of one comparison sort on (k0, k1, k2, tet); a face's copies are then adjacent
  struct Part {
    std::vector<int32_t> faces;
    std::vector<int8_t> patch, region;
    double nonmanifold = 0;
  };
  std::vector<Part> parts(std::size_t(thread_count(threads)));
  const std::size_t nr = by_node(std::move(found), w.nn(), threads, [](const Face& fc) { return fc.k[0]; },
                                 [&](std::size_t r, std::size_t lo, std::size_t hi, Face* faces, const std::vector<int64_t>& end) {
    Part& out = parts[r];
    auto push = [&](const Face& fc, int8_t patch, int8_t region) {
      const int32_t* v = &w.T[4 * fc.tet];
      for (int j = 0; j < 3; ++j) out.faces.push_back(v[F[fc.local][j]]);
      out.patch.push_back(patch);
      out.region.push_back(region);
    };
    for (std::size_t node = lo, b = 0; node < hi; ++node) {
      const std::size_t e = std::size_t(end[node - lo]);
      if (e - b > 1)
        std::sort(faces + b, faces + e, [](const Face& x, const Face& y) {
          if (x.k[1] != y.k[1]) return x.k[1] < y.k[1];
          if (x.k[2] != y.k[2]) return x.k[2] < y.k[2];
          return x.tet < y.tet;
        });
      for (std::size_t i = b; i < e;) {
        std::size_t j = i + 1;
        while (j < e && std::equal(faces[j].k, faces[j].k + 3, faces[i].k)) ++j;
        if (j - i == 1) {
          const Face& fc = faces[i];
          const uint8_t common = w.flag[fc.k[0]] & w.flag[fc.k[1]] & w.flag[fc.k[2]] & NODE_BOX_BITS;
          int8_t patch = PATCH_INTERFACE;
          if (common) {
            int bit = 0;
            while (!(common & (1u << bit))) ++bit;
            patch = int8_t(PATCH_XMIN + bit);
          }
          push(fc, patch, int8_t(w.R[fc.tet]));
        } else if (j - i == 2) {
          const RegionCode r0 = w.R[faces[i].tet], r1 = w.R[faces[i + 1].tet];
          if (r0 != r1) push(r0 == 0 ? faces[i] : faces[i + 1], PATCH_INTERFACE, 0);
        } else {
          out.nonmanifold += 1;
        }
        i = j;
      }
      b = e;
    }
  });
  double nonmanifold = 0;
  std::size_t total = 0;
  for (std::size_t r = 0; r < nr; ++r) total += parts[r].patch.size();
  out.faces.reserve(out.faces.size() + 3 * total);
  out.face_patch.reserve(out.face_patch.size() + total);
  out.face_region.reserve(out.face_region.size() + total);
  for (std::size_t r = 0; r < nr; ++r) {
    Part& p = parts[r];
    out.faces.insert(out.faces.end(), p.faces.begin(), p.faces.end());
    out.face_patch.insert(out.face_patch.end(), p.patch.begin(), p.patch.end());
    out.face_region.insert(out.face_region.end(), p.region.begin(), p.region.end());
    nonmanifold += p.nonmanifold;
    p = Part();
  }
  out.info["nonmanifold_faces"] = nonmanifold;
}




}  // namespace conformity
}  // namespace bcc
