// The dense kernels of the fast engine, on every ISA and precision this CPU supports: fp32
// against a double-precision product, bf16 / int8 against the generic kernel of the same
// precision (same rounding rules) and, loosely, against fp32.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "fast/kernels.hpp"
#include "fast/kernels_internal.hpp"
#include "featurebooster/core/error.hpp"

namespace {

using featurebooster::fast::Activation;
using featurebooster::fast::Isa;
using featurebooster::fast::PackedLinear;
using featurebooster::fast::Precision;
namespace fast = featurebooster::fast;

constexpr Isa kIsas[] = {Isa::kGeneric, Isa::kAvx2, Isa::kAvx512};
constexpr Precision kPrecisions[] = {Precision::kFloat32, Precision::kBFloat16, Precision::kInt8};
constexpr float kSentinel = 12345.0F;  // fills the stride padding, which must stay untouched

// Same-precision SIMD vs generic: only the float summation order differs. Errors are measured
// against the magnitude sum |x w| + |b| + |residual| of each output.
constexpr double kSameRule = 1e-5;
// fp32 against the double product.
constexpr double kFloat32 = 1e-5;
// bf16 keeps 8 mantissa bits of x and w: <= 2^-8 + 2^-8 + 2^-16 per product, so < 1e-2.
constexpr double kBFloat16 = 1e-2;

enum class Residual { kNone, kSeparate, kAliased };

struct Case {
  int rows, in, out;
  bool relu;
  Residual residual;
};

std::string describe(const Case& c) {
  const char* res[] = {"none", "separate", "aliased"};
  return "rows=" + std::to_string(c.rows) + " in=" + std::to_string(c.in) +
         " out=" + std::to_string(c.out) + " relu=" + std::to_string(c.relu) +
         " residual=" + res[static_cast<int>(c.residual)];
}

// Random data for one case; row strides are wider than the rows.
struct Data {
  int x_stride, y_stride, res_stride;
  std::vector<float> weight, bias, x, residual;
};

Data make_data(const Case& c, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> uniform(-1.0F, 1.0F);
  Data d;
  d.x_stride = c.in + 5;
  d.y_stride = c.out + 3;
  d.res_stride = c.residual == Residual::kAliased ? d.y_stride : c.out + 7;
  d.weight.resize(static_cast<std::size_t>(c.out) * c.in);
  for (float& v : d.weight) v = uniform(rng);
  d.bias.resize(c.out);
  for (float& v : d.bias) v = 0.5F * uniform(rng);
  d.x.assign(static_cast<std::size_t>(c.rows) * d.x_stride, kSentinel);
  const float row_scales[] = {1.0F, 0.01F, 30.0F, 0.0F, 2.0F};  // 0: an all-zero row
  for (int r = 0; r < c.rows; ++r) {
    const float s = row_scales[r % 5];
    for (int k = 0; k < c.in; ++k)
      d.x[static_cast<std::size_t>(r) * d.x_stride + k] = s * uniform(rng);
  }
  if (c.residual != Residual::kNone) {
    d.residual.assign(static_cast<std::size_t>(c.rows) * d.res_stride, kSentinel);
    for (int r = 0; r < c.rows; ++r) {
      for (int o = 0; o < c.out; ++o)
        d.residual[static_cast<std::size_t>(r) * d.res_stride + o] = uniform(rng);
    }
  }
  return d;
}

// act(x W^T + b) + residual in double, the magnitude sum |x w| + |b| + |residual| that scales
// the rounding error, and the int8 bound sum_k (|x_k| dw + |w_k| dx + dx dw), with dx, dw half
// a quantisation step of the row / output channel (max / 254). For uniform data that bound is
// ~1.6e-2 of the magnitude (typical errors are far smaller).
struct Reference {
  std::vector<double> y, magnitude, int8_bound;
};

Reference reference(const Case& c, const Data& d) {
  Reference ref;
  ref.y.resize(static_cast<std::size_t>(c.rows) * c.out);
  ref.magnitude.resize(ref.y.size());
  ref.int8_bound.resize(ref.y.size());
  for (int r = 0; r < c.rows; ++r) {
    const float* x = d.x.data() + static_cast<std::size_t>(r) * d.x_stride;
    double x_max = 0.0;
    double x_sum = 0.0;
    for (int k = 0; k < c.in; ++k) {
      x_max = std::max(x_max, std::fabs(static_cast<double>(x[k])));
      x_sum += std::fabs(static_cast<double>(x[k]));
    }
    const double dx = x_max / 254.0;
    for (int o = 0; o < c.out; ++o) {
      const std::size_t at = static_cast<std::size_t>(r) * c.out + o;
      const float* w = d.weight.data() + static_cast<std::size_t>(o) * c.in;
      double acc = d.bias[o];
      double mag = std::fabs(acc);
      double w_max = 0.0;
      double w_sum = 0.0;
      for (int k = 0; k < c.in; ++k) {
        acc += static_cast<double>(x[k]) * w[k];
        mag += std::fabs(static_cast<double>(x[k]) * w[k]);
        w_max = std::max(w_max, std::fabs(static_cast<double>(w[k])));
        w_sum += std::fabs(static_cast<double>(w[k]));
      }
      const double dw = w_max / 254.0;
      if (c.relu) acc = std::max(acc, 0.0);
      if (c.residual != Residual::kNone) {
        const double res = d.residual[static_cast<std::size_t>(r) * d.res_stride + o];
        acc += res;
        mag += std::fabs(res);
      }
      ref.y[at] = acc;
      ref.magnitude[at] = mag;
      ref.int8_bound[at] = x_sum * dw + w_sum * dx + c.in * dx * dw;
    }
  }
  return ref;
}

// Runs linear() (or a given kernel entry) and returns y as rows x out; fails the test if the
// stride padding of y was written.
template <class Kernel>
std::vector<float> run(const Case& c, const Data& d, Kernel kernel) {
  std::vector<float> y(static_cast<std::size_t>(std::max(c.rows, 1)) * d.y_stride, kSentinel);
  const float* residual = nullptr;
  if (c.residual == Residual::kAliased) {
    y = d.residual;
    residual = y.data();
  } else if (c.residual == Residual::kSeparate) {
    residual = d.residual.data();
  }
  kernel(y.data(), residual);
  std::vector<float> out(static_cast<std::size_t>(c.rows) * c.out);
  for (int r = 0; r < c.rows; ++r) {
    for (int o = 0; o < d.y_stride; ++o) {
      const float v = y[static_cast<std::size_t>(r) * d.y_stride + o];
      if (o < c.out) {
        out[static_cast<std::size_t>(r) * c.out + o] = v;
      } else if (v != kSentinel) {
        ADD_FAILURE() << "stride padding written at row " << r << " column " << o;
        return out;
      }
    }
  }
  return out;
}

std::vector<float> run_linear(Isa isa, const PackedLinear& w, const Case& c, const Data& d) {
  return run(c, d, [&](float* y, const float* residual) {
    fast::linear(isa, w, d.x.data(), c.rows, d.x_stride, y, d.y_stride,
                 c.relu ? Activation::kReLU : Activation::kNone, residual, d.res_stride);
  });
}

// Fails when some |a - b| exceeds relative * magnitude + absolute (when given).
template <class T>
void expect_close(const std::vector<float>& a, const std::vector<T>& b, const Reference& ref,
                  double relative, const std::string& what,
                  const std::vector<double>* absolute = nullptr) {
  ASSERT_EQ(a.size(), b.size()) << what;
  double worst = 0.0;  // error / allowed
  std::size_t at = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double allowed = relative * ref.magnitude[i] + (absolute ? (*absolute)[i] : 0.0) + 1e-30;
    const double ratio = std::fabs(a[i] - static_cast<double>(b[i])) / allowed;
    if (!(ratio <= worst)) {  // also catches NaN
      worst = ratio;
      at = i;
    }
  }
  EXPECT_LE(worst, 1.0) << what << ": element " << at << " is " << a[at] << ", expected " << b[at]
                        << " (error / allowed)";
}

