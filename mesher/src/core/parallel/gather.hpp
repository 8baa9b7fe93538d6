// Parallel gathers whose result does not depend on the thread count: per-chunk lists
// concatenated in chunk order.
#pragma once
#include <algorithm>
#include <cstddef>
#include <utility>
#include <vector>

#include "parallel/parallel.hpp"

namespace bcc {

// Runs fn(begin, end, out) over [0, n) in contiguous chunks on `threads` threads, each chunk
// appending to its own list; the lists are concatenated in chunk order, so the result is the same
// for any thread count.
template <class T, class Fn>
std::vector<std::vector<T>> gather_lists(std::size_t n, int threads, Fn&& fn, std::size_t grain = 1 << 14) {
  const std::size_t nt = std::max<std::size_t>(1, std::min<std::size_t>(std::max(1, threads), (n + grain - 1) / grain));
  std::vector<std::vector<T>> part(nt);
  if (nt == 1) {
    if (n) fn(std::size_t(0), n, part[0]);
    return part;
  }
  run_tasks(int(nt), [&](int k) { fn(n * std::size_t(k) / nt, n * std::size_t(k + 1) / nt, part[k]); });
  return part;
}
template <class T>
std::vector<T> concat(std::vector<std::vector<T>>&& part) {
  if (part.size() == 1) return std::move(part[0]);
  std::size_t total = 0;
  for (auto& p : part) total += p.size();
  std::vector<T> out;
  out.reserve(total);
  for (auto& p : part) {
    out.insert(out.end(), p.begin(), p.end());
    std::vector<T>().swap(p);
  }
  return out;
}
template <class T, class Fn>
std::vector<T> gather(std::size_t n, int threads, Fn&& fn, std::size_t grain = 1 << 14) {
  return concat(gather_lists<T>(n, threads, std::forward<Fn>(fn), grain));
}

}  // namespace bcc
