#include "conform/work.hpp"

#include <cmath>
#include <cstring>

#include "parallel/parallel.hpp"

namespace bcc {
namespace conformity {

void compact_gone(Work& w, int threads) {
  const std::size_t m = w.nt(), grain = std::size_t(1) << 16;
  const std::size_t nc = std::max<std::size_t>(1, std::min<std::size_t>(std::max(1, threads), (m + grain - 1) / grain));
  std::vector<std::size_t> kept(nc, 0);
  parallel_for(nc, int(nc), [&](std::size_t c0, std::size_t c1) {
    for (std::size_t c = c0; c < c1; ++c) {
      const std::size_t b = m * c / nc, e = m * (c + 1) / nc;
      std::size_t wpos = b;
      for (std::size_t t = b; t < e; ++t) {
        if (w.R[t] == TET_GONE) continue;
        if (wpos != t) {
          std::copy(&w.T[4 * t], &w.T[4 * t] + 4, &w.T[4 * wpos]);
          w.R[wpos] = w.R[t];
        }
        ++wpos;
      }
      kept[c] = wpos - b;
    }
  }, 1);
  std::size_t wpos = 0;
  for (std::size_t c = 0; c < nc; ++c) {
    const std::size_t b = m * c / nc;
    if (wpos != b) {
      std::memmove(&w.T[4 * wpos], &w.T[4 * b], 4 * kept[c] * sizeof(int32_t));
      std::memmove(&w.R[wpos], &w.R[b], kept[c]);
    }
    wpos += kept[c];
  }
  w.T.resize(4 * wpos);
  w.R.resize(wpos);
}

void refresh_values(Work& w, const Indicator& obj, int threads) {
  std::vector<int32_t> stale;
  for (std::size_t i = 0; i < w.nn(); ++i)
    if (std::isnan(w.val[i])) stale.push_back(int32_t(i));
  parallel_for(stale.size(), threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) w.val[stale[k]] = obj.value(w.p(stale[k]));
  }, 512);
}

}  // namespace conformity
}  // namespace bcc
