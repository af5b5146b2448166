#include "warm_start.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

void fill(TensorMap& t, const std::string& name, float value) {
  auto& data = t.at(name).data;
  std::fill(data.begin(), data.end(), value);
}

void zero_linear(TensorMap& t, const std::string& prefix) {
  fill(t, prefix + ".weight", 0.0F);
  fill(t, prefix + ".bias", 0.0F);
}

// Sequential MLPs hold Linear layers at 0, 2, 4, ...: the last one has index 2 * hidden.
std::string linear_name(const std::string& mlp, std::size_t index) {
  return mlp + "." + std::to_string(2 * index);
}

using RowMap = Eigen::Map<RowMatrixXf>;

RowMap weight_of(TensorMap& t, const std::string& linear) {
  Tensor& w = t.at(linear + ".weight");
  return {w.data.data(), w.shape[0], w.shape[1]};
}

// The descriptor encoder computes sum(d) * carrier: hidden units 0 and 1 hold relu(sum) and
// relu(-sum) through every ReLU layer, the last layer takes their difference.
void encode_sum_along(TensorMap& t, std::size_t hidden_layers, const Eigen::VectorXf& carrier) {
  const std::string mlp = "denc.encoder";
  for (std::size_t l = 0; l <= hidden_layers; ++l) zero_linear(t, linear_name(mlp, l));
  RowMap first = weight_of(t, linear_name(mlp, 0));
  first.row(0).setOnes();
  first.row(1).setConstant(-1.0F);
  for (std::size_t l = 1; l < hidden_layers; ++l) {
    RowMap w = weight_of(t, linear_name(mlp, l));
    w.topLeftCorner(2, 2) << 1.0F, -1.0F, -1.0F, 1.0F;
  }
  RowMap last = weight_of(t, linear_name(mlp, hidden_layers));
  last.col(0) = carrier;
  last.col(1) = -carrier;
}

// rows x cols unit rows for sign random projections: sign(R y) is an LSH of y's angle. The rows
// come in blocks of up to `cols` orthonormal ones (Gaussian directions made orthogonal): within a
// block no two bits measure the same direction, which lowers the variance of the Hamming
// distance's angle estimate against independent rows.
RowMatrixXf random_unit_rows(Eigen::Index rows, Eigen::Index cols, unsigned seed) {
  std::mt19937 rng(seed + 1U);
  std::normal_distribution<float> gauss(0.0F, 1.0F);
  RowMatrixXf random(rows, cols);
  for (Eigen::Index first = 0; first < rows; first += cols) {
    const Eigen::Index block = std::min(cols, rows - first);
    Eigen::MatrixXd g(cols, block);
    for (Eigen::Index c = 0; c < block; ++c) {
      for (Eigen::Index r = 0; r < cols; ++r) g(r, c) = gauss(rng);
    }
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(g);
    const Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(cols, block);
    random.middleRows(first, block) = q.transpose().cast<float>();
  }
  return random;
}

constexpr float kSquareRootGain = 20.0F;

struct SquareRootFit {
  float a, b, knot;
  float scale = 1.0F;  // h is scale * (a d + b relu(d - knot))
};

// The least-squares fit of sqrt(v) by a * v + b * relu(v - knot) over the sample's entries, the
// knot tried at the deciles of its positive entries: what two ReLU units per channel can express.
SquareRootFit fit_square_root(const RowMatrixXf& sample) {
  std::vector<float> values(sample.data(), sample.data() + sample.size());
  std::vector<float> positive;
  for (float v : values)
    if (v > 0.0F) positive.push_back(v);
  SquareRootFit best{1.0F, 0.0F, 0.0F};
  if (positive.empty()) return best;
  std::sort(positive.begin(), positive.end());
  double best_error = std::numeric_limits<double>::infinity();
  for (int decile = 1; decile <= 9; ++decile) {
    const double knot = positive[positive.size() * static_cast<std::size_t>(decile) / 10];
    Eigen::Matrix2d normal = Eigen::Matrix2d::Zero();
    Eigen::Vector2d rhs = Eigen::Vector2d::Zero();
    for (float v : values) {
      const Eigen::Vector2d f(v, std::max(0.0, v - knot));
      normal += f * f.transpose();
      rhs += f * std::sqrt(static_cast<double>(std::max(v, 0.0F)));
    }
    const Eigen::Vector2d ab = normal.ldlt().solve(rhs);
    double error = 0.0;
    for (float v : values) {
      const double r = ab[0] * v + ab[1] * std::max(0.0, v - knot) - std::sqrt(std::max(v, 0.0F));
      error += r * r;
    }
    if (error < best_error) {
      best_error = error;
      best = {static_cast<float>(ab[0]), static_cast<float>(ab[1]), static_cast<float>(knot)};
    }
  }
  return best;
}

