// A parallel bucket sort with one result for any thread count.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <limits>
#include <vector>

#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

// Sorts v by a strict total order `less` (no two elements equal) that orders first by a key
// key(x) >= 0, so the result is the one sorted order whatever the thread count. The elements are
// distributed into about v.size() / 16 buckets of equal key width (bucket of key k:
// floor(k * scale), monotonic in k), then each bucket is sorted on its own: a few passes over
// memory and sorts of a few elements instead of one sort of the whole array.
template <class T, class Key, class Less>
void sort_by_key(FillVector<T>& v, Key&& key, Less&& less, int threads) {
  const std::size_t n = v.size();
  const std::size_t nt = std::size_t(std::max(1, thread_count(threads)));
  if (n < 1024) {  // as fast as the buckets' set-up
    std::sort(v.begin(), v.end(), less);
    return;
  }
  // one task per contiguous range of v: [n c / nt, n (c + 1) / nt)
  auto first = [&](std::size_t c) { return n * c / nt; };
  std::vector<double> kmax(nt, 0.0);
  std::atomic<bool> finite(true);
  run_tasks(int(nt), [&](int c) {
    double m = 0;
    bool ok = true;
    for (std::size_t i = first(c); i < first(c + 1); ++i) {
      const double k = key(v[i]);
      ok &= k >= 0 && k <= std::numeric_limits<double>::max();
      m = std::max(m, k);
    }
    kmax[c] = m;
    if (!ok) finite = false;
  });
  const double top = *std::max_element(kmax.begin(), kmax.end());
  std::size_t nb = 1;
  while (nb < n / 16) nb <<= 1;
  const double scale = double(nb) / top;
  if (!finite || !(top > 0) || !(scale <= std::numeric_limits<double>::max())) {
    std::sort(v.begin(), v.end(), less);
    return;
  }
  auto bucket = [&](const T& x) { return std::min(nb - 1, std::size_t(key(x) * scale)); };
  // per task and bucket: the count, then where the task writes
  std::vector<std::size_t> at(nt * nb, 0);
  run_tasks(int(nt), [&](int c) {
    std::size_t* cnt = &at[std::size_t(c) * nb];
    for (std::size_t i = first(c); i < first(c + 1); ++i) ++cnt[bucket(v[i])];
  });
  std::vector<std::size_t> start(nb + 1, 0);
  for (std::size_t b = 0, sum = 0; b < nb; ++b) {
    start[b] = sum;
    for (std::size_t c = 0; c < nt; ++c) {
      const std::size_t k = at[c * nb + b];
      at[c * nb + b] = sum;
      sum += k;
    }
  }
  start[nb] = n;
  FillVector<T> out(n);
  run_tasks(int(nt), [&](int c) {
    std::size_t* pos = &at[std::size_t(c) * nb];
    for (std::size_t i = first(c); i < first(c + 1); ++i) out[pos[bucket(v[i])]++] = v[i];
  });
  dynamic_for(nb, threads, 256, [&](std::size_t b0, std::size_t b1, int) {
    for (std::size_t b = b0; b < b1; ++b)
      std::sort(out.begin() + std::ptrdiff_t(start[b]), out.begin() + std::ptrdiff_t(start[b + 1]), less);
  });
  v.swap(out);
}

}  // namespace bcc
