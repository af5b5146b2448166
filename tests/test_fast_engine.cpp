// The fast engine against the reference engine: every backend, every ISA this CPU has, sizes
// around the tile edges, thread counts; plus the Booster-level backend selection.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "fast/elementwise.hpp"
#include "fast/fast_network.hpp"
#include "featurebooster/featurebooster.hpp"
#include "network.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;
namespace fast = featurebooster::fast;

namespace {

constexpr int kTile = fast::FastNetwork::kTileRows;

struct Inputs {
  fb::RowMatrixXf geometry, descriptors;
};

// Realistic inputs: positions in [-0.7, 0.7], scales and angles, descriptors in the recipe.
Inputs inputs_for(const fb::ModelConfig& c, int n, unsigned seed) {
  Inputs in;
  in.geometry = fbtest::uniform_matrix(n, c.keypoint_dim, seed) * 0.7F;
  if (c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne) {
    in.descriptors = fbtest::uniform_matrix(n, c.descriptor_dim, seed + 1).array().sign().matrix();
  } else {
    in.descriptors = fbtest::uniform_matrix(n, c.descriptor_dim, seed + 1).cwiseAbs();
    for (Eigen::Index i = 0; i < n; ++i) in.descriptors.row(i).normalize();
  }
  return in;
}

std::vector<fast::Isa> isas() {
  std::vector<fast::Isa> out;
  for (fast::Isa i : {fast::Isa::kGeneric, fast::Isa::kAvx2, fast::Isa::kAvx512})
    if (fast::isa_supported(i)) out.push_back(i);
  return out;
}

fb::RowMatrixXf run_fast(const fast::FastNetwork& f, const fb::ModelConfig& c, const Inputs& in,
                         int threads) {
  fb::RowMatrixXf out(in.descriptors.rows(), c.network_output_dim());
  f.forward(in.geometry.data(), in.descriptors.data(), static_cast<int>(in.descriptors.rows()),
            out.data(), threads);
  return out;
}

struct Case {
  const char* model;
  fast::Precision precision;
  double max_abs;   // float outputs
  double min_bits;  // binary outputs: fraction of identical signs
};

// Reduced precision is checked loosely here; its effect on matching is what eval_hpatches
// measures (README, model cards).
const Case kCases[] = {
    {"SIFT+Boost-F", fast::Precision::kFloat32, 1e-4, 0.999},
    {"SIFT+Boost-B", fast::Precision::kFloat32, 1e-4, 0.999},
    {"ORB+Boost-B", fast::Precision::kFloat32, 1e-4, 0.999},
    {"SIFT+Boost-B512", fast::Precision::kFloat32, 1e-4, 0.999},
    {"SIFT+Boost-F", fast::Precision::kBFloat16, 3e-2, 0.0},
    {"SIFT+Boost-B", fast::Precision::kBFloat16, 1.0, 0.97},
    {"ORB+Boost-B", fast::Precision::kBFloat16, 1.0, 0.97},
    {"SIFT+Boost-B512", fast::Precision::kBFloat16, 1.0, 0.97},
    {"SIFT+Boost-F", fast::Precision::kInt8, 5e-2, 0.0},
    {"SIFT+Boost-B", fast::Precision::kInt8, 1.0, 0.95},
    {"ORB+Boost-B", fast::Precision::kInt8, 1.0, 0.95},
};

}  // namespace

TEST(FastEngine, EveryBackendAndIsaMatchesTheReferenceAtAwkwardSizes) {
  for (const Case& k : kCases) {
    const fb::ModelConfig c = fb::registry_model(k.model);
    const fb::TensorMap w = fb::random_weights(c, 11);
    const fb::Network reference(c, w);
    for (fast::Isa isa : isas()) {
      if (!fast::precision_supported(isa, k.precision)) continue;
      const fast::FastNetwork f(c, w, k.precision, isa);
      // 9000 (many tiles, large pools) once per model and ISA: the reference is slow there.
      const bool full = k.precision == fast::Precision::kFloat32;
      for (int n : {0, 1, 7, kTile - 1, kTile, kTile + 1, full ? 9000 : 2 * kTile + 5}) {
        const Inputs in = inputs_for(c, n, static_cast<unsigned>(n) + 3);
        const fb::RowMatrixXf want = reference.forward(in.geometry, in.descriptors);
        const fb::RowMatrixXf got = run_fast(f, c, in, 2);
        const std::string what = std::string(k.model) + " " + fast::precision_name(k.precision) +
                                 " on " + fast::isa_name(isa) + ", n = " + std::to_string(n);
        ASSERT_EQ(got.rows(), n) << what;
        if (n == 0) continue;
        if (c.binary) {
          EXPECT_GE(fbtest::sign_agreement(got, want), k.min_bits) << what;
        }
        if (!c.binary || k.precision == fast::Precision::kFloat32) {
          EXPECT_LE((got - want).cwiseAbs().maxCoeff(), k.max_abs) << what;
        }
      }
    }
  }
}

