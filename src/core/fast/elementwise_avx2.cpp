// Compiled with -mavx2 -mfma; called only when the CPU has them.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "fast/elementwise.hpp"
#include "fast/exp_polynomial.hpp"

namespace featurebooster::fast::detail {
namespace {

__m256 exp8(__m256 v) {
  namespace c = exp_constants;
  // NaN stays NaN (MAXPS / MINPS return their second operand when one is NaN).
  const __m256 x =
      _mm256_min_ps(_mm256_set1_ps(c::kMax), _mm256_max_ps(_mm256_set1_ps(c::kMin), v));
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

// 1 / x for x >= 1 (tanh's 1 + e^2|y|; the sigmoid divides, to stay with the reference): the 12-bit
// estimate and one Newton step, within a few ulps of the division and several times its throughput.
__m256 reciprocal(__m256 x) {
  const __m256 r = _mm256_rcp_ps(x);
  return _mm256_mul_ps(r, _mm256_fnmadd_ps(x, r, _mm256_set1_ps(2.0F)));
}

// Lanes [0, n) on: maskload reads zeros and maskstore skips the others.
__m256i lanes(int n) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// Lane r of the result: the sum of v[r]'s 8 lanes (horizontal adds, then the 128-bit halves).
__m256 sum_rows(const __m256 (&v)[8]) {
  const __m256 low = _mm256_hadd_ps(_mm256_hadd_ps(v[0], v[1]), _mm256_hadd_ps(v[2], v[3]));
  const __m256 high = _mm256_hadd_ps(_mm256_hadd_ps(v[4], v[5]), _mm256_hadd_ps(v[6], v[7]));
  return _mm256_add_ps(_mm256_permute2f128_ps(low, high, 0x20),
                       _mm256_permute2f128_ps(low, high, 0x31));
}

}  // namespace

void exp_in_place_avx2(float* x, std::size_t n) {
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(x + i, exp8(_mm256_loadu_ps(x + i)));
  if (i == n) return;
  const __m256i mask = lanes(static_cast<int>(n - i));
  _mm256_maskstore_ps(x + i, mask, exp8(_mm256_maskload_ps(x + i, mask)));
}

// Blocks of 8 rows, for the reason given in the AVX-512 version.
void layer_norm_avx2(float* x, int rows, int d, const float* gamma, const float* beta, float eps) {
  const __m256 width = _mm256_set1_ps(static_cast<float>(d));
  alignas(32) float mean[8];
  alignas(32) float inv[8];
  for (int r0 = 0; r0 < rows; r0 += 8) {
    const int block = std::min(8, rows - r0);
    float* first = x + static_cast<std::ptrdiff_t>(r0) * d;
    const auto row = [&](int r) { return first + static_cast<std::ptrdiff_t>(r) * d; };
    __m256 part[8];
    for (int r = 0; r < 8; ++r) {
      __m256 total = _mm256_setzero_ps();  // in a register: part[] may live in memory
      for (int c = 0; r < block && c < d; c += 8)
        total = _mm256_add_ps(total, _mm256_maskload_ps(row(r) + c, lanes(d - c)));
      part[r] = total;
    }
    _mm256_store_ps(mean, _mm256_div_ps(sum_rows(part), width));
    for (int r = 0; r < 8; ++r) {
      const __m256 m = _mm256_set1_ps(mean[r]);
      __m256 squares = _mm256_setzero_ps();
      for (int c = 0; r < block && c < d; c += 8) {
        const __m256i k = lanes(d - c);
        const __m256 v = _mm256_and_ps(_mm256_sub_ps(_mm256_maskload_ps(row(r) + c, k), m),
                                       _mm256_castsi256_ps(k));
        squares = _mm256_fmadd_ps(v, v, squares);
      }
      part[r] = squares;
    }
    const __m256 var = _mm256_div_ps(sum_rows(part), width);
    _mm256_store_ps(inv, _mm256_div_ps(_mm256_set1_ps(1.0F),
                                       _mm256_sqrt_ps(_mm256_add_ps(var, _mm256_set1_ps(eps)))));
    for (int r = 0; r < block; ++r) {
      const __m256 m = _mm256_set1_ps(mean[r]);
      const __m256 scale = _mm256_set1_ps(inv[r]);
      for (int c = 0; c < d; c += 8) {
        const __m256i k = lanes(d - c);
        const __m256 v = _mm256_mul_ps(_mm256_sub_ps(_mm256_maskload_ps(row(r) + c, k), m), scale);
        _mm256_maskstore_ps(
            row(r) + c, k,
            _mm256_fmadd_ps(v, _mm256_maskload_ps(gamma + c, k), _mm256_maskload_ps(beta + c, k)));
      }
    }
  }
}

void pool_avx2(const float* k, const float* v, int rows, int d, int stride, float* largest,
               float* sum, float* acc) {
  for (int c = 0; c < d; c += 8) {
    const __m256i m = lanes(d - c);
    __m256 top = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
    for (int r = 0; r < rows; ++r)
      top = _mm256_max_ps(top,
                          _mm256_maskload_ps(k + static_cast<std::ptrdiff_t>(r) * stride + c, m));
    __m256 s = _mm256_setzero_ps();
    __m256 a = _mm256_setzero_ps();
    for (int r = 0; r < rows; ++r) {
      const std::ptrdiff_t i = static_cast<std::ptrdiff_t>(r) * stride + c;
      const __m256 e = exp8(_mm256_sub_ps(_mm256_maskload_ps(k + i, m), top));
      s = _mm256_add_ps(s, e);
      a = _mm256_fmadd_ps(e, _mm256_maskload_ps(v + i, m), a);
    }
    _mm256_maskstore_ps(largest + c, m, top);
    _mm256_maskstore_ps(sum + c, m, s);
    _mm256_maskstore_ps(acc + c, m, a);
  }
}

void sigmoid_avx2(const float* x, int stride, int rows, int d, float* out) {
  const __m256 one = _mm256_set1_ps(1.0F);
  for (int r = 0; r < rows; ++r) {
    const float* in = x + static_cast<std::ptrdiff_t>(r) * stride;
    float* y = out + static_cast<std::ptrdiff_t>(r) * d;
    for (int c = 0; c < d; c += 8) {
      const __m256i m = lanes(d - c);
      const __m256 e = exp8(_mm256_sub_ps(_mm256_setzero_ps(), _mm256_maskload_ps(in + c, m)));
      _mm256_maskstore_ps(y + c, m, _mm256_div_ps(one, _mm256_add_ps(one, e)));
    }
  }
}

void tanh_avx2(float* y, std::size_t n) {
  const __m256 one = _mm256_set1_ps(1.0F);
  const __m256 sign = _mm256_set1_ps(-0.0F);
  for (std::size_t i = 0; i < n; i += 8) {
    const __m256i m = lanes(static_cast<int>(std::min<std::size_t>(n - i, 8)));
    const __m256 v = _mm256_maskload_ps(y + i, m);
    const __m256 a = _mm256_andnot_ps(sign, v);
    const __m256 e = exp8(_mm256_add_ps(a, a));
    const __m256 r = reciprocal(_mm256_add_ps(e, one));
    const __m256 far = _mm256_sub_ps(one, _mm256_add_ps(r, r));
    const __m256 near =
        _mm256_fnmadd_ps(_mm256_mul_ps(_mm256_mul_ps(a, a), a), _mm256_set1_ps(1.0F / 3.0F), a);
    const __m256 small = _mm256_cmp_ps(a, _mm256_set1_ps(1e-3F), _CMP_LT_OQ);
    const __m256 t = _mm256_blendv_ps(far, near, small);
    _mm256_maskstore_ps(y + i, m, _mm256_or_ps(t, _mm256_and_ps(sign, v)));
  }
}

}  // namespace featurebooster::fast::detail