void check_case(const Case& c, unsigned seed) {
  SCOPED_TRACE(describe(c));
  const Data d = make_data(c, seed);
  const Reference ref = reference(c, d);
  for (const Precision p : kPrecisions) {
    const PackedLinear w = fast::pack_linear(d.weight.data(), d.bias.data(), c.out, c.in, p);
    const std::vector<float> generic = run_linear(Isa::kGeneric, w, c, d);
    for (const Isa isa : kIsas) {
      if (!fast::precision_supported(isa, p)) continue;
      const std::string what = fast::isa_name(isa) + " " + fast::precision_name(p);
      const std::vector<float> y = isa == Isa::kGeneric ? generic : run_linear(isa, w, c, d);
      if (p == Precision::kInt8) {
        expect_close(y, ref.y, ref, kSameRule, what + " vs double", &ref.int8_bound);
      } else {
        expect_close(y, ref.y, ref, p == Precision::kFloat32 ? kFloat32 : kBFloat16,
                     what + " vs double");
      }
      if (p != Precision::kFloat32) expect_close(y, generic, ref, kSameRule, what + " vs generic");
    }
    if (p == Precision::kInt8 && fast::isa_supported(Isa::kAvx2)) {
      const std::vector<float> emulated = run(c, d, [&](float* y, const float* residual) {
        featurebooster::fast::detail::LinearArgs args;
        args.x = d.x.data();
        args.rows = c.rows;
        args.x_stride = d.x_stride;
        args.y = y;
        args.y_stride = d.y_stride;
        args.relu = c.relu;
        args.residual = residual;
        args.residual_stride = d.res_stride;
        if (c.rows > 0) featurebooster::fast::detail::linear_avx2(w, args, /*vnni=*/false);
      });
      expect_close(emulated, generic, ref, kSameRule, "avx2 int8 without VNNI vs generic");
    }
  }
}

