#pragma once
// exp_in_place()'s function on 16 floats, for the files compiled with -mavx512f only.
#include <immintrin.h>

#include "fast/exp_polynomial.hpp"

namespace featurebooster::fast::detail {

// Zero-masked forms with every lane on: the unmasked ones start from _mm512_undefined_*(), which
// trips GCC 12's -Wmaybe-uninitialized (GCC PR 105593).
inline constexpr __mmask16 kAllLanes = 0xFFFF;

inline __m512 exp16(__m512 v) {
  namespace c = exp_constants;
  // MAXPS / MINPS return their second operand when one is NaN: v goes second, so a NaN (from
  // overflowing weights) stays NaN and the output check sees it, as in the generic code.
  const __m512 x = _mm512_maskz_min_ps(kAllLanes, _mm512_set1_ps(c::kMax),
                                       _mm512_maskz_max_ps(kAllLanes, _mm512_set1_ps(c::kMin), v));
  const __m512 n = _mm512_maskz_roundscale_ps(
      kAllLanes, _mm512_fmadd_ps(x, _mm512_set1_ps(c::kLog2e), _mm512_set1_ps(0.5F)),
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
      kAllLanes, _mm512_add_epi32(_mm512_maskz_cvtps_epi32(kAllLanes, n), _mm512_set1_epi32(127)),
      23);
  return _mm512_mul_ps(p, _mm512_castsi512_ps(e));
}

}  // namespace featurebooster::fast::detail
