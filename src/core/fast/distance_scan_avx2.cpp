// scan_distances() for AVX2 (compiled with -mavx2, called only after a CPU check). A row's 16
// lanes are two halves of 8 that never meet (lane l sees columns j = l mod 16), so each row is
// scanned twice, once per half, and its top two of a half fit in four registers.
#include <immintrin.h>

#include "fast/distance_scan.hpp"

namespace featurebooster::fast::detail {
namespace {

constexpr int kHalf = 8;

struct Top2 {
  __m256 best;
  __m256 second;
  __m256 best_index;  // uint32 indices, blended as floats
  __m256 second_index;

  // As add() in distance_scan.cpp, 8 lanes at once.
  void add(__m256 v, __m256 index) {
    const __m256 lt_second = _mm256_cmp_ps(v, second, _CMP_LT_OQ);
    const __m256 lt_best = _mm256_cmp_ps(v, best, _CMP_LT_OQ);
    second = _mm256_blendv_ps(second, v, lt_second);
    second_index = _mm256_blendv_ps(second_index, index, lt_second);
    second = _mm256_blendv_ps(second, best, lt_best);
    second_index = _mm256_blendv_ps(second_index, best_index, lt_best);
    best = _mm256_blendv_ps(best, v, lt_best);
    best_index = _mm256_blendv_ps(best_index, index, lt_best);
  }
};

__m256 load_index(const std::uint32_t* p) {
  return _mm256_castsi256_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
}
void store_index(std::uint32_t* p, __m256 v) {
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), _mm256_castps_si256(v));
}

Top2 load(const float* best, const float* second, const std::uint32_t* best_index,
          const std::uint32_t* second_index) {
  return {_mm256_loadu_ps(best), _mm256_loadu_ps(second), load_index(best_index),
          load_index(second_index)};
}

void store(const Top2& t, float* best, float* second, std::uint32_t* best_index,
           std::uint32_t* second_index) {
  _mm256_storeu_ps(best, t.best);
  _mm256_storeu_ps(second, t.second);
  store_index(best_index, t.best_index);
  store_index(second_index, t.second_index);
}

template <bool kColumns, bool kScaled>
void scan_half(const DistanceTile& t, int r, int half) {
  LaneTop2& lt = t.row_top[r];
  const int h = half * kHalf;
  Top2 row = load(lt.best + h, lt.second + h, lt.best_index + h, lt.second_index + h);
  const __m256 norm = _mm256_set1_ps(t.row_norms[r]);
  const __m256 scale = _mm256_set1_ps(kScaled ? t.row_scales[r] : 1.0F);
  const __m256 row_index =
      _mm256_castsi256_ps(_mm256_set1_epi32(static_cast<int>(t.first_row + r)));
  const float* products = t.products + static_cast<std::ptrdiff_t>(r) * t.stride;
  const ColumnTop2& c = t.columns;
  __m256i index = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(t.first_col + h)),
                                   _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  const __m256i step = _mm256_set1_epi32(kScanLanes);
  const __m256 zero = _mm256_setzero_ps();
  for (int j = h; j < t.cols; j += kScanLanes, index = _mm256_add_epi32(index, step)) {
    __m256 p = _mm256_loadu_ps(products + j);
    if constexpr (kScaled)
      p = _mm256_mul_ps(p, _mm256_mul_ps(scale, _mm256_loadu_ps(t.col_scales + j)));
    // As squared_distance(); vmaxps returns its second operand for NaN, never seen here.
    const __m256 v = _mm256_max_ps(
        _mm256_sub_ps(_mm256_add_ps(norm, _mm256_loadu_ps(t.col_norms + j)), _mm256_add_ps(p, p)),
        zero);
    row.add(v, _mm256_castsi256_ps(index));
    if constexpr (kColumns) {
      Top2 column = load(c.best + j, c.second + j, c.best_index + j, c.second_index + j);
      column.add(v, row_index);
      store(column, c.best + j, c.second + j, c.best_index + j, c.second_index + j);
    }
  }
  store(row, lt.best + h, lt.second + h, lt.best_index + h, lt.second_index + h);
}

struct Avx2 {
  template <bool kColumns, bool kScaled>
  static void run(const DistanceTile& t) {
    for (int r = 0; r < t.rows; ++r) {
      scan_half<kColumns, kScaled>(t, r, 0);
      scan_half<kColumns, kScaled>(t, r, 1);
    }
  }
};

}  // namespace

void scan_distances_avx2(const DistanceTile& tile) { run_scan<Avx2>(tile); }

}  // namespace featurebooster::fast::detail
