// The reference engine against a plain per-keypoint transcription of the published network,
// in double precision, on small self-made weights.
#include <cmath>
#include <random>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

using Vec = std::vector<double>;
using Rows = std::vector<Vec>;

struct Naive {
  const fb::TensorMap& w;
  const fb::ModelConfig& c;

  Vec linear(const std::string& p, const Vec& x) const {
    const fb::Tensor& weight = w.at(p + ".weight");
    const fb::Tensor& bias = w.at(p + ".bias");
    const auto out = static_cast<std::size_t>(weight.shape[0]);
    Vec y(out);
    for (std::size_t o = 0; o < out; ++o) {
      double s = bias.data[o];
      for (std::size_t i = 0; i < x.size(); ++i) s += weight.data[o * x.size() + i] * x[i];
      y[o] = s;
    }
    return y;
  }
  Vec mlp(const std::string& p, Vec x, std::size_t layers) const {
    for (std::size_t l = 0; l < layers; ++l) {
      x = linear(p + "." + std::to_string(2 * l), x);
      if (l + 1 < layers) {
        for (double& v : x) v = std::max(v, 0.0);
      }
    }
    return x;
  }
  Vec norm(const std::string& p, const Vec& x) const {
    double mean = 0;
    for (double v : x) mean += v;
    mean /= static_cast<double>(x.size());
    double var = 0;
    for (double v : x) var += (v - mean) * (v - mean);
    var /= static_cast<double>(x.size());
    Vec y(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      y[i] = (x[i] - mean) / std::sqrt(var + c.layer_norm_eps) * w.at(p + ".weight").data[i] +
             w.at(p + ".bias").data[i];
    }
    return y;
  }

  Rows attention(const std::string& p, const Rows& x) const {
    const std::size_t n = x.size();
    const std::size_t d = x[0].size();
    Rows q(n), k(n), v(n), mixed(n, Vec(d, 0.0));
    for (std::size_t i = 0; i < n; ++i) {
      q[i] = linear(p + ".query", x[i]);
      k[i] = linear(p + ".key", x[i]);
      v[i] = linear(p + ".value", x[i]);
    }
    if (c.attention == fb::Attention::kAFT) {
      for (std::size_t ch = 0; ch < d; ++ch) {
        double num = 0, den = 0;
        for (std::size_t j = 0; j < n; ++j) {
          num += std::exp(k[j][ch]) * v[j][ch];
          den += std::exp(k[j][ch]);
        }
        for (std::size_t i = 0; i < n; ++i) mixed[i][ch] = num / den / (1.0 + std::exp(-q[i][ch]));
      }
    } else {
      const std::size_t dh = d / static_cast<std::size_t>(c.num_heads);
      for (std::size_t h = 0; h < static_cast<std::size_t>(c.num_heads); ++h) {
        for (std::size_t i = 0; i < n; ++i) {
          Vec score(n);
          double den = 0;
          for (std::size_t j = 0; j < n; ++j) {
            double s = 0;
            for (std::size_t e = h * dh; e < (h + 1) * dh; ++e) s += q[i][e] * k[j][e];
            score[j] = std::exp(s / std::sqrt(static_cast<double>(dh)));
            den += score[j];
          }
          for (std::size_t j = 0; j < n; ++j) {
            for (std::size_t e = h * dh; e < (h + 1) * dh; ++e)
              mixed[i][e] += score[j] / den * v[j][e];
          }
        }
      }
    }
    Rows out(n);
    for (std::size_t i = 0; i < n; ++i) {
      Vec y = linear(p + ".proj", mixed[i]);
      for (std::size_t e = 0; e < d; ++e) y[e] += x[i][e];
      out[i] = norm(p + ".layer_norm", y);
    }
    return out;
  }

  Rows forward(const Rows& geometry, const Rows& desc) const {
    const std::size_t n = desc.size();
    Rows x(n);
    for (std::size_t i = 0; i < n; ++i) {
      x[i] = desc[i];
      if (!c.descriptor_encoder.empty()) {
        const Vec e = mlp("denc.encoder", desc[i], c.descriptor_encoder.size() + 1);
        for (std::size_t j = 0; j < e.size(); ++j) x[i][j] += e[j];
      }
      const Vec g = mlp("kenc.encoder", geometry[i], c.keypoint_encoder.size() + 1);
      for (std::size_t j = 0; j < g.size(); ++j) x[i][j] += g[j];
      if (c.attentional_layers > 0) x[i] = norm("layer_norm", x[i]);
    }
    for (int l = 0; l < c.attentional_layers; ++l) {
      const std::string p = "attn_proj.layers." + std::to_string(l);
      x = attention(p + ".attn", x);
      for (auto& row : x) {
        Vec y = mlp(p + ".ffn.mlp", row, 2);
        for (std::size_t j = 0; j < y.size(); ++j) y[j] += row[j];
        row = norm(p + ".ffn.layer_norm", y);
      }
    }
    Rows out(n);
    for (std::size_t i = 0; i < n; ++i) {
      Vec y = linear("final_proj", x[i]);
      double sq = 0;
      for (double& v : y) {
        switch (c.last_activation) {
          case fb::Activation::kNone:
            break;
          case fb::Activation::kReLU:
            v = std::max(v, 0.0);
            break;
          case fb::Activation::kSigmoid:
            v = 1.0 / (1.0 + std::exp(-v));
            break;
          case fb::Activation::kTanh:
            v = std::tanh(v);
            break;
        }
        sq += v * v;
      }
      if (c.l2_normalization) {
        for (double& v : y) v /= std::sqrt(sq);
      }
      out[i] = y;
    }
    return out;
  }
};

