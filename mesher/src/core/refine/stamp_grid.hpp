// Change stamps on a coarse grid: which tets the 2:1 / closability sweeps must look at again.
#pragma once
#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace bcc {
namespace refinement {

// Change stamps on a coarse grid, one grid per tet level: the 2:1 / closability check of a tet
// depends only on which of its half and quarter points are in V, all inside its bounding box,
// so a tet needs a new check only when a node was added to a cell its box touches after the
// tet's last check. Cells are at least as large as the tets of that level (<= 2 per axis).
class StampGrid {
 public:
  void init(const int64_t extent[3], int shift_min) {
    shift_ = shift_min;
    for (;;) {
      std::size_t cells = 1;
      for (int d = 0; d < 3; ++d) {
        dim_[d] = std::size_t((extent[d] >> shift_) + 1);
        cells *= dim_[d];
      }
      if (cells <= (std::size_t(1) << 24) || shift_ >= 20) {
        stamp_.assign(cells, 0);
        return;
      }
      ++shift_;
    }
  }
  void touch(const std::array<int64_t, 3>& raw, uint32_t stamp) {
    stamp_[index(raw[0] >> shift_, raw[1] >> shift_, raw[2] >> shift_)] = stamp;
  }
  // The cells of a box in 32 bits: the first cell's index and whether the box reaches into the
  // next cell along x, y, z (a tet of the grid's level meets at most two per axis); kAny when
  // that does not fit.
  static constexpr uint32_t kAny = ~uint32_t(0);
  uint32_t code(const int64_t lo[3], const int64_t hi[3]) const {
    uint32_t span = 0;
    for (int d = 0; d < 3; ++d) {
      const int64_t a = lo[d] >> shift_, b = hi[d] >> shift_;
      if (b > a + 1) return kAny;
      span |= uint32_t(b - a) << d;
    }
    const std::size_t i = index(lo[0] >> shift_, lo[1] >> shift_, lo[2] >> shift_);
    if (i >= (std::size_t(1) << 28)) return kAny;
    return uint32_t(i) << 3 | span;
  }
  uint32_t latest(uint32_t code) const {
    const std::size_t i0 = code >> 3, sy = dim_[0], sz = dim_[0] * dim_[1];
    uint32_t m = 0;
    for (std::size_t z = 0; z <= ((code >> 2) & 1); ++z)
      for (std::size_t y = 0; y <= ((code >> 1) & 1); ++y)
        for (std::size_t x = 0; x <= (code & 1); ++x) m = std::max(m, stamp_[i0 + z * sz + y * sy + x]);
    return m;
  }
  void prefetch(uint32_t code) const { __builtin_prefetch(&stamp_[code >> 3]); }
  // Latest stamp over the cells meeting the box [lo, hi] (raw coordinates).
  uint32_t latest(const int64_t lo[3], const int64_t hi[3]) const {
    uint32_t m = 0;
    for (int64_t z = lo[2] >> shift_; z <= (hi[2] >> shift_); ++z)
      for (int64_t y = lo[1] >> shift_; y <= (hi[1] >> shift_); ++y)
        for (int64_t x = lo[0] >> shift_; x <= (hi[0] >> shift_); ++x) m = std::max(m, stamp_[index(x, y, z)]);
    return m;
  }

 private:
  std::size_t index(int64_t x, int64_t y, int64_t z) const { return (std::size_t(z) * dim_[1] + y) * dim_[0] + x; }
  int shift_ = 0;
  std::size_t dim_[3] = {1, 1, 1};
  std::vector<uint32_t> stamp_;
};

}  // namespace refinement
}  // namespace bcc