TEST(Kernels, RowCountsAndTails) {
  const int rows[] = {0, 1, 7, 15, 16, 17, 63, 64, 65, 257};
  const int shapes[][2] = {{128, 128}, {33, 130}, {256, 512}};
  unsigned seed = 1;
  for (const int r : rows) {
    for (const auto& s : shapes) {
      check_case({r, s[0], s[1], false, Residual::kNone}, seed++);
      check_case({r, s[0], s[1], true, Residual::kSeparate}, seed++);
      check_case({r, s[0], s[1], true, Residual::kAliased}, seed++);
    }
  }
}

TEST(Kernels, Widths) {
  const int widths[] = {1, 3, 4, 5, 16, 17, 32, 33, 64, 128, 130, 256, 512};
  unsigned seed = 1000;
  int variant = 0;
  for (const int in : widths) {
    for (const int out : widths) {
      const auto residual = static_cast<Residual>(variant % 3);
      check_case({17, in, out, variant % 2 == 1, residual}, seed++);
      ++variant;
    }
  }
}

// Threads calling linear() at once on row tiles of one layer (per-thread scratch) give the
// single-threaded result exactly.
TEST(Kernels, ConcurrentTilesMatchOneCall) {
  const Case c{600, 256, 130, true, Residual::kNone};
  const Data d = make_data(c, 99);
  for (const Isa isa : kIsas) {
    for (const Precision p : kPrecisions) {
      if (!fast::precision_supported(isa, p)) continue;
      const PackedLinear w = fast::pack_linear(d.weight.data(), d.bias.data(), c.out, c.in, p);
      const std::vector<float> whole = run_linear(isa, w, c, d);
      std::vector<float> tiled(static_cast<std::size_t>(c.rows) * d.y_stride, kSentinel);
      constexpr int kThreads = 4;
      constexpr int kTile = 37;  // odd, so every thread also runs row tails
      std::vector<std::thread> threads;
      threads.reserve(kThreads);
      for (int t = 0; t < kThreads; ++t) {
        threads.emplace_back([&, t] {
          for (int r = t * kTile; r < c.rows; r += kThreads * kTile) {
            fast::linear(isa, w, d.x.data() + static_cast<std::size_t>(r) * d.x_stride,
                         std::min(kTile, c.rows - r), d.x_stride,
                         tiled.data() + static_cast<std::size_t>(r) * d.y_stride, d.y_stride,
                         Activation::kReLU);
          }
        });
      }
      for (std::thread& thread : threads) thread.join();
      for (int r = 0; r < c.rows; ++r) {
        for (int o = 0; o < c.out; ++o) {
          ASSERT_EQ(tiled[static_cast<std::size_t>(r) * d.y_stride + o],
                    whole[static_cast<std::size_t>(r) * c.out + o])
              << fast::isa_name(isa) << " " << fast::precision_name(p) << " row " << r;
        }
      }
    }
  }
}

