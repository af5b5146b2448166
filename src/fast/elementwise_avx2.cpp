// Compiled with -mavx2 -mfma; called only when the CPU has them.
#include <immintrin.h>

#include "fast/elementwise.hpp"
#include "fast/exp_polynomial.hpp"

namespace featurebooster::fast::detail {
namespace {

__m256 exp8(__m256 v) {
  namespace c = exp_constants;
  const __m256 x =
      _mm256_min_ps(_mm256_max_ps(v, _mm256_set1_ps(c::kMin)), _mm256_set1_ps(c::kMax));
  const __m256 n =
      _mm256_floor_ps(_mm256_fmadd_ps(x, _mm256_set1_ps(c::kLog2e), _mm256_set1_ps(0.5F)));
  __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(c::kLn2High), x);
  r = _mm256_fnmadd_ps(n, _mm256_set1_ps(c::kLn2Low), r);
  __m256 p = _mm256_fmadd_ps(r, _mm256_set1_ps(c::kC6), _mm256_set1_ps(c::kC5));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c::kC4));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c::kC3));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c::kC2));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0F));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0F));
  const __m256i e =
      _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(e));
}

}  // namespace

void exp_in_place_avx2(float* x, std::size_t n) {
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(x + i, exp8(_mm256_loadu_ps(x + i)));
  if (i == n) return;
  alignas(32) float tail[8] = {};
  for (std::size_t k = i; k < n; ++k) tail[k - i] = x[k];
  _mm256_store_ps(tail, exp8(_mm256_load_ps(tail)));
  for (std::size_t k = i; k < n; ++k) x[k] = tail[k - i];
}

}  // namespace featurebooster::fast::detail
