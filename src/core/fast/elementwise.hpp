#pragma once

#include <cstddef>

#include "fast/kernels.hpp"

namespace featurebooster::fast {

// e^x for n floats in place, by the same range reduction and degree-6 polynomial on every ISA
// (relative error below 3e-7; inputs clamped to [-87, 88] so results stay finite and normal).
// std::exp costs ~20x more and the engine evaluates ~N x D of them per attention layer.
void exp_in_place(Isa isa, float* x, std::size_t n);

// The per-row steps of the network around its products, one SIMD pass each (the portable
// loops compile to 4-wide SSE2 and were 10-15 % of a boost). Rows are d floats, contiguous.
struct RowSteps {
  // x = (x - mean) / sqrt(var + eps) * gamma + beta, per row.
  static void layer_norm(Isa isa, float* x, int rows, int d, const float* gamma, const float* beta,
                         float eps);
  // A tile's share of the AFT pool: per channel the largest key, and over the rows
  // sum = sum of e^(k - largest), acc = sum of e^(k - largest) * v. k and v rows are `stride`
  // floats apart (they may sit side by side in one fused query/key/value output).
  static void pool(Isa isa, const float* k, const float* v, int rows, int d, int stride,
                   float* largest, float* sum, float* acc);
  // Each row divided by max(|row|, 1e-12), as torch.nn.functional.normalize (all ISAs: scalar).
  static void l2_normalize(float* x, int rows, int d);
  // out[r, c] = 1 / (1 + e^-x[r, c]) for rows of d floats: x's rows `stride` floats apart (the
  // queries inside the fused query/key/value output), out's contiguous; out may be x when
  // stride == d.
  static void sigmoid(Isa isa, const float* x, int stride, int rows, int d, float* out);
  // tanh of n floats in place: 1 - 2 / (e^2|y| + 1) with y's sign, and |y| - |y|^3 / 3 below
  // 1e-3 where that cancels.
  static void tanh(Isa isa, float* y, std::size_t n);
};

namespace detail {
void exp_in_place_avx2(float* x, std::size_t n);
void exp_in_place_avx512(float* x, std::size_t n);
void layer_norm_avx2(float* x, int rows, int d, const float* gamma, const float* beta, float eps);
void layer_norm_avx512(float* x, int rows, int d, const float* gamma, const float* beta, float eps);
void pool_avx2(const float* k, const float* v, int rows, int d, int stride, float* largest,
               float* sum, float* acc);
void pool_avx512(const float* k, const float* v, int rows, int d, int stride, float* largest,
                 float* sum, float* acc);
void sigmoid_avx2(const float* x, int stride, int rows, int d, float* out);
void sigmoid_avx512(const float* x, int stride, int rows, int d, float* out);
void tanh_avx2(float* y, std::size_t n);
void tanh_avx512(float* y, std::size_t n);
}  // namespace detail

}  // namespace featurebooster::fast
