#include "conform/work.hpp"

#include <cmath>
#include <atomic>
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
      std::memmove(&w.R[wpos], &w.R[b], kept[c] * sizeof(RegionCode));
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


void keep_material(Work& w, int8_t keep, int threads) {
    // the other material's tets marked, then removed in order
    std::atomic<bool> any(false);
    parallel_for(w.nt(), threads, [&](std::size_t b, std::size_t e) {
      bool gone = false;
      for (std::size_t t = b; t < e; ++t)
        if (w.R[t] != keep) {
          w.R[t] = TET_GONE;
          gone = true;
        }
      if (gone) any = true;
    }, 1 << 16);
    if (any) compact_gone(w, threads);
}

Work compact_nodes(Work& w, int threads) {
  const std::size_t nn = w.nn(), nt4 = w.T.size();
  std::vector<int32_t> remap(nn, -1);
  int32_t next = 0;  // used nodes
  {
    std::vector<std::atomic<uint8_t>> used(nn);  // (value-initialised: zero)
    parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k) used[std::size_t(w.T[k])].store(1, std::memory_order_relaxed);
    }, 1 << 16);
    const std::size_t grain = std::size_t(1) << 16, nc = std::max<std::size_t>(1, (nn + grain - 1) / grain);
    std::vector<int32_t> first(nc + 1, 0);
    parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
      for (std::size_t c = c0; c < c1; ++c) {
        int32_t k = 0;
        for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i) k += used[i].load(std::memory_order_relaxed);
        first[c + 1] = k;
      }
    }, 1);
    for (std::size_t c = 0; c < nc; ++c) first[c + 1] += first[c];
    next = first[nc];
    parallel_for(nc, threads, [&](std::size_t c0, std::size_t c1) {
      for (std::size_t c = c0; c < c1; ++c) {
        int32_t k = first[c];
        for (std::size_t i = c * grain, e = std::min(nn, (c + 1) * grain); i < e; ++i)
          if (used[i].load(std::memory_order_relaxed)) remap[i] = k++;
      }
    }, 1);
  }
  Work c;
  c.P.resize(3 * std::size_t(next));
  c.flag.resize(next);
  parallel_for(nn, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i)
      if (remap[i] >= 0) {
        const int32_t j = remap[i];
        std::copy(&w.P[3 * i], &w.P[3 * i] + 3, &c.P[3 * std::size_t(j)]);
        c.flag[j] = w.flag[i];
        if (w.val[i] == 0) c.flag[j] |= NODE_SURFACE;
      }
  }, 1 << 15);
  parallel_for(nt4, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) w.T[k] = remap[std::size_t(w.T[k])];
  }, 1 << 16);
  c.T = std::move(w.T);
  c.R = std::move(w.R);
  w = Work();
  return c;
}
}  // namespace conformity
}  // namespace bcc