TEST(FastEngine, OutputDoesNotDependOnTheThreadCount) {
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  const fb::TensorMap w = fb::random_weights(c, 4);
  const Inputs in = inputs_for(c, 5 * kTile + 3, 9);
  for (fast::Isa isa : isas()) {
    const fast::FastNetwork f(c, w, fast::Precision::kFloat32, isa);
    const fb::RowMatrixXf one = run_fast(f, c, in, 1);
    EXPECT_EQ(run_fast(f, c, in, 2), one) << fast::isa_name(isa);
    EXPECT_EQ(run_fast(f, c, in, 3), one) << fast::isa_name(isa);
  }
}

TEST(FastEngine, NoAttentionLayersAndOtherActivations) {
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.attentional_layers = 0;
  c.descriptor_encoder.clear();
  c.last_activation = fb::Activation::kSigmoid;
  const fb::TensorMap w = fb::random_weights(c, 2);
  const Inputs in = inputs_for(c, 100, 1);
  const fb::RowMatrixXf want = fb::Network(c, w).forward(in.geometry, in.descriptors);
  for (fast::Isa isa : isas()) {
    const fast::FastNetwork f(c, w, fast::Precision::kFloat32, isa);
    EXPECT_LE((run_fast(f, c, in, 1) - want).cwiseAbs().maxCoeff(), 1e-5F) << fast::isa_name(isa);
  }
}

TEST(FastEngine, ExpIsAccurateOnEveryIsa) {
  std::vector<float> x;
  for (float v = -100.0F; v <= 100.0F; v += 0.0137F) x.push_back(v);
  for (fast::Isa isa : isas()) {
    std::vector<float> y = x;
    fast::exp_in_place(isa, y.data(), y.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double want = std::exp(std::min(std::max(static_cast<double>(x[i]), -87.0), 88.0));
      ASSERT_NEAR(y[i] / want, 1.0, 3e-7) << "x = " << x[i] << " on " << fast::isa_name(isa);
    }
  }
}

// Both branches (|y| below 1e-3, where 1 - 2 / (e^2|y| + 1) cancels, and above), both signs,
// signed zeros, saturation, and a length that leaves a masked tail on every vector width.
TEST(FastEngine, TanhIsAccurateOnEveryIsa) {
  std::vector<float> x = {0.0F, -0.0F, 1e-30F, -1e-30F, 9.9e-4F, -1e-3F, 50.0F, -200.0F};
  for (float v = -12.0F; v <= 12.0F; v += 0.00731F) x.push_back(v);
  for (float v = 1e-7F; v < 0.1F; v *= 1.37F) x.push_back(-v);
  ASSERT_NE(x.size() % 16, 0U);
  for (fast::Isa isa : isas()) {
    std::vector<float> y = x;
    y.push_back(7.0F);  // past the end: must stay untouched
    fast::RowSteps::tanh(isa, y.data(), x.size());
    EXPECT_EQ(y.back(), 7.0F) << fast::isa_name(isa);
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double want = std::tanh(static_cast<double>(x[i]));
      // Absolutely within a few float steps of 1; below 1e-3 the series is relatively exact.
      const double tolerance = std::abs(x[i]) < 1e-3F ? 1e-6 * std::abs(want) : 2e-7;
      ASSERT_NEAR(y[i], want, tolerance) << "x = " << x[i] << " on " << fast::isa_name(isa);
      ASSERT_EQ(std::signbit(y[i]), std::signbit(x[i])) << "x = " << x[i];
    }
  }
}

