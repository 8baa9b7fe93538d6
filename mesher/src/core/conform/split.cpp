// Pass 2 of a clip (paper §3.3.2, Fig. 7): the tets still crossing are split into pieces on
// either side; the others are kept, relabelled or dropped.
#include "conform/clipper.hpp"

#include <atomic>

#include "parallel/parallel.hpp"

namespace bcc {
namespace conformity {

void Clipper::split_tet(int32_t t) {
  const int32_t* v0 = &w_.T[4 * t];
  int32_t I[4], O[4], N[4];
  int ni = 0, no = 0, nn = 0;
  for (int k = 0; k < 4; ++k) {
    const int32_t x = v0[k];
    if (side_[x] < 0) I[ni++] = x;
    else if (side_[x] > 0) O[no++] = x;
    else N[nn++] = x;
  }
  parent_region_ = w_.R[t];
  if (ni == 1 && no == 3) {
    const int32_t c[3] = {cut(I[0], O[0]), cut(I[0], O[1]), cut(I[0], O[2])};
    emit(I[0], c[0], c[1], c[2], -1);
    emit_wedge(c, O, +1);
  } else if (ni == 3 && no == 1) {
    const int32_t c[3] = {cut(I[0], O[0]), cut(I[1], O[0]), cut(I[2], O[0])};
    emit(O[0], c[0], c[1], c[2], +1);
    emit_wedge(c, I, -1);
  } else if (ni == 1 && no == 2) {
    const int32_t a = cut(I[0], O[0]), b = cut(I[0], O[1]);
    emit(I[0], a, b, N[0], -1);
    emit_pyramid(N[0], a, b, O[1], O[0], +1);
  } else if (ni == 2 && no == 1) {
    const int32_t a = cut(I[0], O[0]), b = cut(I[1], O[0]);
    emit(O[0], a, b, N[0], +1);
    emit_pyramid(N[0], a, b, I[1], I[0], -1);
  } else if (ni == 1 && no == 1) {
    const int32_t a = cut(I[0], O[0]);
    emit(I[0], a, N[0], N[1], -1);
    emit(O[0], a, N[0], N[1], +1);
  } else {  // 2, 2, 0
    const int32_t c11 = cut(I[0], O[0]), c12 = cut(I[0], O[1]), c21 = cut(I[1], O[0]), c22 = cut(I[1], O[1]);
    const int32_t cc[4] = {c11, c12, c21, c22};
    const int32_t m = centre(cc, I[0], I[1], O[0], O[1]);
    // inside: triangles (I1 c11 c12), (I2 c21 c22); quads (I1 I2 c21 c11), (I1 I2 c22 c12)
    emit(m, I[0], c11, c12, -1);
    emit(m, I[1], c21, c22, -1);
    emit_pyramid(m, I[0], I[1], c21, c11, -1);
    emit_pyramid(m, I[0], I[1], c22, c12, -1);
    // outside: triangles (O1 c11 c21), (O2 c12 c22); quads (O1 O2 c12 c11), (O1 O2 c22 c21)
    emit(m, O[0], c11, c21, +1);
    emit(m, O[1], c12, c22, +1);
    emit_pyramid(m, O[0], O[1], c12, c11, +1);
    emit_pyramid(m, O[0], O[1], c22, c21, +1);
  }
  cnt_.split += 1;
}

void Clipper::split_pass() {
  out_T_.clear();
  out_R_.clear();
  for (std::size_t k = 0; k < cross_tets_.size(); ++k) {
    const int32_t t = cross_tets_[k];
    if (crosses(&w_.T[4 * std::size_t(t)])) split_tet(t);
  }
  if (scope_) {
    // only tets of the scope can change: label them in place, mark the removed ones
    const std::vector<int32_t>& sc = *scope_;
    relabelled_ = gather<int32_t>(sc.size(), threads_, [&](std::size_t b, std::size_t e, std::vector<int32_t>& local) {
      for (std::size_t i = b; i < e; ++i) {
        const std::size_t t = std::size_t(sc[i]);
        RegionCode c = tet_code(&w_.T[4 * t], w_.R[t]);
        if (c < 0) c = TET_GONE;
        if (c != w_.R[t]) local.push_back(int32_t(t));
        w_.R[t] = c;
      }
    }, 1 << 12);
    pieces_begin_ = w_.nt();
    w_.T.insert(w_.T.end(), out_T_.begin(), out_T_.end());
    w_.R.insert(w_.R.end(), out_R_.begin(), out_R_.end());
    return;
  }
  // keep / drop / label the rest in place (in parallel; dropped or replaced tets marked
  // TET_GONE and removed by a parallel compaction), then append the pieces
  const std::size_t m = w_.nt();
  std::atomic<bool> any_gone(false);
  parallel_for(m, threads_, [&](std::size_t b, std::size_t e) {
    bool gone = false;
    for (std::size_t t = b; t < e; ++t) {
      const RegionCode c = tet_code(&w_.T[4 * t], w_.R[t]);
      w_.R[t] = c < 0 ? TET_GONE : c;
      gone |= c < 0;
    }
    if (gone) any_gone = true;
  }, 1 << 14);
  if (any_gone) compact_gone(w_, threads_);
  pieces_begin_ = w_.nt();
  w_.T.insert(w_.T.end(), out_T_.begin(), out_T_.end());
  w_.R.insert(w_.R.end(), out_R_.begin(), out_R_.end());
}

}  // namespace conformity
}  // namespace bcc
