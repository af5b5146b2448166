#include "fast/elementwise.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "fast/exp_polynomial.hpp"

namespace featurebooster::fast {
namespace {

float exp_scalar(float v) {
  namespace c = exp_constants;
  const float x = std::min(std::max(v, c::kMin), c::kMax);
  const float n = std::floor(x * c::kLog2e + 0.5F);
  const float r = x - n * c::kLn2High - n * c::kLn2Low;
  const float p =
      1.0F + r * (1.0F + r * (c::kC2 + r * (c::kC3 + r * (c::kC4 + r * (c::kC5 + r * c::kC6)))));
  // 2^n built in the exponent field.
  const auto bits = static_cast<std::uint32_t>(static_cast<std::int32_t>(n) + 127) << 23U;
  float scale = 0.0F;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

// The sum of f(x[i]) in 16 running sums: one chain of n dependent float additions is not
// vectorised (its order is fixed without -ffast-math).
template <typename F>
float sum_of(const float* x, int n, F f) {
  constexpr int kWays = 16;
  float part[kWays] = {};
  int i = 0;
  for (; i + kWays <= n; i += kWays) {
    for (int j = 0; j < kWays; ++j) part[j] += f(x[i + j]);
  }
  for (; i < n; ++i) part[0] += f(x[i]);
  float total = 0.0F;
  for (float p : part) total += p;
  return total;
}

}  // namespace

void exp_in_place(Isa isa, float* x, std::size_t n) {
  switch (isa) {
    case Isa::kAvx512:
      detail::exp_in_place_avx512(x, n);
      return;
    case Isa::kAvx2:
      detail::exp_in_place_avx2(x, n);
      return;
    case Isa::kGeneric:
      break;
  }
  for (std::size_t i = 0; i < n; ++i) x[i] = exp_scalar(x[i]);
}

void RowSteps::layer_norm(Isa isa, float* x, int rows, int d, const float* gamma, const float* beta,
                          float eps) {
  switch (isa) {
    case Isa::kAvx512:
      detail::layer_norm_avx512(x, rows, d, gamma, beta, eps);
      return;
    case Isa::kAvx2:
      detail::layer_norm_avx2(x, rows, d, gamma, beta, eps);
      return;
    case Isa::kGeneric:
      break;
  }
  for (int r = 0; r < rows; ++r) {
    float* row = x + static_cast<std::ptrdiff_t>(r) * d;
    const float mean = sum_of(row, d, [](float v) { return v; }) / static_cast<float>(d);
    for (int c = 0; c < d; ++c) row[c] -= mean;
    const float var = sum_of(row, d, [](float v) { return v * v; }) / static_cast<float>(d);
    const float inv = 1.0F / std::sqrt(var + eps);
    for (int c = 0; c < d; ++c) row[c] = row[c] * inv * gamma[c] + beta[c];
  }
}

void RowSteps::pool(Isa isa, const float* k, const float* v, int rows, int d, int stride,
                    float* largest, float* sum, float* acc) {
  switch (isa) {
    case Isa::kAvx512:
      detail::pool_avx512(k, v, rows, d, stride, largest, sum, acc);
      return;
    case Isa::kAvx2:
      detail::pool_avx2(k, v, rows, d, stride, largest, sum, acc);
      return;
    case Isa::kGeneric:
      break;
  }
  const auto at = [stride](int r, int c) { return static_cast<std::ptrdiff_t>(r) * stride + c; };
  std::fill(largest, largest + d, -std::numeric_limits<float>::infinity());
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < d; ++c) largest[c] = std::max(largest[c], k[at(r, c)]);
  std::fill(sum, sum + d, 0.0F);
  std::fill(acc, acc + d, 0.0F);
  thread_local std::vector<float> e;  // one row of e^(k - largest), reused across calls
  e.resize(static_cast<std::size_t>(d));
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < d; ++c) e[c] = k[at(r, c)] - largest[c];
    exp_in_place(isa, e.data(), e.size());
    for (int c = 0; c < d; ++c) {
      sum[c] += e[c];
      acc[c] += e[c] * v[at(r, c)];
    }
  }
}

void RowSteps::l2_normalize(float* x, int rows, int d) {
  for (int r = 0; r < rows; ++r) {
    float* row = x + static_cast<std::ptrdiff_t>(r) * d;
    const float norm = sum_of(row, d, [](float v) { return v * v; });
    const float inv = 1.0F / std::max(std::sqrt(norm), 1e-12F);
    for (int c = 0; c < d; ++c) row[c] *= inv;
  }
}

void RowSteps::sigmoid(Isa isa, const float* x, int stride, int rows, int d, float* out) {
  switch (isa) {
    case Isa::kAvx512:
      detail::sigmoid_avx512(x, stride, rows, d, out);
      return;
    case Isa::kAvx2:
      detail::sigmoid_avx2(x, stride, rows, d, out);
      return;
    case Isa::kGeneric:
      break;
  }
  for (int r = 0; r < rows; ++r) {
    const float* in = x + static_cast<std::ptrdiff_t>(r) * stride;
    float* y = out + static_cast<std::ptrdiff_t>(r) * d;
    for (int c = 0; c < d; ++c) y[c] = -in[c];
    exp_in_place(isa, y, static_cast<std::size_t>(d));
    for (int c = 0; c < d; ++c) y[c] = 1.0F / (1.0F + y[c]);
  }
}

void RowSteps::tanh(Isa isa, float* y, std::size_t n) {
  switch (isa) {
    case Isa::kAvx512:
      detail::tanh_avx512(y, n);
      return;
    case Isa::kAvx2:
      detail::tanh_avx2(y, n);
      return;
    case Isa::kGeneric:
      break;
  }
  for (std::size_t i = 0; i < n; ++i) {
    const float a = std::abs(y[i]);
    const float t =
        a < 1e-3F ? a - a * a * a * (1.0F / 3.0F) : 1.0F - 2.0F / (exp_scalar(2.0F * a) + 1.0F);
    y[i] = std::copysign(t, y[i]);
  }
}

}  // namespace featurebooster::fast
