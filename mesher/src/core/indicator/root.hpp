// Zeros of an indicator along a segment: the search that every caller uses unless the indicator
// knows the zero in closed form (Indicator::segment_zero).
#pragma once
#include <algorithm>
#include <cmath>

namespace bcc {

// Tolerance of the root finding on the indicator along a segment: 2^-BISECTION_STEPS of the
// segment, the precision of that many halvings.
constexpr int BISECTION_STEPS = 20;

// A zero of f on [0, 1] given f(0) = f0 < 0 < f(1) = f1: the midpoint of a bracket [lo, hi],
// f(lo) < 0 < f(hi), narrower than 2^-BISECTION_STEPS (so within half that of a zero, as after
// BISECTION_STEPS halvings), or a point (an end too) where f is 0 to ZERO_REL. When only the
// signs of f0 and f1 are known, -1 and 1 do. The points tried:
// - regula falsi with the Anderson-Bjorck modification (when the zero stays on one side of two
//   points in a row, the value kept at the far end is scaled down by 1 - f(new) / f(old), or
//   halved), which converges superlinearly on smooth and piecewise polynomial functions (a voxel
//   indicator is piecewise cubic along a segment, a sphere's distance smooth);
// - kept at least a half tolerance inside the bracket (the tolerance step of Dekker and Brent):
//   once the points close in on the zero from one side, the next lands just past it and closes
//   the bracket, instead of the far end staying where it is;
// - a halving after two steps in a row that neither halved the bracket nor reduced |f| to a
//   quarter (a step function, a kink), and only halvings after 2 BISECTION_STEPS points, so that
//   it never takes more than 3 BISECTION_STEPS evaluations.
// On crossing edges of spheres, cubics and steep sigmoids: 5 to 7 evaluations instead of 20.
// A value within ZERO_REL of the larger end value (relative, so in any unit of the indicator) is
// a zero: where regula falsi lands on the zero of a linear piece, the value there is rounding
// noise whose sign differs with the length unit, and bracketing on it would move the answer by
// up to half the tolerance (docs/design.md §6).
constexpr double ZERO_REL = 1e-12;

template <class F>
double segment_root(F&& f, double f0, double f1) {
  constexpr double TOL = 1.0 / double(1 << BISECTION_STEPS);
  const double zero = ZERO_REL * std::max(-f0, f1);
  if (-f0 <= zero) return 0;  // an end that is a zero to rounding (a node already on the surface)
  if (f1 <= zero) return 1;
  double lo = 0, hi = 1, flo = f0, fhi = f1, last = std::max(-f0, f1);
  int side = 0, slow = 0;
  for (int k = 0; hi - lo > TOL; ++k) {
    const double w = hi - lo;
    double t = lo - flo * w / (fhi - flo);
    if (slow >= 2 || k >= 2 * BISECTION_STEPS || !(t > lo && t < hi)) t = 0.5 * (lo + hi);
    t = std::min(std::max(t, lo + 0.5 * TOL), hi - 0.5 * TOL);
    const double v = f(t);
    if (std::fabs(v) <= zero) return t;
    if (v < 0) {
      if (side < 0) {
        const double m = 1 - v / flo;
        fhi *= m > 0 ? m : 0.5;
      }
      lo = t;
      flo = v;
      side = -1;
    } else if (v > 0) {
      if (side > 0) {
        const double m = 1 - v / fhi;
        flo *= m > 0 ? m : 0.5;
      }
      hi = t;
      fhi = v;
      side = 1;
    } else {
      return t;
    }
    const double av = std::fabs(v);
    slow = hi - lo > 0.5 * w && !(av < 0.25 * last) ? slow + 1 : 0;
    last = av;
  }
  return 0.5 * (lo + hi);
}

}  // namespace bcc
