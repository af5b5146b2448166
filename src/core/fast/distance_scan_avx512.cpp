// scan_distances() for AVX-512 (compiled with -mavx512f, called only after a CPU check): one
// vector holds a row's 16 lanes, or 16 columns. Rows go in groups of four, so each column
// vector's running top two is loaded and stored once per four rows.
#include <immintrin.h>

#include "fast/distance_scan.hpp"

namespace featurebooster::fast::detail {
namespace {

// GCC 12's unmasked max starts from _mm512_undefined_ps() (-Wmaybe-uninitialized, PR 105593).
constexpr __mmask16 kAll = 0xFFFF;

struct Top2 {
  __m512 best;
  __m512 second;
  __m512i best_index;
  __m512i second_index;

  // As add() in distance_scan.cpp, 16 lanes at once.
  void add(__m512 v, __m512i index) {
    const __mmask16 lt_second = _mm512_cmp_ps_mask(v, second, _CMP_LT_OQ);
    const __mmask16 lt_best = _mm512_cmp_ps_mask(v, best, _CMP_LT_OQ);
    second = _mm512_mask_mov_ps(second, lt_second, v);
    second_index = _mm512_mask_mov_epi32(second_index, lt_second, index);
    second = _mm512_mask_mov_ps(second, lt_best, best);
    second_index = _mm512_mask_mov_epi32(second_index, lt_best, best_index);
    best = _mm512_mask_mov_ps(best, lt_best, v);
    best_index = _mm512_mask_mov_epi32(best_index, lt_best, index);
  }
};

Top2 load(const float* best, const float* second, const std::uint32_t* best_index,
          const std::uint32_t* second_index) {
  return {_mm512_loadu_ps(best), _mm512_loadu_ps(second), _mm512_loadu_si512(best_index),
          _mm512_loadu_si512(second_index)};
}

void store(const Top2& t, float* best, float* second, std::uint32_t* best_index,
           std::uint32_t* second_index) {
  _mm512_storeu_ps(best, t.best);
  _mm512_storeu_ps(second, t.second);
  _mm512_storeu_si512(best_index, t.best_index);
  _mm512_storeu_si512(second_index, t.second_index);
}

template <int kRows, bool kColumns, bool kScaled>
void scan_rows(const DistanceTile& t, int r0) {
  Top2 rows[kRows];
  __m512 norm[kRows];
  __m512 scale[kRows];
  __m512i row_index[kRows];
  const float* products[kRows];
  for (int k = 0; k < kRows; ++k) {
    LaneTop2& lt = t.row_top[r0 + k];
    rows[k] = load(lt.best, lt.second, lt.best_index, lt.second_index);
    norm[k] = _mm512_set1_ps(t.row_norms[r0 + k]);
    if constexpr (kScaled) scale[k] = _mm512_set1_ps(t.row_scales[r0 + k]);
    row_index[k] = _mm512_set1_epi32(static_cast<int>(t.first_row + r0 + k));
    products[k] = t.products + static_cast<std::ptrdiff_t>(r0 + k) * t.stride;
  }
  const ColumnTop2& c = t.columns;
  __m512i index =
      _mm512_add_epi32(_mm512_set1_epi32(static_cast<int>(t.first_col)),
                       _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
  const __m512i step = _mm512_set1_epi32(kScanLanes);
  const __m512 zero = _mm512_setzero_ps();
  for (int j = 0; j < t.cols; j += kScanLanes, index = _mm512_add_epi32(index, step)) {
    const __m512 col_norm = _mm512_loadu_ps(t.col_norms + j);
    __m512 col_scale{};
    if constexpr (kScaled) col_scale = _mm512_loadu_ps(t.col_scales + j);
    Top2 column{};
    if constexpr (kColumns) {
      column = load(c.best + j, c.second + j, c.best_index + j, c.second_index + j);
    }
#pragma GCC unroll 4
    for (int k = 0; k < kRows; ++k) {
      __m512 p = _mm512_loadu_ps(products[k] + j);
      if constexpr (kScaled) p = _mm512_mul_ps(p, _mm512_mul_ps(scale[k], col_scale));
      const __m512 v = _mm512_maskz_max_ps(
          kAll, _mm512_sub_ps(_mm512_add_ps(norm[k], col_norm), _mm512_add_ps(p, p)), zero);
      rows[k].add(v, index);
      if constexpr (kColumns) column.add(v, row_index[k]);
    }
    if constexpr (kColumns) {
      store(column, c.best + j, c.second + j, c.best_index + j, c.second_index + j);
    }
  }
  for (int k = 0; k < kRows; ++k) {
    LaneTop2& lt = t.row_top[r0 + k];
    store(rows[k], lt.best, lt.second, lt.best_index, lt.second_index);
  }
}

struct Avx512 {
  template <bool kColumns, bool kScaled>
  static void run(const DistanceTile& t) {
    int r = 0;
    for (; r + 4 <= t.rows; r += 4) scan_rows<4, kColumns, kScaled>(t, r);
    for (; r < t.rows; ++r) scan_rows<1, kColumns, kScaled>(t, r);
  }
};

}  // namespace

void scan_distances_avx512(const DistanceTile& tile) { run_scan<Avx512>(tile); }

}  // namespace featurebooster::fast::detail
