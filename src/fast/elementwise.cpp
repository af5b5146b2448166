#include "fast/elementwise.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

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

}  // namespace featurebooster::fast