// The descriptor encoder computes A h(d) with h(d) = a d + b relu(d - knot) per channel (scaled)
// and A = I - 1 1'/D + w 1'/sqrt(D): h centred, its sum on the carrier w. The first hidden layer
// holds relu(d) and relu(d - knot), the second h (non-negative), later ones pass it on.
void encode_square_root(TensorMap& t, const std::vector<int>& hidden, const SquareRootFit& fit,
                        const Eigen::VectorXf& w) {
  const std::string mlp = "denc.encoder";
  const std::size_t layers = hidden.size();
  for (std::size_t l = 0; l <= layers; ++l) zero_linear(t, linear_name(mlp, l));
  RowMap first = weight_of(t, linear_name(mlp, 0));
  const Eigen::Index dim = first.cols();
  first.topRows(dim).setIdentity();
  first.middleRows(dim, dim).setIdentity();
  Eigen::Map<Eigen::VectorXf>(t.at(linear_name(mlp, 0) + ".bias").data.data(), hidden[0])
      .segment(dim, dim)
      .setConstant(-fit.knot);
  // h as a linear map of the first hidden layer's 2 D units.
  RowMatrixXf to_h(dim, 2 * dim);
  to_h << fit.scale * fit.a * RowMatrixXf::Identity(dim, dim),
      fit.scale * fit.b * RowMatrixXf::Identity(dim, dim);
  const auto d = static_cast<float>(dim);
  const RowMatrixXf centre_and_carry = RowMatrixXf::Identity(dim, dim) -
                                       RowMatrixXf::Constant(dim, dim, 1.0F / d) +
                                       w * Eigen::RowVectorXf::Constant(dim, 1.0F / std::sqrt(d));
  RowMap last = weight_of(t, linear_name(mlp, layers));
  if (layers == 1) {
    last.leftCols(2 * dim) = centre_and_carry * to_h;
    return;
  }
  weight_of(t, linear_name(mlp, 1)).topLeftCorner(dim, 2 * dim) = to_h;
  for (std::size_t l = 2; l < layers; ++l)
    weight_of(t, linear_name(mlp, l)).topLeftCorner(dim, dim).setIdentity();
  last.leftCols(dim) = centre_and_carry;
}

// Maps the standardised x back to the start's descriptor (up to scale): the carrier w's
// component returns to the all-ones direction.
Eigen::MatrixXf carrier_restore(const Eigen::VectorXf& w) {
  const auto dim = w.size();
  return Eigen::MatrixXf::Identity(dim, dim) +
         (Eigen::VectorXf::Constant(dim, 1.0F / std::sqrt(static_cast<float>(dim))) - w) *
             w.transpose();
}

// Sets the descriptor encoder to a square-root start (see raw_descriptor_start); returns its
// carrier direction.
Eigen::VectorXf square_root_descriptor_encoder(TensorMap& t, const ModelConfig& config,
                                               const RowMatrixXf& sample) {
  const int dim = config.descriptor_dim;
  const std::vector<int>& hidden = config.descriptor_encoder;
  const bool fits =
      config.descriptor_input == DescriptorInput::kL2Normalized && config.attentional_layers > 0 &&
      !hidden.empty() && hidden.front() >= 2 * dim &&
      std::all_of(hidden.begin() + 1, hidden.end(), [dim](int h) { return h >= dim; });
  if (!fits) {
    throw Error(
        "a square-root start needs non-negative (l2_normalized) descriptors, attention "
        "layers, and a descriptor encoder whose first hidden layer has 2 x " +
        std::to_string(dim) + " units and the others " + std::to_string(dim));
  }
  if (sample.rows() < 2) throw Error("a square-root start needs a sample of descriptors");
  SquareRootFit fit = fit_square_root(sample);
  // h dwarfs the residual d it is added to, so the layer norm sees (almost) h alone.
  const RowMatrixXf h =
      (fit.a * sample.array() + fit.b * (sample.array() - fit.knot).cwiseMax(0.0F)).matrix();
  fit.scale = kSquareRootGain * sample.sum() / std::max(h.sum(), 1e-12F);
  Eigen::VectorXf w = least_varying_direction(h, dim);
  encode_square_root(t, hidden, fit, w);
  return w;
}

}  // namespace

Eigen::VectorXf least_varying_direction(const RowMatrixXf& sample, int dim) {
  const Eigen::VectorXf ones = Eigen::VectorXf::Ones(dim) / std::sqrt(static_cast<float>(dim));
  Eigen::VectorXf w(dim);
  if (sample.rows() < 2) {
    for (int i = 0; i < dim; ++i) w[i] = i % 2 == 0 ? 1.0F : -1.0F;
  } else {
    const Eigen::MatrixXd centred =
        (sample.colwise() - sample.rowwise().mean()).cast<double>().eval();
    Eigen::MatrixXd covariance = centred.transpose() * centred;
    // The all-ones direction has zero variance after centring: lift it out of the way.
    const Eigen::VectorXd u = ones.cast<double>();
    covariance += (covariance.trace() + 1.0) * u * u.transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(covariance);
    w = eigen.eigenvectors().col(0).cast<float>();
  }
  w -= w.dot(ones) * ones;
  return w.normalized();
}

