// Deterministic parallel grouping of items by node id: a counting sort over ranges of nodes,
// and the distinct edge keys of lists of them.
#pragma once
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "parallel/fill_vector.hpp"
#include "parallel/gather.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

// A counting sort by node id on all threads, for items that come a few per node: the items of
// `lists` (in list order, then in order within a list) with node(item) in [0, n), stably sorted by
// that node. The node ids are split into contiguous ranges of about equal numbers of items (by a
// coarse histogram), one task each: the task counts the items of its range per node, moves them
// into an array of its own in that order, and calls
// fn(range, lo, hi, items, end), where items[end[i - lo - 1] (0 for i = lo) .. end[i - lo]) are the
// items of node i. Concatenating what fn makes of each range in range order gives the same result
// for any number of threads whenever fn's result for a node depends only on that node's items.
// Returns the number of ranges.
template <class T, class Node, class Fn>
std::size_t by_node(std::vector<std::vector<T>>&& lists, std::size_t n, int threads, Node&& node, Fn&& fn) {
  const std::size_t nr = std::max<std::size_t>(1, std::min<std::size_t>(thread_count(threads), n >> 15));
  std::vector<std::size_t> bound(nr + 1, n);
  bound[0] = 0;
  if (nr > 1) {
    constexpr int kShift = 12;  // nodes per histogram cell
    const std::size_t nb = (n >> kShift) + 1;
    std::vector<std::vector<std::size_t>> hist(lists.size());
    run_tasks(int(lists.size()), [&](int l) {
      hist[l].assign(nb, 0);
      for (const T& it : lists[l]) ++hist[l][std::size_t(node(it)) >> kShift];
    });
    std::size_t total = 0;
    for (const auto& h : hist)
      for (std::size_t c : h) total += c;
    std::size_t acc = 0, r = 1;
    for (std::size_t b = 0; b < nb && r < nr; ++b) {
      for (const auto& h : hist) acc += h[b];
      while (r < nr && acc * nr >= total * r) bound[r++] = std::min(n, (b + 1) << kShift);
    }
  }
  run_tasks(int(nr), [&](int r) {
    const std::size_t lo = bound[std::size_t(r)], hi = bound[std::size_t(r) + 1];
    std::vector<int64_t> end(hi - lo + 1, 0);
    for (const auto& l : lists)
      for (const T& it : l) {
        const std::size_t k = std::size_t(node(it));
        if (k >= lo && k < hi) ++end[k - lo + 1];
      }
    for (std::size_t i = 0; i < hi - lo; ++i) end[i + 1] += end[i];
    FillVector<T> items(static_cast<std::size_t>(end[hi - lo]));
    for (const auto& l : lists)
      for (const T& it : l) {
        const std::size_t k = std::size_t(node(it));
        if (k >= lo && k < hi) items[std::size_t(end[k - lo]++)] = it;
      }
    end.pop_back();  // end[i] is now the end of node lo + i's items
    fn(std::size_t(r), lo, hi, items.data(), end);
  });
  return nr;
}

// The distinct edge keys (edge_key) of `lists` in ascending order, those of at least min_copies
// copies for which keep(key) holds, counted on all threads (by_node on the smaller end).
template <class Keep>
std::vector<uint64_t> distinct_edges(std::vector<std::vector<uint64_t>>&& lists, std::size_t n, int threads,
                                     std::size_t min_copies, Keep&& keep) {
  std::vector<std::vector<uint64_t>> part(std::size_t(thread_count(threads)));
  const std::size_t nr = by_node(std::move(lists), n, threads, [](uint64_t k) { return k >> 32; },
                                 [&](std::size_t r, std::size_t lo, std::size_t hi, uint64_t* k, const std::vector<int64_t>& end) {
    auto& out = part[r];
    for (std::size_t a = lo, b = 0; a < hi; ++a) {
      const std::size_t e = std::size_t(end[a - lo]);
      if (e - b >= min_copies) {
        std::sort(k + b, k + e);
        for (std::size_t i = b; i < e;) {
          std::size_t j = i + 1;
          while (j < e && k[j] == k[i]) ++j;
          if (j - i >= min_copies && keep(k[i])) out.push_back(k[i]);
          i = j;
        }
      }
      b = e;
    }
  });
  part.resize(nr);
  return concat(std::move(part));
}

}  // namespace bcc
