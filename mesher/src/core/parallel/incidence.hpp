// Compressed rows of incidence (CSR): for each of n keys (nodes), the items (tets, faces) that touch
// it, built in parallel with one result for any thread count. The conformity's shift candidates
// and the smoothing's active nodes (their tets and their interface faces) use it.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "parallel/fill_vector.hpp"
#include "parallel/parallel.hpp"

namespace bcc {

struct Incidence {
  std::vector<int64_t> off;   // n + 1: the items of key i are items[off[i] .. off[i + 1])
  FillVector<int32_t> items;  // (every slot written by the fill)
};

// Builds `out` over n_keys keys from n_chunks chunks of incidences, one task per chunk:
// each(k, emit) calls emit(key, item) for every incidence of chunk k, in the same order each time
// (it runs twice: once to count per chunk and key, once to fill). A key's items come in chunk
// order, then in their order within the chunk, so the arrays depend only on the chunks.
template <class Each>
void build_incidence(Incidence& out, std::size_t n_keys, std::size_t n_chunks, Each&& each) {
  std::vector<std::vector<int64_t>> pos(n_chunks, std::vector<int64_t>(n_keys, 0));
  run_tasks(int(n_chunks), [&](int k) {
    std::vector<int64_t>& count = pos[std::size_t(k)];
    each(std::size_t(k), [&](int32_t key, int32_t) { ++count[std::size_t(key)]; });
  });
  // each chunk's first slot in each key's list
  out.off.assign(n_keys + 1, 0);
  for (std::size_t c = 0; c < n_keys; ++c) {
    int64_t o = out.off[c];
    for (std::size_t k = 0; k < n_chunks; ++k) {
      const int64_t n = pos[k][c];
      pos[k][c] = o;
      o += n;
    }
    out.off[c + 1] = o;
  }
  out.items.resize(std::size_t(out.off[n_keys]));
  run_tasks(int(n_chunks), [&](int k) {
    std::vector<int64_t>& at = pos[std::size_t(k)];
    each(std::size_t(k), [&](int32_t key, int32_t item) { out.items[std::size_t(at[std::size_t(key)]++)] = item; });
  });
}

}  // namespace bcc
