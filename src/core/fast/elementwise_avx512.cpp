// Compiled with -mavx512f; called only when the CPU has it.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "fast/elementwise.hpp"
#include "fast/exp_avx512.hpp"

namespace featurebooster::fast::detail {
namespace {

// Zero-masked forms with every lane on: the unmasked ones start from _mm512_undefined_*(), which
// trips GCC 12's -Wmaybe-uninitialized (GCC PR 105593).
constexpr __mmask16 kAll = 0xFFFF;

// 1 / x for x >= 1 (tanh's 1 + e^2|y|; the sigmoid divides, to stay with the reference): the 14-bit
// estimate and one Newton step, within an ulp or two of the division and several times its
// throughput.
__m512 reciprocal(__m512 x) {
  const __m512 r = _mm512_maskz_rcp14_ps(kAll, x);
  return _mm512_mul_ps(r, _mm512_fnmadd_ps(x, r, _mm512_set1_ps(2.0F)));
}

// Lane r of the result: the sum of v[r]'s 16 lanes. Pairs, then quads of vectors are added
// within 128-bit blocks, then the blocks across; zero-masked forms for the reason above.
__m512 sum_rows(const __m512 (&v)[16]) {
  __m512 pairs[8];
  for (std::size_t i = 0; i < 8; ++i) {
    pairs[i] = _mm512_add_ps(_mm512_maskz_unpacklo_ps(kAll, v[2 * i], v[2 * i + 1]),
                             _mm512_maskz_unpackhi_ps(kAll, v[2 * i], v[2 * i + 1]));
  }
  __m512 quads[4];
  for (std::size_t i = 0; i < 4; ++i) {
    const __m512 a = pairs[2 * i];
    const __m512 b = pairs[2 * i + 1];
    quads[i] = _mm512_add_ps(_mm512_maskz_shuffle_ps(kAll, a, b, _MM_SHUFFLE(1, 0, 1, 0)),
                             _mm512_maskz_shuffle_ps(kAll, a, b, _MM_SHUFFLE(3, 2, 3, 2)));
  }
  const auto halves = [](__m512 a, __m512 b) {
    return _mm512_add_ps(_mm512_maskz_shuffle_f32x4(kAll, a, b, _MM_SHUFFLE(1, 0, 1, 0)),
                         _mm512_maskz_shuffle_f32x4(kAll, a, b, _MM_SHUFFLE(3, 2, 3, 2)));
  };
  const __m512 low = halves(quads[0], quads[1]);
  const __m512 high = halves(quads[2], quads[3]);
  return _mm512_add_ps(_mm512_maskz_shuffle_f32x4(kAll, low, high, _MM_SHUFFLE(2, 0, 2, 0)),
                       _mm512_maskz_shuffle_f32x4(kAll, low, high, _MM_SHUFFLE(3, 1, 3, 1)));
}

__mmask16 lanes(int n) { return n >= 16 ? 0xFFFF : static_cast<__mmask16>((1U << n) - 1U); }

}  // namespace

void exp_in_place_avx512(float* x, std::size_t n) {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(x + i, exp16(_mm512_loadu_ps(x + i)));
  if (i == n) return;
  const __mmask16 mask = lanes(static_cast<int>(n - i));
  _mm512_mask_storeu_ps(x + i, mask, exp16(_mm512_maskz_loadu_ps(mask, x + i)));
}

// Layer norms run over blocks of 16 rows: the 16 rows' lane sums are reduced into one vector
// (lane r: row r's sum), so the mean, the variance and 1/sqrt(var + eps) are one vector step per
// block. Row by row, the two horizontal sums and the scalar square root and division were
// dependent chains that left a layer norm at ~120 cycles per 128-float row.
void layer_norm_avx512(float* x, int rows, int d, const float* gamma, const float* beta,
                       float eps) {
  const __m512 width = _mm512_set1_ps(static_cast<float>(d));
  alignas(64) float mean[16];
  alignas(64) float inv[16];
  for (int r0 = 0; r0 < rows; r0 += 16) {
    const int block = std::min(16, rows - r0);
    float* first = x + static_cast<std::ptrdiff_t>(r0) * d;
    const auto row = [&](int r) { return first + static_cast<std::ptrdiff_t>(r) * d; };
    __m512 part[16];
    for (int r = 0; r < 16; ++r) {
      __m512 total = _mm512_setzero_ps();  // in a register: part[] may live in memory
      for (int c = 0; r < block && c < d; c += 16)
        total = _mm512_add_ps(total, _mm512_maskz_loadu_ps(lanes(d - c), row(r) + c));
      part[r] = total;
    }
    _mm512_store_ps(mean, _mm512_div_ps(sum_rows(part), width));
    for (int r = 0; r < 16; ++r) {
      const __m512 m = _mm512_set1_ps(mean[r]);
      __m512 squares = _mm512_setzero_ps();
      for (int c = 0; r < block && c < d; c += 16) {
        const __mmask16 k = lanes(d - c);
        const __m512 v = _mm512_maskz_sub_ps(k, _mm512_maskz_loadu_ps(k, row(r) + c), m);
        squares = _mm512_fmadd_ps(v, v, squares);
      }
      part[r] = squares;
    }
    const __m512 var = _mm512_div_ps(sum_rows(part), width);
    _mm512_store_ps(
        inv, _mm512_div_ps(_mm512_set1_ps(1.0F),
                           _mm512_maskz_sqrt_ps(kAll, _mm512_add_ps(var, _mm512_set1_ps(eps)))));
    for (int r = 0; r < block; ++r) {
      const __m512 m = _mm512_set1_ps(mean[r]);
      const __m512 scale = _mm512_set1_ps(inv[r]);
      for (int c = 0; c < d; c += 16) {
        const __mmask16 k = lanes(d - c);
        const __m512 v =
            _mm512_mul_ps(_mm512_sub_ps(_mm512_maskz_loadu_ps(k, row(r) + c), m), scale);
        _mm512_mask_storeu_ps(row(r) + c, k,
                              _mm512_fmadd_ps(v, _mm512_maskz_loadu_ps(k, gamma + c),
                                              _mm512_maskz_loadu_ps(k, beta + c)));
      }
    }
  }
}

void pool_avx512(const float* k, const float* v, int rows, int d, int stride, float* largest,
                 float* sum, float* acc) {
  for (int c = 0; c < d; c += 16) {
    const __mmask16 m = lanes(d - c);
    __m512 top = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
    for (int r = 0; r < rows; ++r) {
      top = _mm512_maskz_max_ps(
          kAll, top, _mm512_maskz_loadu_ps(m, k + static_cast<std::ptrdiff_t>(r) * stride + c));
    }
    __m512 s = _mm512_setzero_ps();
    __m512 a = _mm512_setzero_ps();
    for (int r = 0; r < rows; ++r) {
      const std::ptrdiff_t i = static_cast<std::ptrdiff_t>(r) * stride + c;
      const __m512 e = exp16(_mm512_sub_ps(_mm512_maskz_loadu_ps(m, k + i), top));
      s = _mm512_add_ps(s, e);
      a = _mm512_fmadd_ps(e, _mm512_maskz_loadu_ps(m, v + i), a);
    }
    _mm512_mask_storeu_ps(largest + c, m, top);
    _mm512_mask_storeu_ps(sum + c, m, s);
    _mm512_mask_storeu_ps(acc + c, m, a);
  }
}

void sigmoid_avx512(const float* x, int stride, int rows, int d, float* out) {
  const __m512 one = _mm512_set1_ps(1.0F);
  for (int r = 0; r < rows; ++r) {
    const float* in = x + static_cast<std::ptrdiff_t>(r) * stride;
    float* y = out + static_cast<std::ptrdiff_t>(r) * d;
    for (int c = 0; c < d; c += 16) {
      const __mmask16 m = lanes(d - c);
      const __m512 e = exp16(_mm512_sub_ps(_mm512_setzero_ps(), _mm512_maskz_loadu_ps(m, in + c)));
      _mm512_mask_storeu_ps(y + c, m, _mm512_div_ps(one, _mm512_add_ps(one, e)));
    }
  }
}

void tanh_avx512(float* y, std::size_t n) {
  const __m512 one = _mm512_set1_ps(1.0F);
  const __m512i sign = _mm512_set1_epi32(static_cast<int>(0x80000000U));
  for (std::size_t i = 0; i < n; i += 16) {
    const __mmask16 m = lanes(static_cast<int>(std::min<std::size_t>(n - i, 16)));
    const __m512 v = _mm512_maskz_loadu_ps(m, y + i);
    const __m512i bits = _mm512_castps_si512(v);
    const __m512 a = _mm512_castsi512_ps(_mm512_maskz_andnot_epi32(kAll, sign, bits));
    const __m512 e = exp16(_mm512_add_ps(a, a));
    const __m512 r = reciprocal(_mm512_add_ps(e, one));
    const __m512 far = _mm512_sub_ps(one, _mm512_add_ps(r, r));
    const __m512 near =
        _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(a, a), a), _mm512_set1_ps(1.0F / 3.0F), a);
    const __mmask16 small = _mm512_cmp_ps_mask(a, _mm512_set1_ps(1e-3F), _CMP_LT_OQ);
    const __m512 t = _mm512_mask_blend_ps(small, far, near);
    _mm512_mask_storeu_ps(
        y + i, m,
        _mm512_castsi512_ps(_mm512_maskz_or_epi32(kAll, _mm512_castps_si512(t),
                                                  _mm512_maskz_and_epi32(kAll, sign, bits))));
  }
}

}  // namespace featurebooster::fast::detail
