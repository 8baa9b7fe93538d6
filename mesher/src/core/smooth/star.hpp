// The star of the node being relaxed, as a structure of arrays, and the branch-free kernels
// over it that vectorise (for AVX2 too, BCC_SIMD_CLONES): q, its gradient, and the parts that do
// not depend on the node's position.
#pragma once
#include <algorithm>
#include <cstddef>
#include <vector>

#include "base/common.hpp"

// Before a loop over the arrays of a Star: they are distinct, no dependence between iterations
// (local __restrict pointers are not enough for the compiler to vectorise without checks).
#if defined(__clang__)
#define NO_ALIAS_LOOP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define NO_ALIAS_LOOP _Pragma("GCC ivdep")
#else
#define NO_ALIAS_LOOP
#endif

namespace bcc {
namespace smoothing {

// The incident tets of the node being relaxed, as (x, u, v, w), even permutations of positively
// oriented tets, stored as structure of arrays (one array per coordinate) so that the loops over
// them vectorise, with what does not depend on x: n = (v - u) x (w - u) (then 6 V = dot(u - x, n)),
// a0 = |n|, and the lengths Lu, Lv, Lw of the edges opposite to xu, xv, xw.
struct Star {
  enum { UX, UY, UZ, VX, VY, VZ, WX, WY, WZ, NX, NY, NZ, A0, LU, LV, LW, Q, FQ, GX, GY, GZ, FIELDS };
  std::vector<double> buf;
  std::size_t n = 0, cap = 0;
  double* f[FIELDS] = {};
  void resize(std::size_t k) {
    n = k;
    if (k > cap) {
      cap = std::max<std::size_t>(2 * cap, (k + 7) & ~std::size_t(7));
      buf.assign(FIELDS * cap, 0.0);
    }
    for (int i = 0; i < FIELDS; ++i) f[i] = buf.data() + i * cap;
  }
};

// q of every tet of the star at x into f[Q]: q = 9 (r/R)^2 = 144 (6V)^4 / ((2A)^2 s), A the total
// face area, s the product formula of the circumradius (24 V R = sqrt(s)); 0 when degenerate or
// inverted.
void star_q(Star& S, const Vec3& x);

// q and grad(ln q) with respect to x of every tet of the star into f[Q], f[GX..GZ]; q = 0 (and
// the gradient meaningless) when degenerate or inverted.
void star_q_grad(Star& S, const Vec3& x);

// The parts of the star that do not depend on the node's position x (see Star); returns the
// squared length of the shortest edge at x.
double star_prepare(Star& S, const Vec3& x);


}  // namespace smoothing
}  // namespace bcc