TEST(Kernels, PackLayouts) {
  // 2 outputs x 3 inputs.
  const float weight[] = {0.9F, -2.0F, 0.5F, 0.0F, 0.0F, 0.0F};
  const float bias[] = {0.25F, -1.0F};
  const PackedLinear f = fast::pack_linear(weight, bias, 2, 3, Precision::kFloat32);
  EXPECT_EQ(f.out_padded, 16);
  ASSERT_EQ(f.f32.size(), 3U * 16U);
  EXPECT_EQ(f.f32[1 * 16 + 0], -2.0F);  // W^T
  EXPECT_EQ(f.f32[2 * 16 + 0], 0.5F);
  EXPECT_EQ(f.f32[0 * 16 + 5], 0.0F);  // padding
  EXPECT_EQ(f.bias[1], -1.0F);
  EXPECT_EQ(f.bias[15], 0.0F);

  const PackedLinear b = fast::pack_linear(weight, bias, 2, 3, Precision::kBFloat16);
  EXPECT_EQ(b.in_padded, 4);
  ASSERT_EQ(b.bf16.size(), 2U * 16U * 2U);
  EXPECT_EQ(b.bf16[0], 0x3F66);  // pair 0 of output 0: w[0][0], w[0][1]
  EXPECT_EQ(b.bf16[1], 0xC000);
  EXPECT_EQ(b.bf16[16 * 2 + 0], 0x3F00);  // pair 1 of output 0: w[0][2], padding
  EXPECT_EQ(b.bf16[16 * 2 + 1], 0);

  // Round to nearest, ties to even.
  EXPECT_EQ(fast::detail::to_bf16(1.0F + 0x1p-8F), 0x3F80);  // tie, even stays
  EXPECT_EQ(fast::detail::to_bf16(1.0F + 0x3p-8F), 0x3F82);  // tie, odd goes up
  EXPECT_EQ(fast::detail::to_bf16(1.0F + 0x1p-8F + 0x1p-20F), 0x3F81);

  const PackedLinear q = fast::pack_linear(weight, bias, 2, 3, Precision::kInt8);
  EXPECT_EQ(q.in_padded, 4);
  EXPECT_FLOAT_EQ(q.scale[0], 2.0F / 127.0F);
  EXPECT_EQ(q.scale[1], 1.0F);  // all-zero output
  EXPECT_EQ(q.i8[0], 57);       // 0.9 / (2 / 127) = 57.15
  EXPECT_EQ(q.i8[1], -127);
  EXPECT_EQ(q.i8[2], 32);  // 31.75 -> 32
  EXPECT_EQ(q.i8[3], 0);   // padding
  EXPECT_EQ(q.column_sum[0], 57 - 127 + 32);
  EXPECT_EQ(q.column_sum[1], 0);

  EXPECT_THROW(fast::pack_linear(weight, bias, 0, 3, Precision::kFloat32), featurebooster::Error);
}

