#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "fast/kernels.hpp"

// Shared between the per-ISA kernel files: the call arguments, and the scalar rounding rules
// that the SIMD versions reproduce exactly (bf16 conversion, int8 activation quantisation).
namespace featurebooster::fast::detail {

struct LinearArgs {
  const float* x = nullptr;
  int rows = 0;
  int x_stride = 0;
  float* y = nullptr;
  int y_stride = 0;
  bool relu = false;
  const float* residual = nullptr;  // may equal y
  int residual_stride = 0;
  const AftOutputs* aft = nullptr;  // linear_aft(): y and residual unused
  int aft_d = 0;
  bool bytes = false;  // linear_bytes(): int8 weights from pack_bytes(), x of bytes
};

// Each expects rows > 0 and a precision that precision_supported() accepts for its ISA.
void linear_generic(const PackedLinear& w, const LinearArgs& args);
// vnni selects AVX-VNNI for int8; without it int8 uses an exact 16-bit madd emulation.
void linear_avx2(const PackedLinear& w, const LinearArgs& args, bool vnni);
void linear_avx512(const PackedLinear& w, const LinearArgs& args);

inline std::uint32_t float_bits(float value) {
  std::uint32_t bits = 0;
  std::memcpy(&bits, &value, sizeof bits);
  return bits;
}

inline float bits_float(std::uint32_t bits) {
  float value = 0.0F;
  std::memcpy(&value, &bits, sizeof value);
  return value;
}

// Round to nearest even, as vcvtne2ps2bf16 does (NaN stays a quiet NaN).
inline std::uint16_t to_bf16(float value) {
  const std::uint32_t bits = float_bits(value);
  if (std::isnan(value)) return static_cast<std::uint16_t>((bits >> 16) | 0x40U);
  const std::uint32_t rounded = bits + 0x7FFFU + ((bits >> 16) & 1U);
  return static_cast<std::uint16_t>(rounded >> 16);
}

inline float from_bf16(std::uint16_t value) { return bits_float(std::uint32_t{value} << 16); }

// Per-row activation scale: max |x| / 127, or 1 for an all-zero row.
inline float int8_row_scale(const float* x, int n) {
  float max_abs = 0.0F;
  for (int k = 0; k < n; ++k) max_abs = std::max(max_abs, std::fabs(x[k]));
  return max_abs > 0.0F ? max_abs / 127.0F : 1.0F;
}

// q = round_to_nearest_even(x * (1 / scale)) + 128: a product by the float reciprocal (a
// division per value cost more than the int8 products), the same on every ISA bit for bit.
inline std::uint8_t int8_quantise(float x, float inverse_scale) {
  const long q = std::lrint(x * inverse_scale);
  return static_cast<std::uint8_t>(std::clamp(q, -127L, 127L) + 128);
}

// Where input group g of output column col starts, in panels of `groups` groups of `group`
// values each (PackedLinear's layout).
inline std::size_t panel_index(int groups, int col, int g, int group) {
  return ((static_cast<std::size_t>(col / kPanel) * groups + g) * kPanel + col % kPanel) * group;
}

inline int round_up(int value, int multiple) {
  return (value + multiple - 1) / multiple * multiple;
}

}  // namespace featurebooster::fast::detail
