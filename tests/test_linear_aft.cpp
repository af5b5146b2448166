// linear_aft(): the query/key/value product with the AFT step in its epilogue, against the
// plain product (original output order) followed by the sigmoid and the pool in double.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "fast/kernels.hpp"
#include "featurebooster/core/error.hpp"

namespace {

namespace fast = featurebooster::fast;
using fast::Isa;
using fast::PackedLinear;
using fast::Precision;

struct Pool {
  std::vector<float> largest, sum, acc;
  explicit Pool(int d)
      : largest(d, -std::numeric_limits<float>::infinity()), sum(d, 0.0F), acc(d, 0.0F) {}
};

struct Weights {
  std::vector<float> weight, bias;  // 3d x d, original order: queries, keys, values
};

Weights random_weights(int d, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0F, 0.3F);
  Weights w;
  w.weight.resize(static_cast<std::size_t>(3 * d) * d);
  for (float& v : w.weight) v = normal(rng);
  w.bias.resize(3 * d);
  for (float& v : w.bias) v = normal(rng);
  return w;
}

PackedLinear pack_in_aft_order(const Weights& w, int d, Precision precision) {
  std::vector<float> weight, bias;
  for (const int o : fast::aft_output_order(d)) {
    weight.insert(weight.end(), w.weight.begin() + static_cast<std::ptrdiff_t>(o) * d,
                  w.weight.begin() + static_cast<std::ptrdiff_t>(o + 1) * d);
    bias.push_back(w.bias[o]);
  }
  return fast::pack_linear(weight.data(), bias.data(), 3 * d, d, precision);
}

TEST(LinearAft, OutputOrderIsAPermutation) {
  std::vector<int> order = fast::aft_output_order(64);
  ASSERT_EQ(order.size(), 192U);
  EXPECT_EQ(order[63], 63);   // queries first
  EXPECT_EQ(order[64], 64);   // key 0
  EXPECT_EQ(order[80], 128);  // value 0
  EXPECT_EQ(order[96], 80);   // key 16
  std::sort(order.begin(), order.end());
  for (int i = 0; i < 192; ++i) EXPECT_EQ(order[i], i);
}

TEST(LinearAft, EqualsTheProductThenSigmoidAndPool) {
  if (!fast::aft_fusable(Isa::kAvx512, 32) || !fast::isa_supported(Isa::kAvx512)) {
    GTEST_SKIP() << "no AVX-512 on this CPU";
  }
  for (const Precision precision : {Precision::kFloat32, Precision::kBFloat16, Precision::kInt8}) {
    if (!fast::precision_supported(Isa::kAvx512, precision)) continue;
    for (const int d : {32, 128}) {
      const Weights w = random_weights(d, 3 + d);
      const PackedLinear plain =
          fast::pack_linear(w.weight.data(), w.bias.data(), 3 * d, d, precision);
      const PackedLinear ordered = pack_in_aft_order(w, d, precision);
      for (const int rows : {1, 7, 8, 9, 64}) {
        SCOPED_TRACE(fast::precision_name(precision) + " d=" + std::to_string(d) +
                     " rows=" + std::to_string(rows));
        std::mt19937 rng(rows);
        std::normal_distribution<float> normal(0.0F, 2.0F);
        const int stride = d + 3;
        std::vector<float> x(static_cast<std::size_t>(rows) * stride);
        for (float& v : x) v = normal(rng);
        std::vector<float> qkv(static_cast<std::size_t>(rows) * 3 * d);
        fast::linear(Isa::kAvx512, plain, x.data(), rows, stride, qkv.data(), 3 * d,
                     fast::Activation::kNone);

        // Two calls, the second's rows raising the largest key of some channels.
        std::vector<float> gates(static_cast<std::size_t>(rows) * d);
        Pool pool(d);
        const fast::AftOutputs out{gates.data(), pool.largest.data(), pool.sum.data(),
                                   pool.acc.data()};
        const int first = rows / 2;
        fast::linear_aft(Isa::kAvx512, ordered, x.data(), first, stride, d, out);
        const fast::AftOutputs rest{gates.data() + static_cast<std::ptrdiff_t>(first) * d,
                                    out.largest, out.sum, out.acc};
        fast::linear_aft(Isa::kAvx512, ordered,
                         x.data() + static_cast<std::ptrdiff_t>(first) * stride, rows - first,
                         stride, d, rest);

        for (int c = 0; c < d; ++c) {
          double top = -std::numeric_limits<double>::infinity();
          for (int r = 0; r < rows; ++r) top = std::max<double>(top, qkv[(r * 3 + 1) * d + c]);
          double sum = 0.0, acc = 0.0;
          for (int r = 0; r < rows; ++r) {
            const double e = std::exp(qkv[(r * 3 + 1) * d + c] - top);
            sum += e;
            acc += e * qkv[(r * 3 + 2) * d + c];
          }
          EXPECT_EQ(pool.largest[c], static_cast<float>(top)) << "channel " << c;
          EXPECT_NEAR(pool.sum[c], sum, 1e-5 * sum) << "channel " << c;
          EXPECT_NEAR(pool.acc[c], acc, 1e-5 * (std::abs(acc) + sum)) << "channel " << c;
          for (int r = 0; r < rows; ++r) {
            const double q = qkv[r * 3 * d + c];
            EXPECT_NEAR(gates[r * d + c], 1.0 / (1.0 + std::exp(-q)), 1e-6)
                << "row " << r << " channel " << c;
          }
        }
      }
    }
  }
}

TEST(LinearAft, RejectsWhatItCannotRun) {
  const Weights w = random_weights(32, 1);
  const PackedLinear packed = pack_in_aft_order(w, 32, Precision::kFloat32);
  std::vector<float> x(32), gates(32), largest(32), sum(32), acc(32);
  const fast::AftOutputs out{gates.data(), largest.data(), sum.data(), acc.data()};
  EXPECT_FALSE(fast::aft_fusable(Isa::kAvx2, 32));
  EXPECT_FALSE(fast::aft_fusable(Isa::kAvx512, 48));
  EXPECT_THROW(fast::linear_aft(Isa::kAvx2, packed, x.data(), 1, 32, 32, out),
               featurebooster::Error);
  if (!fast::isa_supported(Isa::kAvx512)) return;
  EXPECT_THROW(fast::linear_aft(Isa::kAvx512, packed, x.data(), 1, 32, 64, out),
               featurebooster::Error);  // weights are not 3d x d
  EXPECT_THROW(fast::linear_aft(Isa::kAvx512, packed, x.data(), 1, 16, 32, out),
               featurebooster::Error);  // stride below the width
  EXPECT_THROW(fast::linear_aft(Isa::kAvx512, packed, x.data(), -1, 32, 32, out),
               featurebooster::Error);
}

}  // namespace
