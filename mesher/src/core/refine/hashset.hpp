// Flat open-addressing hash table for 64-bit keys (the node set V of the refinement, docs/design.md §2):
// one array of (key, index) slots, linear probing, capacity a power of two, load at most 1/2.
// Reserve once with a good estimate; it still grows (doubling) if the estimate was short.
// The key ~0 is reserved as the empty marker (lattice keys never reach it: 63 bits are used).
#pragma once
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace bcc {

class KeyIndexMap {
 public:
  static constexpr uint64_t kEmpty = ~uint64_t(0);
  static constexpr uint32_t kNone = ~uint32_t(0);

  KeyIndexMap() { rehash(16); }

  // Make room for n keys without growing.
  void reserve(std::size_t n) {
    std::size_t cap = 16;
    while (cap < 2 * n) cap <<= 1;
    if (cap > slots_.size()) rehash(cap);
  }
  std::size_t size() const { return size_; }
  std::size_t capacity() const { return slots_.size(); }
  std::size_t memory_bytes() const { return slots_.size() * sizeof(Slot); }

  // Index stored for key, or kNone.
  uint32_t find(uint64_t key) const {
    std::size_t i = hash(key) & mask_;
    for (;;) {
      const Slot& s = slots_[i];
      if (s.key == key) return s.index;
      if (s.key == kEmpty) return kNone;
      i = (i + 1) & mask_;
    }
  }
  bool contains(uint64_t key) const { return find(key) != kNone; }
  // Hint that key will be looked up soon (hides the cache miss of the probe).
  void prefetch(uint64_t key) const { __builtin_prefetch(&slots_[hash(key) & mask_]); }

  // Inserts key with index `index_if_new` unless present; returns (stored index, inserted).
  std::pair<uint32_t, bool> insert(uint64_t key, uint32_t index_if_new) {
    if (2 * (size_ + 1) > slots_.size()) rehash(2 * slots_.size());
    std::size_t i = hash(key) & mask_;
    for (;;) {
      Slot& s = slots_[i];
      if (s.key == key) return {s.index, false};
      if (s.key == kEmpty) {
        s.key = key;
        s.index = index_if_new;
        ++size_;
        return {index_if_new, true};
      }
      i = (i + 1) & mask_;
    }
  }

  void clear() {
    for (auto& s : slots_) s = Slot{};
    size_ = 0;
  }

 private:
  struct Slot {
    uint64_t key = kEmpty;
    uint32_t index = kNone;
  };
  // Locality-preserving hash of Morton keys: the block of 4x4x4 lattice units (key >> 6) is
  // hashed (Fibonacci), the position inside it kept, so the nodes of a tet and of its neighbours
  // share a few cache lines. Lattice nodes have all-even or all-odd coordinates at the finest
  // unit (low Morton bits 000 or 111), which compresses the 64 positions of a block to 16 slots.
  static std::size_t hash(uint64_t k) {
#ifdef BCC_HASH_RANDOM
    k ^= k >> 29;
    return static_cast<std::size_t>((k * 0x9E3779B97F4A7C15ull) >> 20);
#else
    const uint64_t block = k >> 6;
    const uint64_t in = ((k >> 2) & 0xE) | (k & 1);
    return static_cast<std::size_t>((((block * 0x9E3779B97F4A7C15ull) >> 24) << 4) | in);
#endif
  }
  void rehash(std::size_t cap) {
    std::vector<Slot> old;
    old.swap(slots_);
    slots_.assign(cap, Slot{});
    mask_ = cap - 1;
    size_ = 0;
    for (const Slot& s : old)
      if (s.key != kEmpty) insert(s.key, s.index);
  }

  std::vector<Slot> slots_;
  std::size_t mask_ = 0;
  std::size_t size_ = 0;
};

// A set of 64-bit keys on the same table.
class KeySet {
 public:
  void reserve(std::size_t n) { map_.reserve(n); }
  bool insert(uint64_t key) { return map_.insert(key, 0).second; }
  bool contains(uint64_t key) const { return map_.contains(key); }
  std::size_t size() const { return map_.size(); }
  void clear() { map_.clear(); }

 private:
  KeyIndexMap map_;
};

}  // namespace bcc