// Power-of-two scales: W diag(s) x and W (s x) round alike, so the outputs are equal exactly.
TEST(Kernels, ScaledInputsFoldIntoTheWeights) {
  const int out = 19, in = 37;
  std::mt19937 rng(7);
  std::normal_distribution<float> normal;
  std::vector<float> weight(static_cast<std::size_t>(out) * in), bias(out), x(in), scale(in);
  for (float& v : weight) v = normal(rng);
  for (float& v : bias) v = normal(rng);
  for (float& v : x) v = normal(rng);
  for (int k = 0; k < in; ++k) scale[k] = std::ldexp(k % 2 == 0 ? 1.0F : -1.0F, k % 5 - 2);
  std::vector<float> scaled_x(in);
  for (int k = 0; k < in; ++k) scaled_x[k] = x[k] * scale[k];
  const PackedLinear w =
      fast::pack_linear(weight.data(), bias.data(), out, in, Precision::kFloat32);
  PackedLinear folded;
  fast::scale_inputs(w, scale.data(), folded);
  for (Isa isa : kIsas) {
    if (!fast::isa_supported(isa)) continue;
    std::vector<float> want(out), got(out);
    fast::linear(isa, w, scaled_x.data(), 1, in, want.data(), out, Activation::kNone);
    fast::linear(isa, folded, x.data(), 1, in, got.data(), out, Activation::kNone);
    EXPECT_EQ(got, want) << fast::isa_name(isa);
  }
  const PackedLinear b =
      fast::pack_linear(weight.data(), bias.data(), out, in, Precision::kBFloat16);
  EXPECT_THROW(fast::scale_inputs(b, scale.data(), folded), featurebooster::Error);
}

TEST(Kernels, RejectsBadArguments) {
  const float weight[] = {1.0F, 2.0F};
  const PackedLinear w = fast::pack_linear(weight, nullptr, 1, 2, Precision::kFloat32);
  float x[2] = {1.0F, 1.0F};
  float y[1] = {0.0F};
  EXPECT_THROW(fast::linear(Isa::kGeneric, w, x, -1, 2, y, 1, Activation::kNone),
               featurebooster::Error);
  EXPECT_THROW(fast::linear(Isa::kGeneric, w, x, 1, 1, y, 1, Activation::kNone),
               featurebooster::Error);
  fast::linear(Isa::kGeneric, w, x, 1, 2, y, 1, Activation::kNone);
  EXPECT_EQ(y[0], 3.0F);  // no bias given: zero
}

TEST(Kernels, BytesGiveExactIntegerProducts) {
  // SIFT-like byte rows (0 and 255 included) at widths with and without a 16-value tail, and
  // row / output counts around the microkernel's 8 x 32 blocks: every product exact.
  std::mt19937 rng(21);
  std::uniform_int_distribution<int> byte(0, 255);
  for (const int in : {1, 4, 13, 128, 256}) {
    for (const auto& [rows, out] : {std::pair{1, 1}, std::pair{9, 33}, std::pair{17, 512}}) {
      SCOPED_TRACE(std::to_string(in) + " inputs, " + std::to_string(rows) + " x " +
                   std::to_string(out));
      std::vector<float> x(static_cast<std::size_t>(rows) * in);
      std::vector<float> w(static_cast<std::size_t>(out) * in);
      for (float& v : x) v = static_cast<float>(byte(rng));
      for (float& v : w) v = static_cast<float>(byte(rng));
      x[0] = 255.0F;
      w[0] = 255.0F;
      const PackedLinear packed = fast::pack_bytes(w.data(), out, in);
      if (!fast::bytes_supported(Isa::kAvx512)) {
        std::vector<float> y(static_cast<std::size_t>(rows) * out);
        EXPECT_THROW(fast::linear_bytes(Isa::kAvx512, packed, x.data(), rows, in, y.data(), out),
                     featurebooster::Error);
        continue;
      }
      std::vector<float> y(static_cast<std::size_t>(rows) * out, kSentinel);
      fast::linear_bytes(Isa::kAvx512, packed, x.data(), rows, in, y.data(), out);
      for (int r = 0; r < rows; ++r) {
        for (int o = 0; o < out; ++o) {
          long exact = 0;
          for (int k = 0; k < in; ++k) {
            exact += static_cast<long>(x[static_cast<std::size_t>(r) * in + k]) *
                     static_cast<long>(w[static_cast<std::size_t>(o) * in + k]);
          }
          ASSERT_EQ(y[static_cast<std::size_t>(r) * out + o], static_cast<float>(exact))
              << "row " << r << ", output " << o;
        }
      }
    }
  }
  for (const Isa isa : {Isa::kGeneric, Isa::kAvx2}) EXPECT_FALSE(fast::bytes_supported(isa));
  const float not_a_byte[] = {1.0F, 2.5F};
  EXPECT_THROW(fast::pack_bytes(not_a_byte, 1, 2), featurebooster::Error);
  const float negative[] = {-1.0F, 2.0F};
  EXPECT_THROW(fast::pack_bytes(negative, 1, 2), featurebooster::Error);
  std::vector<float> wide(257, 1.0F);
  EXPECT_THROW(fast::pack_bytes(wide.data(), 1, 257), featurebooster::Error);
}

