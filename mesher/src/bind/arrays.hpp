// Hands a std::vector (of any allocator) to numpy without a copy: the capsule that owns the
// vector frees it with the array.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <utility>
#include <vector>

namespace bccbind {

namespace nb = nanobind;

// rows by cols, or (cols 0) one dimension of rows
template <class T, class A>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T, A>&& v, std::size_t rows, std::size_t cols) {
  using Vec = std::vector<T, A>;
  auto* heap = new Vec(std::move(v));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<Vec*>(p); });
  if (cols == 0) {
    const std::size_t shape[1] = {rows};
    return nb::ndarray<nb::numpy, T>(heap->data(), 1, shape, owner);
  }
  const std::size_t shape[2] = {rows, cols};
  return nb::ndarray<nb::numpy, T>(heap->data(), 2, shape, owner);
}

// one dimension, as long as the vector
template <class T, class A>
nb::ndarray<nb::numpy, T, nb::ndim<1>> to_numpy(std::vector<T, A>&& v) {
  using Vec = std::vector<T, A>;
  auto* heap = new Vec(std::move(v));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<Vec*>(p); });
  return nb::ndarray<nb::numpy, T, nb::ndim<1>>(heap->data(), {heap->size()}, owner);
}

}  // namespace bccbind
