// Compiled with -mavx512f; called only when the CPU has it.
#include <immintrin.h>

#include "fast/elementwise.hpp"
#include "fast/exp_polynomial.hpp"

namespace featurebooster::fast::detail {
namespace {

// Zero-masked forms with every lane on: the unmasked ones start from _mm512_undefined_*(), which
// trips GCC 12's -Wmaybe-uninitialized (GCC PR 105593).
constexpr __mmask16 kAll = 0xFFFF;

__m512 exp16(__m512 v) {
  namespace c = exp_constants;
  const __m512 x = _mm512_maskz_min_ps(kAll, _mm512_maskz_max_ps(kAll, v, _mm512_set1_ps(c::kMin)),
                                       _mm512_set1_ps(c::kMax));
  const __m512 n = _mm512_maskz_roundscale_ps(
      kAll, _mm512_fmadd_ps(x, _mm512_set1_ps(c::kLog2e), _mm512_set1_ps(0.5F)),
      _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(c::kLn2High), x);
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(c::kLn2Low), r);
  __m512 p = _mm512_fmadd_ps(r, _mm512_set1_ps(c::kC6), _mm512_set1_ps(c::kC5));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c::kC4));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c::kC3));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c::kC2));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0F));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0F));
  const __m512i e = _mm512_maskz_slli_epi32(
      kAll, _mm512_add_epi32(_mm512_maskz_cvtps_epi32(kAll, n), _mm512_set1_epi32(127)), 23);
  return _mm512_mul_ps(p, _mm512_castsi512_ps(e));
}

}  // namespace

void exp_in_place_avx512(float* x, std::size_t n) {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(x + i, exp16(_mm512_loadu_ps(x + i)));
  if (i == n) return;
  const auto mask = static_cast<__mmask16>((1U << (n - i)) - 1U);
  _mm512_mask_storeu_ps(x + i, mask, exp16(_mm512_maskz_loadu_ps(mask, x + i)));
}

}  // namespace featurebooster::fast::detail