// Which sets the matcher multiplies as bytes, or exactly in bf16: the edges of both ranges,
// fractions and NaN, and a bad value in a later chunk of the one-pass check.
TEST(Kernels, IntegerKindTellsBytesAndBf16ExactIntegersApart) {
  const auto kind = [](std::vector<float> v) {
    const fast::IntegerKind k = fast::integer_kind(v.data(), v.size());
    return std::make_pair(k.bytes, k.exact_in_bf16);
  };
  EXPECT_EQ(kind({0.0F, 1.0F, 255.0F}), std::make_pair(true, true));
  EXPECT_EQ(kind({}), std::make_pair(true, true));
  EXPECT_EQ(kind({3.0F, 256.0F}), std::make_pair(false, true));
  EXPECT_EQ(kind({-256.0F, 7.0F}), std::make_pair(false, true));
  EXPECT_EQ(kind({3.0F, 257.0F}), std::make_pair(false, false));
  EXPECT_EQ(kind({3.0F, 2.5F}), std::make_pair(false, false));
  EXPECT_EQ(kind({3.0F, -0.5F}), std::make_pair(false, false));
  EXPECT_EQ(kind({std::nanf(""), 1.0F}), std::make_pair(false, false));
  EXPECT_EQ(kind({1e9F}), std::make_pair(false, false));
  std::vector<float> late(1000, 200.0F);
  late[700] = 199.5F;
  EXPECT_EQ(kind(late), std::make_pair(false, false));
  late[700] = -1.0F;
  EXPECT_EQ(kind(late), std::make_pair(false, true));
}

// Sets FEATUREBOOSTER_ISA for one scope, restoring the previous value.
class ScopedIsaEnv {
 public:
  explicit ScopedIsaEnv(const char* value) {
    if (const char* old = std::getenv(kName)) old_ = old;
    setenv(kName, value, 1);
  }
  ~ScopedIsaEnv() {
    if (old_) {
      setenv(kName, old_->c_str(), 1);
    } else {
      unsetenv(kName);
    }
  }
  ScopedIsaEnv(const ScopedIsaEnv&) = delete;
  ScopedIsaEnv& operator=(const ScopedIsaEnv&) = delete;

 private:
  static constexpr const char* kName = "FEATUREBOOSTER_ISA";
  std::optional<std::string> old_;
};

TEST(Kernels, IsaOverride) {
  Isa best = Isa::kGeneric;
  {
    const ScopedIsaEnv env("");
    best = fast::detect_isa();
    EXPECT_TRUE(fast::isa_supported(best));
  }
  for (const Isa isa : kIsas) {
    const ScopedIsaEnv env(fast::isa_name(isa).c_str());
    if (fast::isa_supported(isa)) {
      EXPECT_EQ(fast::detect_isa(), isa) << fast::isa_name(isa);
    } else {
      EXPECT_THROW(fast::detect_isa(), featurebooster::Error) << fast::isa_name(isa);
    }
  }
  {
    const ScopedIsaEnv env("avx1024");
    EXPECT_THROW(fast::detect_isa(), featurebooster::Error);
  }
  EXPECT_TRUE(fast::isa_supported(Isa::kGeneric));
  for (const Precision p : kPrecisions) EXPECT_TRUE(fast::precision_supported(Isa::kGeneric, p));
  std::printf("best ISA: %s\n", fast::isa_name(best).c_str());
}

}  // namespace
