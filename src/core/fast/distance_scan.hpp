#pragma once
// The nearest-neighbour scan of match_float(): squared L2 distances from a tile of dot products
// (||a||^2 + ||b||^2 - 2 a.b, clamped at 0) folded into the two nearest per row and per column,
// in the SIMD width this CPU has. Every ISA keeps 16 lanes per row (lane l sees the columns
// j = l mod 16) with the same float operations, so all of them give the same result.
#include <cstdint>

#include "fast/kernels.hpp"

namespace featurebooster::fast {

constexpr int kScanLanes = 16;

// A row's running top two (value, index) per lane; strict comparisons keep the earliest index
// among equal values. Start with make_lane_top2().
struct alignas(64) LaneTop2 {
  float best[kScanLanes];
  float second[kScanLanes];
  std::uint32_t best_index[kScanLanes];
  std::uint32_t second_index[kScanLanes];
};
LaneTop2 make_lane_top2();

// Every column's running top two over the rows seen so far, one array per field (rows come in
// increasing order, so ties keep the smallest row). Arrays start at +inf / kNoRow.
struct ColumnTop2 {
  float* best = nullptr;
  float* second = nullptr;
  std::uint32_t* best_index = nullptr;
  std::uint32_t* second_index = nullptr;
};

// products[r * stride + c] = a_(first_row + r) . b_(first_col + c) for r < rows, c < cols; cols
// a multiple of 16 and first_col too, col_norms +inf for columns past the set's end (their
// products must be finite). columns.best == nullptr: no column results. With scales, the rows
// are scale * a and scale * b: the product becomes p * (row_scale * col_scale) (the norms are
// the scaled rows' own).
struct DistanceTile {
  const float* products = nullptr;
  int stride = 0;
  int rows = 0;
  int cols = 0;
  const float* row_norms = nullptr;   // rows values
  const float* col_norms = nullptr;   // cols values
  const float* row_scales = nullptr;  // rows values, or nullptr (with col_scales) for 1
  const float* col_scales = nullptr;  // cols values
  std::uint32_t first_row = 0;
  std::uint32_t first_col = 0;
  LaneTop2* row_top = nullptr;  // rows entries
  ColumnTop2 columns;           // pointers at first_col
};

void scan_distances(Isa isa, const DistanceTile& tile);

// The k smallest (value, index) of a row's lanes in that order, k <= 2 * 16, as indices into the
// other set (kNoRow where fewer exist). For k = 2 these are exactly the row's top two.
void lane_candidates(const LaneTop2& top, int k, std::uint32_t* indices);

namespace detail {
// Kernel::run<kColumns, kScaled>(tile) for the tile's case: each ISA's scan is compiled once
// per combination, without branches in its loops.
template <class Kernel>
void run_scan(const DistanceTile& t) {
  const bool columns = t.columns.best != nullptr;
  const bool scaled = t.row_scales != nullptr;
  if (columns) {
    scaled ? Kernel::template run<true, true>(t) : Kernel::template run<true, false>(t);
  } else {
    scaled ? Kernel::template run<false, true>(t) : Kernel::template run<false, false>(t);
  }
}

// The per-ISA scans, called by scan_distances() after its CPU check.
void scan_distances_avx2(const DistanceTile& tile);
void scan_distances_avx512(const DistanceTile& tile);
}  // namespace detail

}  // namespace featurebooster::fast
