// The boundary and interface triangles of a labelled mesh (label_conform.hpp): a face in one tet
// is on the box (its patch) or against a material not kept (PATCH_INTERFACE); a face in two tets
// of different materials is an interface, written once, outward for the lower material index.
#include <algorithm>

#include "conform/work.hpp"
#include "labels/label_conform.hpp"
#include "parallel/gather.hpp"

namespace bcc {
namespace conformity {

void extract_label_faces(const Work& w, TetMesh& out, int threads) {
  static const int F[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward faces
  struct Face { int32_t k[3]; int32_t tet; int8_t local; };
  // candidate faces: all three nodes constrained (on the box or on an interface)
  std::vector<Face> faces = gather<Face>(w.nt(), threads, [&](std::size_t b, std::size_t e, std::vector<Face>& local) {
    for (std::size_t t = b; t < e; ++t) {
      const int32_t* v = &w.T[4 * t];
      for (int f = 0; f < 4; ++f) {
        const int32_t a = v[F[f][0]], bb = v[F[f][1]], c = v[F[f][2]];
        if (!w.flag[a] || !w.flag[bb] || !w.flag[c]) continue;
        Face fc{{a, bb, c}, int32_t(t), int8_t(f)};
        std::sort(fc.k, fc.k + 3);
        local.push_back(fc);
      }
    }
  }, 1 << 14);
  std::sort(faces.begin(), faces.end(), [](const Face& x, const Face& y) {
    if (x.k[0] != y.k[0]) return x.k[0] < y.k[0];
    if (x.k[1] != y.k[1]) return x.k[1] < y.k[1];
    if (x.k[2] != y.k[2]) return x.k[2] < y.k[2];
    return x.tet < y.tet;
  });
  double nonmanifold = 0;
  auto push = [&](const Face& fc, int8_t patch, int32_t mat, int32_t other) {
    const int32_t* v = &w.T[4 * std::size_t(fc.tet)];
    for (int j = 0; j < 3; ++j) out.faces.push_back(v[F[fc.local][j]]);
    out.face_patch.push_back(patch);
    out.face_material.push_back(mat);
    out.face_other.push_back(other);
  };
  for (std::size_t i = 0; i < faces.size();) {
    std::size_t j = i + 1;
    while (j < faces.size() && std::equal(faces[j].k, faces[j].k + 3, faces[i].k)) ++j;
    if (j - i == 1) {
      const Face& fc = faces[i];
      const uint8_t common = w.flag[fc.k[0]] & w.flag[fc.k[1]] & w.flag[fc.k[2]] & NODE_BOX_BITS;
      int8_t patch = PATCH_INTERFACE;
      if (common) patch = int8_t(PATCH_XMIN + __builtin_ctz(common));
      push(fc, patch, w.R[fc.tet], -1);
    } else if (j - i == 2) {
      const int32_t r0 = w.R[faces[i].tet], r1 = w.R[faces[i + 1].tet];
      if (r0 != r1) push(r0 < r1 ? faces[i] : faces[i + 1], PATCH_INTERFACE, std::min(r0, r1), std::max(r0, r1));
    } else {
      nonmanifold += 1;
    }
    i = j;
  }
  out.face_region.assign(out.face_patch.size(), 0);
  out.info["nonmanifold_faces"] = nonmanifold;
}

}  // namespace conformity
}  // namespace bcc
