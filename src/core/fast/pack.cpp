// Packing of torch.nn.Linear weights into the per-precision layouts of kernels.hpp.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <string>

#include "fast/kernels.hpp"
#include "fast/kernels_internal.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster::fast {
namespace {

using detail::round_up;

// The int8 kernels accumulate 255 * 127 * in in int32.
constexpr int kMaxInt8Inputs = 65536;

std::size_t index(int row, int out_padded, int col, int group) {
  return (static_cast<std::size_t>(row) * out_padded + col) * group;
}

void pack_f32(const float* weight, PackedLinear& p) {
  p.f32.assign(static_cast<std::size_t>(p.in) * p.out_padded, 0.0F);
  for (int o = 0; o < p.out; ++o) {
    for (int k = 0; k < p.in; ++k)
      p.f32[detail::panel_index(p.in, o, k, 1)] = weight[index(o, p.in, k, 1)];
  }
}

void pack_bf16(const float* weight, PackedLinear& p) {
  p.bf16.assign(static_cast<std::size_t>(p.in_padded) * p.out_padded, 0);
  for (int o = 0; o < p.out; ++o) {
    for (int k = 0; k < p.in; ++k) {
      p.bf16[detail::panel_index(p.in_padded / 2, o, k / 2, 2) + k % 2] =
          detail::to_bf16(weight[index(o, p.in, k, 1)]);
    }
  }
}

void pack_int8(const float* weight, PackedLinear& p) {
  p.i8.assign(static_cast<std::size_t>(p.in_padded) * p.out_padded, 0);
  p.scale.assign(p.out_padded, 1.0F);
  p.column_sum.assign(p.out_padded, 0);
  for (int o = 0; o < p.out; ++o) {
    const float* row = weight + index(o, p.in, 0, 1);
    float max_abs = 0.0F;
    for (int k = 0; k < p.in; ++k) max_abs = std::max(max_abs, std::fabs(row[k]));
    const float scale = max_abs > 0.0F ? max_abs / 127.0F : 1.0F;
    p.scale[o] = scale;
    for (int k = 0; k < p.in; ++k) {
      const long q = std::clamp(std::lrint(row[k] / scale), -127L, 127L);
      p.i8[detail::panel_index(p.in_padded / 4, o, k / 4, 4) + k % 4] = static_cast<std::int8_t>(q);
      p.column_sum[o] += static_cast<std::int32_t>(q);
    }
  }
}

}  // namespace

std::string isa_name(Isa isa) {
  switch (isa) {
    case Isa::kGeneric:
      return "generic";
    case Isa::kAvx2:
      return "avx2";
    case Isa::kAvx512:
      return "avx512";
  }
  return "unknown";
}

std::string precision_name(Precision precision) {
  switch (precision) {
    case Precision::kFloat32:
      return "fp32";
    case Precision::kBFloat16:
      return "bf16";
    case Precision::kInt8:
      return "int8";
  }
  return "unknown";
}

PackedLinear pack_linear(const float* weight, const float* bias, int out, int in,
                         Precision precision) {
  if (weight == nullptr || out <= 0 || in <= 0) {
    throw Error("pack_linear: need a weight of positive size, got " + std::to_string(out) + " x " +
                std::to_string(in));
  }
  if (precision == Precision::kInt8 && in > kMaxInt8Inputs) {
    throw Error("pack_linear: int8 supports at most " + std::to_string(kMaxInt8Inputs) +
                " inputs (int32 accumulation), got " + std::to_string(in));
  }
  PackedLinear p;
  p.in = in;
  p.out = out;
  p.precision = precision;
  p.out_padded = round_up(out, 16);
  p.in_padded = precision == Precision::kBFloat16 ? round_up(in, 2)
                : precision == Precision::kInt8   ? round_up(in, 4)
                                                  : in;
  p.bias.assign(p.out_padded, 0.0F);
  if (bias != nullptr) std::copy(bias, bias + out, p.bias.begin());
  switch (precision) {
    case Precision::kFloat32:
      pack_f32(weight, p);
      break;
    case Precision::kBFloat16:
      pack_bf16(weight, p);
      break;
    case Precision::kInt8:
      pack_int8(weight, p);
      break;
  }
  return p;
}

IntegerKind integer_kind(const float* values, std::size_t count) {
  // Chunks without branches inside, so that the compiler vectorises them; a float set stops
  // after its first chunk. Adding and taking away 1.5 * 2^23 rounds |v| <= 256 to an integer
  // in any rounding mode, so it tells integers apart (a conversion to int would need a branch
  // for values out of its range).
  constexpr std::size_t kChunk = 256;
  constexpr float kRound = 12582912.0F;
  IntegerKind kind;
  for (std::size_t start = 0; start < count && kind.exact_in_bf16; start += kChunk) {
    const std::size_t end = std::min(count, start + kChunk);
    // Bitwise & of ints, not &&: short circuits would be branches.
    int small_integers = 1;
    int bytes = 1;
    for (std::size_t k = start; k < end; ++k) {
      const float v = values[k];
      small_integers &=
          static_cast<int>(std::fabs(v) <= 256.0F) & static_cast<int>((v + kRound) - kRound == v);
      bytes &= static_cast<int>(v >= 0.0F) & static_cast<int>(v <= 255.0F);
    }
    kind.exact_in_bf16 = small_integers != 0;
    kind.bytes = kind.bytes && bytes != 0;
  }
  kind.bytes = kind.bytes && kind.exact_in_bf16;
  return kind;
}

PackedLinear pack_bytes(const float* weight, int out, int in) {
  if (weight == nullptr || out <= 0 || in <= 0 || in > 256) {
    throw Error("pack_bytes: need a weight of positive size with at most 256 inputs, got " +
                std::to_string(out) + " x " + std::to_string(in));
  }
  if (!integer_kind(weight, static_cast<std::size_t>(out) * static_cast<std::size_t>(in)).bytes) {
    throw Error("pack_bytes: every value must be an integer in [0, 255]");
  }
  PackedLinear p;
  p.in = in;
  p.out = out;
  p.precision = Precision::kInt8;
  p.out_padded = round_up(out, 16);
  p.in_padded = round_up(in, 4);
  p.bias.assign(p.out_padded, 0.0F);
  p.scale.assign(p.out_padded, 1.0F);
  p.column_sum.assign(p.out_padded, 0);
  p.i8.assign(static_cast<std::size_t>(p.in_padded) * p.out_padded, 0);
  for (int o = 0; o < out; ++o) {
    for (int k = 0; k < in; ++k) {
      const float v = weight[index(o, in, k, 1)];
      p.i8[detail::panel_index(p.in_padded / 4, o, k / 4, 4) + k % 4] =
          static_cast<std::int8_t>(static_cast<int>(v) - 128);
    }
  }
  return p;
}

void scale_inputs(const PackedLinear& w, const float* scale, PackedLinear& out) {
  if (w.precision != Precision::kFloat32) throw Error("scale_inputs: float32 weights only");
  out.in = w.in;
  out.out = w.out;
  out.in_padded = w.in_padded;
  out.out_padded = w.out_padded;
  out.precision = w.precision;
  out.bias = w.bias;
  out.f32.resize(w.f32.size());
  for (int o = 0; o < w.out_padded; o += kPanel) {
    for (int k = 0; k < w.in; ++k) {
      const std::size_t first = detail::panel_index(w.in, o, k, 1);
      for (int j = 0; j < kPanel; ++j) out.f32[first + j] = w.f32[first + j] * scale[k];
    }
  }
}

}  // namespace featurebooster::fast