Rows to_rows(const fb::RowMatrixXf& m) {
  Rows r(static_cast<std::size_t>(m.rows()), Vec(static_cast<std::size_t>(m.cols())));
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) r[i][j] = m(i, j);
  }
  return r;
}

fb::ModelConfig small_config() {
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-B");
  c.name = "small";
  c.keypoint_encoder = {8, 16};
  c.descriptor_dim = 16;
  c.descriptor_encoder = {24};
  c.attentional_layers = 2;
  c.output_dim = 24;
  c.check();
  return c;
}

void expect_matches_naive(const fb::ModelConfig& c, Eigen::Index n) {
  const fb::TensorMap weights = fb::random_weights(c, 7);
  const fb::Booster booster = fb::Booster::from_tensors(c, weights);
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(n, c.keypoint_dim, 1, 0.5F);
  const fb::RowMatrixXf d = fbtest::gaussian_matrix(n, c.descriptor_dim, 2, 0.3F);
  const fb::RowMatrixXf got = booster.boost(g, d);
  const Rows want = Naive{weights, c}.forward(to_rows(g), to_rows(d));
  ASSERT_EQ(got.rows(), n);
  ASSERT_EQ(got.cols(), c.output_dim);
  double max_error = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index j = 0; j < got.cols(); ++j) {
      max_error = std::max(max_error, std::abs(got(i, j) - want[i][j]));
    }
  }
  EXPECT_LE(max_error, 2e-5) << c.to_json().dump();
}

}  // namespace

TEST(Network, AftTanhMatchesPlainTranscription) { expect_matches_naive(small_config(), 37); }

TEST(Network, NoDescriptorEncoderReluL2MatchesPlainTranscription) {
  fb::ModelConfig c = small_config();
  c.descriptor_encoder.clear();
  c.last_activation = fb::Activation::kReLU;
  c.l2_normalization = true;
  c.binary = false;
  expect_matches_naive(c, 19);
}

TEST(Network, VanillaMultiHeadAttentionMatchesPlainTranscription) {
  fb::ModelConfig c = small_config();
  c.attention = fb::Attention::kMultiHead;
  c.num_heads = 4;
  c.last_activation = fb::Activation::kSigmoid;
  expect_matches_naive(c, 23);
}

TEST(Network, WithoutTransformerLayersMatchesPlainTranscription) {
  fb::ModelConfig c = small_config();
  c.attentional_layers = 0;
  expect_matches_naive(c, 5);
}

TEST(Network, SingleKeypointMatchesPlainTranscription) { expect_matches_naive(small_config(), 1); }

TEST(Network, PublishedShapesMatchTheAuthorsStateDict) {
  // 84 tensors for the 4-layer SIFT models, named as in the authors' checkpoints.
  const fb::TensorMap w = fb::random_weights(fb::registry_model("SIFT+Boost-F"), 0);
  EXPECT_EQ(w.size(), 84U);
  EXPECT_EQ(w.at("kenc.encoder.8.weight").shape, (std::vector<std::int64_t>{128, 128}));
  EXPECT_EQ(w.at("denc.encoder.0.weight").shape, (std::vector<std::int64_t>{256, 128}));
  EXPECT_EQ(w.at("attn_proj.layers.3.ffn.mlp.0.weight").shape,
            (std::vector<std::int64_t>{256, 128}));
  EXPECT_EQ(fb::random_weights(fb::registry_model("SIFT+Boost-B"), 0).at("final_proj.weight").shape,
            (std::vector<std::int64_t>{256, 128}));
}

TEST(Network, KeypointOrderDoesNotMatterButEveryKeypointIsSeen) {
  const fb::ModelConfig c = small_config();
  const fb::Booster booster = fb::Booster::from_tensors(c, fb::random_weights(c, 3));
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(9, c.keypoint_dim, 4, 0.5F);
  fb::RowMatrixXf d = fbtest::gaussian_matrix(9, c.descriptor_dim, 5, 0.3F);
  const fb::RowMatrixXf out = booster.boost(g, d);
  // Reversed order: the same outputs, reversed.
  const fb::RowMatrixXf reversed = booster.boost(g.colwise().reverse(), d.colwise().reverse());
  EXPECT_LE((reversed.colwise().reverse() - out).cwiseAbs().maxCoeff(), 1e-5F);
  // Changing keypoint 8 changes keypoint 0's output: the pooling spans the image.
  d.row(8) *= -3.0F;
  EXPECT_GT((booster.boost(g, d).row(0) - out.row(0)).cwiseAbs().maxCoeff(), 1e-4F);
}

TEST(Network, LargeKeysDoNotOverflowTheSoftmax) {
  const fb::ModelConfig c = small_config();
  const fb::Booster booster = fb::Booster::from_tensors(c, fb::random_weights(c, 3));
  const fb::RowMatrixXf out =
      booster.boost(fbtest::gaussian_matrix(50, c.keypoint_dim, 6, 2000.0F),
                    fbtest::gaussian_matrix(50, c.descriptor_dim, 7, 500.0F));
  EXPECT_TRUE(out.allFinite());
}