// Widths that are not a multiple of the vector length exercise the masked tails; 21 rows, a
// full block of 16 rows and a partial one for the blocked layer norm.
TEST(FastEngine, RowStepsMatchTheirFormulasOnEveryIsa) {
  constexpr int kRowCount = 21;
  for (int d : {1, 13, 37, 128}) {
    const fb::RowMatrixXf x = fbtest::gaussian_matrix(kRowCount, d, 3, 2.0F);
    const fb::RowMatrixXf v = fbtest::gaussian_matrix(kRowCount, d, 4, 1.0F);
    const Eigen::RowVectorXf gamma = fbtest::gaussian_matrix(1, d, 5, 1.0F).row(0);
    const Eigen::RowVectorXf beta = fbtest::gaussian_matrix(1, d, 6, 1.0F).row(0);
    fb::RowMatrixXf norm_want(kRowCount, d), sigmoid_want(kRowCount, d);
    for (int r = 0; r < kRowCount; ++r) {
      const double mean = x.row(r).cast<double>().mean();
      const double var = (x.row(r).cast<double>().array() - mean).square().mean();
      for (int c = 0; c < d; ++c) {
        norm_want(r, c) =
            static_cast<float>((x(r, c) - mean) / std::sqrt(var + 1e-5) * gamma[c] + beta[c]);
        sigmoid_want(r, c) =
            static_cast<float>(1.0 / (1.0 + std::exp(-static_cast<double>(x(r, c)))));
      }
    }
    const Eigen::RowVectorXf top = x.colwise().maxCoeff();
    const fb::RowMatrixXf e = (x.rowwise() - top).array().exp().matrix();
    const Eigen::RowVectorXf sum_want = e.colwise().sum();
    const Eigen::RowVectorXf acc_want = e.cwiseProduct(v).colwise().sum();
    for (fast::Isa isa : isas()) {
      const std::string at = fast::isa_name(isa) + " d = " + std::to_string(d);
      fb::RowMatrixXf y = x;
      fast::RowSteps::layer_norm(isa, y.data(), kRowCount, d, gamma.data(), beta.data(), 1e-5F);
      EXPECT_LE((y - norm_want).cwiseAbs().maxCoeff(), 1e-5F) << at;
      // Read as the queries of a fused product: rows 2d apart, the keys beside them.
      fb::RowMatrixXf queries_keys(kRowCount, 2 * d);
      queries_keys << x, v;
      fast::RowSteps::sigmoid(isa, queries_keys.data(), 2 * d, kRowCount, d, y.data());
      EXPECT_LE((y - sigmoid_want).cwiseAbs().maxCoeff(), 1e-6F) << at;
      y = x;
      fast::RowSteps::sigmoid(isa, y.data(), d, kRowCount, d, y.data());
      EXPECT_LE((y - sigmoid_want).cwiseAbs().maxCoeff(), 1e-6F) << at << " in place";
      // Keys and values side by side in one matrix, as the fused query/key/value product
      // leaves them: rows 2d apart.
      fb::RowMatrixXf keys_values(kRowCount, 2 * d);
      keys_values << x, v;
      Eigen::RowVectorXf largest(d), sum(d), acc(d);
      fast::RowSteps::pool(isa, keys_values.data(), keys_values.data() + d, kRowCount, d, 2 * d,
                           largest.data(), sum.data(), acc.data());
      EXPECT_EQ(largest, top) << at;
      EXPECT_LE((sum - sum_want).cwiseAbs().maxCoeff(), 1e-5F) << at;
      EXPECT_LE((acc - acc_want).cwiseAbs().maxCoeff(), 1e-5F) << at;
    }
  }
}

TEST(BoosterEngine, BackendsByNameAndFallbacks) {
  for (const char* name : {"reference", "fast", "bf16", "int8"})
    EXPECT_EQ(fb::backend_name(fb::parse_backend(name)), name);
  EXPECT_THROW(fb::parse_backend("fp16"), fb::Error);
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  const fb::Booster fast = fb::Booster::from_tensors(c, fb::random_weights(c, 1));
  EXPECT_NE(fast.engine_description().find("fast fp32"), std::string::npos);
  const fb::Booster reference = fast.with_engine({fb::Backend::kReference, 1});
  EXPECT_EQ(reference.engine_description(), "reference");
  const Inputs in = inputs_for(c, 300, 5);
  EXPECT_LE((fast.boost(in.geometry, in.descriptors) - reference.boost(in.geometry, in.descriptors))
                .cwiseAbs()
                .maxCoeff(),
            1e-4F);
  // The multi-head variant has no fast path: fast quietly means the reference, bf16 refuses.
  fb::ModelConfig heads = c;
  heads.attention = fb::Attention::kMultiHead;
  const fb::TensorMap hw = fb::random_weights(heads, 1);
  EXPECT_EQ(fb::Booster::from_tensors(heads, hw).engine_description(), "reference");
  EXPECT_THROW(fb::Booster::from_tensors(heads, hw, {fb::Backend::kBFloat16, 1, true}), fb::Error);
  // Reduced precision only where the configuration offers it (or forced).
  fb::ModelConfig offered = c;
  offered.reduced_precision = {"int8"};
  const fb::TensorMap ow = fb::random_weights(offered, 1);
  EXPECT_NO_THROW(fb::Booster::from_tensors(offered, ow, {fb::Backend::kInt8, 1}));
  EXPECT_THROW(fb::Booster::from_tensors(offered, ow, {fb::Backend::kBFloat16, 1}), fb::Error);
  EXPECT_NO_THROW(fb::Booster::from_tensors(offered, ow, {fb::Backend::kBFloat16, 1, true}));
  offered.reduced_precision = {"fp16"};
  EXPECT_THROW(offered.check(), fb::Error);
  EXPECT_THROW(fb::Booster::from_tensors(c, fb::random_weights(c, 1), {fb::Backend::kFast, -1}),
               fb::Error);
}
