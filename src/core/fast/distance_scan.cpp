#include "fast/distance_scan.hpp"

#include <algorithm>
#include <array>
#include <limits>
#include <utility>

#include "fast/hamming_scan.hpp"

namespace featurebooster::fast {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// The update every ISA performs per lane; lt_best implies lt_second.
inline void add(float v, std::uint32_t index, float& best, float& second, std::uint32_t& best_index,
                std::uint32_t& second_index) {
  const bool lt_second = v < second;
  const bool lt_best = v < best;
  if (lt_second) {
    second = v;
    second_index = index;
  }
  if (lt_best) {
    second = best;
    second_index = best_index;
    best = v;
    best_index = index;
  }
}

// (norm_i + norm_j) - (p + p), clamped at 0, in this order on every ISA (these files are built
// with -ffp-contract=off, so that no compiler fuses p * scale + p into an FMA).
inline float squared_distance(float row_norm, float col_norm, float product) {
  return std::max((row_norm + col_norm) - (product + product), 0.0F);
}

void scan_distances_generic(const DistanceTile& t) {
  const bool with_columns = t.columns.best != nullptr;
  const bool scaled = t.row_scales != nullptr;
  for (int r = 0; r < t.rows; ++r) {
    const float* p = t.products + static_cast<std::ptrdiff_t>(r) * t.stride;
    LaneTop2& top = t.row_top[r];
    const std::uint32_t i = t.first_row + static_cast<std::uint32_t>(r);
    for (int c = 0; c < t.cols; ++c) {
      const float product = scaled ? p[c] * (t.row_scales[r] * t.col_scales[c]) : p[c];
      const float v = squared_distance(t.row_norms[r], t.col_norms[c], product);
      const int lane = c % kScanLanes;
      add(v, t.first_col + static_cast<std::uint32_t>(c), top.best[lane], top.second[lane],
          top.best_index[lane], top.second_index[lane]);
      if (with_columns) {
        const ColumnTop2& col = t.columns;
        add(v, i, col.best[c], col.second[c], col.best_index[c], col.second_index[c]);
      }
    }
  }
}

}  // namespace

LaneTop2 make_lane_top2() {
  LaneTop2 t{};
  std::fill(std::begin(t.best), std::end(t.best), kInf);
  std::fill(std::begin(t.second), std::end(t.second), kInf);
  std::fill(std::begin(t.best_index), std::end(t.best_index), kNoRow);
  std::fill(std::begin(t.second_index), std::end(t.second_index), kNoRow);
  return t;
}

void scan_distances(Isa isa, const DistanceTile& tile) {
  if (tile.rows <= 0 || tile.cols <= 0) return;
  switch (isa) {
    case Isa::kAvx512:
      detail::scan_distances_avx512(tile);
      return;
    case Isa::kAvx2:
      detail::scan_distances_avx2(tile);
      return;
    case Isa::kGeneric:
      scan_distances_generic(tile);
      return;
  }
}

void lane_candidates(const LaneTop2& top, int k, std::uint32_t* indices) {
  constexpr auto kLanes = static_cast<std::size_t>(kScanLanes);
  std::array<std::pair<float, std::uint32_t>, 2 * kLanes> all{};
  for (std::size_t l = 0; l < kLanes; ++l) {
    all[2 * l] = {top.best[l], top.best_index[l]};
    all[2 * l + 1] = {top.second[l], top.second_index[l]};
  }
  const int count = std::clamp(k, 0, 2 * kScanLanes);
  // (value, index) order; unfilled lanes are (+inf, kNoRow) and sort last.
  std::partial_sort(all.begin(), all.begin() + count, all.end());
  for (int n = 0; n < count; ++n) indices[n] = all[n].first == kInf ? kNoRow : all[n].second;
}

}  // namespace featurebooster::fast
