// Portable kernels (baseline x86-64, auto-vectorised): the fallback, and the reference for the
// bf16 / int8 rounding rules that the SIMD kernels follow.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fast/kernels_internal.hpp"

namespace featurebooster::fast::detail {
namespace {

// Columns per block: one weight panel, a multiple of every out_padded, in registers.
constexpr int kCols = kPanel;

// y = act(acc) (+ residual) for one row block; reads residual before writing y (may alias).
void store(const LinearArgs& a, int row, int col, int out, const float* acc) {
  float* y = a.y + static_cast<std::ptrdiff_t>(row) * a.y_stride + col;
  const float* res = a.residual
                         ? a.residual + static_cast<std::ptrdiff_t>(row) * a.residual_stride + col
                         : nullptr;
  const int n = out - col < kCols ? out - col : kCols;
  for (int j = 0; j < n; ++j) {
    float v = acc[j];
    if (a.relu && v < 0.0F) v = 0.0F;
    if (res) v += res[j];
    y[j] = v;
  }
}

const float* x_row(const LinearArgs& a, int row) {
  return a.x + static_cast<std::ptrdiff_t>(row) * a.x_stride;
}

void linear_f32(const PackedLinear& w, const LinearArgs& a) {
  for (int r = 0; r < a.rows; ++r) {
    const float* x = x_row(a, r);
    for (int col = 0; col < w.out; col += kCols) {
      float acc[kCols];
      for (int j = 0; j < kCols; ++j) acc[j] = w.bias[col + j];
      for (int k = 0; k < w.in; ++k) {
        const float* wk = w.f32.data() + panel_index(w.in, col, k, 1);
        for (int j = 0; j < kCols; ++j) acc[j] += x[k] * wk[j];
      }
      store(a, r, col, w.out, acc);
    }
  }
}

void linear_bf16(const PackedLinear& w, const LinearArgs& a) {
  std::vector<float> xb(w.in_padded, 0.0F);  // the row rounded to bf16, zero padded
  for (int r = 0; r < a.rows; ++r) {
    const float* x = x_row(a, r);
    for (int k = 0; k < w.in; ++k) xb[k] = from_bf16(to_bf16(x[k]));
    for (int col = 0; col < w.out; col += kCols) {
      float acc[kCols];
      for (int j = 0; j < kCols; ++j) acc[j] = w.bias[col + j];
      for (int k = 0; k < w.in_padded; k += 2) {
        const std::uint16_t* wk = w.bf16.data() + panel_index(w.in_padded / 2, col, k / 2, 2);
        for (std::ptrdiff_t j = 0; j < kCols; ++j) {
          acc[j] += xb[k] * from_bf16(wk[2 * j]) + xb[k + 1] * from_bf16(wk[2 * j + 1]);
        }
      }
      store(a, r, col, w.out, acc);
    }
  }
}

void linear_int8(const PackedLinear& w, const LinearArgs& a) {
  std::vector<std::int32_t> q(w.in_padded, 128);  // the quantised row, padded with 0 (+128)
  for (int r = 0; r < a.rows; ++r) {
    const float* x = x_row(a, r);
    const float scale = int8_row_scale(x, w.in);
    const float inverse = 1.0F / scale;
    for (int k = 0; k < w.in; ++k) q[k] = int8_quantise(x[k], inverse);
    for (int col = 0; col < w.out; col += kCols) {
      std::int32_t iacc[kCols] = {};
      for (int k = 0; k < w.in_padded; ++k) {
        const std::int8_t* wk = w.i8.data() + panel_index(w.in_padded / 4, col, k / 4, 4) + k % 4;
        for (std::ptrdiff_t j = 0; j < kCols; ++j) iacc[j] += q[k] * wk[4 * j];
      }
      float acc[kCols];
      for (int j = 0; j < kCols; ++j) {
        const int o = col + j;
        const auto centred = static_cast<float>(iacc[j] - 128 * w.column_sum[o]);
        acc[j] = centred * (scale * w.scale[o]) + w.bias[o];
      }
      store(a, r, col, w.out, acc);
    }
  }
}

}  // namespace

void linear_generic(const PackedLinear& w, const LinearArgs& args) {
  switch (w.precision) {
    case Precision::kFloat32:
      linear_f32(w, args);
      break;
    case Precision::kBFloat16:
      linear_bf16(w, args);
      break;
    case Precision::kInt8:
      linear_int8(w, args);
      break;
  }
}

}  // namespace featurebooster::fast::detail
