// Arrays whose pages are first touched by the threads that fill them, and given back early.
#pragma once
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

namespace bcc {

// An allocator whose value-initialisation (vector::resize) leaves plain data uninitialised, for
// arrays that a parallel pass fills completely: the pages are then first touched by the threads
// that fill them, not zeroed beforehand by one.
template <class T>
struct UninitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = UninitAllocator<U>;
  };
  UninitAllocator() = default;
  template <class U>
  UninitAllocator(const UninitAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
template <class T>
using FillVector = std::vector<T, UninitAllocator<T>>;

// Gives the whole pages of v's capacity beyond its size back to the system, without the copy (and
// the second resident array) of shrink_to_fit: they read as zeros if the vector grows into them.
void release_pages(void* begin, void* end);
template <class T, class A>
void release_tail(std::vector<T, A>& v) {
  static_assert(std::is_trivially_copyable<T>::value, "release_tail: plain data only");
  release_pages(v.data() + v.size(), v.data() + v.capacity());
}

}  // namespace bcc
