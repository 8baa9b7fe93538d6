// The pieces of pass 2 that need more than the tet's own corners and crossing points: the wedge
// (a Steiner point at its centroid when its three quad diagonals are cyclic) and the centre point
// of case 2,2,0.
#include "conform/clipper.hpp"

namespace bcc {
namespace conformity {

void Clipper::emit_wedge(const int32_t bt[3], const int32_t tp[3], int sd) {
  if (sd < 0 ? !keep_in_ : !keep_out_) return;
  // diagonal of quad k (pairs k, k+1): true = b_k–t_{k+1}, false = b_{k+1}–t_k
  bool dg[3];
  for (int k = 0; k < 3; ++k) {
    const int j = (k + 1) % 3;
    dg[k] = diag02(w_, bt[k], bt[j], tp[j], tp[k]);
  }
  // a vertex where two diagonals meet: b_k if dg[k] and !dg[k-1] (quad k-1 joins b_k–t_{k-1})
  for (int k = 0; k < 3; ++k) {
    const int j = (k + 1) % 3, i = (k + 2) % 3;  // pairs in order i, k, j
    // quads touching vertex pair k: quad k (pairs k,j) and quad i (pairs i,k)
    const bool bk = dg[k] && !dg[i];   // b_k–t_j and b_k–t_i
    const bool tk = !dg[k] && dg[i];   // t_k–b_j and t_k–b_i
    if (bk) {
      emit(bt[k], tp[0], tp[1], tp[2], sd);
      emit_pyramid(bt[k], bt[j], bt[i], tp[i], tp[j], sd);
      return;
    }
    if (tk) {
      emit(tp[k], bt[0], bt[1], bt[2], sd);
      emit_pyramid(tp[k], bt[j], bt[i], tp[i], tp[j], sd);
      return;
    }
  }
  // cyclic diagonals: Steiner point at the centroid, 8 tets
  Vec3 c(0, 0, 0);
  for (int k = 0; k < 3; ++k) c = c + w_.p(bt[k]) + w_.p(tp[k]);
  c = (1.0 / 6.0) * c;
  const int32_t s = w_.add(c, 0, std::numeric_limits<double>::quiet_NaN());
  cnt_.steiner += 1;
  emit(s, bt[0], bt[1], bt[2], sd);
  emit(s, tp[0], tp[1], tp[2], sd);
  for (int k = 0; k < 3; ++k) emit_pyramid(s, bt[k], bt[(k + 1) % 3], tp[(k + 1) % 3], tp[k], sd);
}

int32_t Clipper::centre(const int32_t c[4], int32_t i1, int32_t i2, int32_t o1, int32_t o2) {
  Vec3 m(0, 0, 0);
  for (int k = 0; k < 4; ++k) m = m + w_.p(c[k]);
  m = 0.25 * m;
  uint8_t f = s_.bit();
  if (s_.is_plane) {
    m[s_.axis] = s_.c;
  } else {
    // project onto the surface along a segment from m to a point of the other sign inside the
    // tet: first towards the midpoint of the opposite edge, else towards its vertices (whose
    // sign is known), so that a surface point is always found and m stays strictly inside
    const double vm = s_.obj->value(m);
    if (vm != 0) {
      const bool in = vm < 0;
      const int32_t e0 = in ? o1 : i1, e1 = in ? o2 : i2;
      const Vec3 targets[3] = {0.5 * (w_.p(e0) + w_.p(e1)), w_.p(e0), w_.p(e1)};
      for (int k = 0; k < 3; ++k) {
        const Vec3 far = k == 0 ? m + 0.95 * (targets[k] - m) : targets[k];
        const double vf = s_.obj->value(far);
        if (in ? !(vf > 0) : !(vf < 0)) continue;
        const Vec3 lo_p = in ? m : far, hi_p = in ? far : m;
        const Vec3 d = hi_p - lo_p;
        const double t = s_.obj->segment_zero(lo_p, hi_p, in ? vm : vf, in ? vf : vm);
        m = lo_p + t * d;
        break;
      }
    }
  }
  cnt_.centre += 1;
  return w_.add(m, f, s_.is_plane ? std::numeric_limits<double>::quiet_NaN() : 0.0);
}

}  // namespace conformity
}  // namespace bcc