TensorMap raw_descriptor_start(const ModelConfig& config, unsigned seed, const RowMatrixXf& sample,
                               RawMapping mapping) {
  TensorMap t = random_weights(config, seed);
  const int dim = config.descriptor_dim;
  zero_linear(t, linear_name("kenc.encoder", config.keypoint_encoder.size()));
  const bool carrier = config.descriptor_input != DescriptorInput::kBitsPlusMinusOne &&
                       !config.descriptor_encoder.empty() &&
                       config.descriptor_encoder.front() >= 2 &&
                       config.descriptor_encoder.back() >= 2 && config.attentional_layers > 0;
  Eigen::MatrixXf restore = Eigen::MatrixXf::Identity(dim, dim);
  if (mapping == RawMapping::kSquareRoot) {
    restore = carrier_restore(square_root_descriptor_encoder(t, config, sample));
  } else if (carrier) {
    const Eigen::VectorXf w = least_varying_direction(sample, dim);
    const float root = std::sqrt(static_cast<float>(dim));
    const Eigen::VectorXf sum_to_carrier =
        w / root - Eigen::VectorXf::Constant(dim, 1.0F / static_cast<float>(dim));
    encode_sum_along(t, config.descriptor_encoder.size(), sum_to_carrier);
    restore = carrier_restore(w);
  } else if (!config.descriptor_encoder.empty()) {
    zero_linear(t, linear_name("denc.encoder", config.descriptor_encoder.size()));
  }
  for (auto& [name, tensor] : t) {
    if (name.find("layer_norm.") == std::string::npos) continue;
    std::fill(tensor.data.begin(), tensor.data.end(),
              name.compare(name.size() - 7, 7, ".weight") == 0 ? 1.0F : 0.0F);
  }
  for (int l = 0; l < config.attentional_layers; ++l) {
    const std::string layer = "attn_proj.layers." + std::to_string(l);
    zero_linear(t, layer + ".attn.proj");
    zero_linear(t, linear_name(layer + ".ffn.mlp", 1));
  }
  RowMap proj = weight_of(t, "final_proj");
  if (proj.rows() == proj.cols()) {
    proj = restore;
  } else {
    proj = random_unit_rows(proj.rows(), proj.cols(), seed) * restore;
  }
  fill(t, "final_proj.bias", 0.0F);
  return t;
}

TensorMap binary_start_from_float(const ModelConfig& binary, const ModelConfig& float_config,
                                  const TensorMap& float_tensors, unsigned seed) {
  const std::string what = "a binary start from '" + float_config.name + "'";
  if (!binary.binary || float_config.binary || float_config.last_activation != Activation::kNone) {
    throw Error(what +
                ": needs a binary configuration and a float model without a last activation");
  }
  if (float_config.descriptor_input != binary.descriptor_input ||
      float_config.attention != binary.attention) {
    throw Error(what + ": its inputs or attention differ from '" + binary.name + "'");
  }
  TensorMap t = random_weights(binary, seed);
  if (float_tensors.size() != t.size()) throw Error(what + ": the trunks differ");
  for (auto& [name, tensor] : t) {
    const auto it = float_tensors.find(name);
    if (it == float_tensors.end()) throw Error(what + ": it lacks '" + name + "'");
    if (name.rfind("final_proj.", 0) == 0) continue;
    if (it->second.shape != tensor.shape) throw Error(what + ": '" + name + "' differs in shape");
    tensor = it->second;
  }
  const Tensor& w = float_tensors.at("final_proj.weight");
  const Tensor& b = float_tensors.at("final_proj.bias");
  if (w.shape.size() != 2 || w.shape[1] != t.at("final_proj.weight").shape[1] ||
      b.shape != std::vector<std::int64_t>{w.shape[0]}) {
    throw Error(what + ": its final projection does not fit");
  }
  const Eigen::Map<const RowMatrixXf> weight(w.data.data(), w.shape[0], w.shape[1]);
  const Eigen::Map<const Eigen::VectorXf> bias(b.data.data(), w.shape[0]);
  const RowMatrixXf random = random_unit_rows(binary.network_output_dim(), w.shape[0], seed);
  weight_of(t, "final_proj") = random * weight;
  Eigen::Map<Eigen::VectorXf>(t.at("final_proj.bias").data.data(), binary.network_output_dim()) =
      random * bias;
  return t;
}

}  // namespace featurebooster
