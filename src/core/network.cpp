#include "network.hpp"

#include <cmath>
#include <set>

#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

using Shape = std::vector<std::int64_t>;
using ShapeList = std::vector<std::pair<std::string, Shape>>;

std::string shape_text(const Shape& s) {
  std::string t = "[";
  for (std::size_t i = 0; i < s.size(); ++i) t += (i ? ", " : "") + std::to_string(s[i]);
  return t + "]";
}

// Widths of the MLP layers: [in, hidden..., out].
std::vector<int> widths(int in, const std::vector<int>& hidden, int out) {
  std::vector<int> w{in};
  w.insert(w.end(), hidden.begin(), hidden.end());
  w.push_back(out);
  return w;
}

void add_linear(ShapeList& s, const std::string& prefix, int in, int out) {
  s.push_back({prefix + ".weight", {out, in}});
  s.push_back({prefix + ".bias", {out}});
}

// torch.nn.Sequential numbering: Linear at 0, 2, 4, ... (ReLU between).
void add_mlp(ShapeList& s, const std::string& prefix, const std::vector<int>& w) {
  for (std::size_t i = 0; i + 1 < w.size(); ++i) {
    add_linear(s, prefix + "." + std::to_string(2 * i), w[i], w[i + 1]);
  }
}

void add_norm(ShapeList& s, const std::string& prefix, int dim) {
  s.push_back({prefix + ".weight", {dim}});
  s.push_back({prefix + ".bias", {dim}});
}

// Takes tensors out of the map by name, checking shapes; remembers what was used.
class Binder {
 public:
  explicit Binder(const TensorMap& tensors) : tensors_(tensors) {}

  const Tensor& take(const std::string& name, const Shape& shape) {
    const auto it = tensors_.find(name);
    if (it == tensors_.end()) {
      throw Error("weights lack tensor '" + name + "' (shape " + shape_text(shape) + ")");
    }
    if (it->second.shape != shape) {
      throw Error("tensor '" + name + "' has shape " + shape_text(it->second.shape) +
                  ", the configuration needs " + shape_text(shape));
    }
    std::int64_t numel = 1;
    for (std::int64_t d : shape) numel *= d;
    if (static_cast<std::int64_t>(it->second.data.size()) != numel) {
      throw Error("tensor '" + name + "' holds " + std::to_string(it->second.data.size()) +
                  " values, its shape " + shape_text(shape) + " needs " + std::to_string(numel));
    }
    used_.insert(name);
    return it->second;
  }
  Network::Linear linear(const std::string& prefix, int in, int out) {
    Network::Linear l;
    const Tensor& w = take(prefix + ".weight", {out, in});
    const Tensor& b = take(prefix + ".bias", {out});
    l.weight = Eigen::Map<const RowMatrixXf>(w.data.data(), out, in);
    l.bias = Eigen::Map<const Eigen::RowVectorXf>(b.data.data(), out);
    return l;
  }
  Network::Mlp mlp(const std::string& prefix, const std::vector<int>& w) {
    Network::Mlp m;
    for (std::size_t i = 0; i + 1 < w.size(); ++i) {
      m.layers.push_back(linear(prefix + "." + std::to_string(2 * i), w[i], w[i + 1]));
    }
    return m;
  }
  Network::LayerNorm norm(const std::string& prefix, int dim, float eps) {
    Network::LayerNorm n;
    n.gamma =
        Eigen::Map<const Eigen::RowVectorXf>(take(prefix + ".weight", {dim}).data.data(), dim);
    n.beta = Eigen::Map<const Eigen::RowVectorXf>(take(prefix + ".bias", {dim}).data.data(), dim);
    n.eps = eps;
    return n;
  }
  void check_all_used() const {
    std::string extra;
    for (const auto& [name, t] : tensors_) {
      if (used_.count(name) == 0) extra += (extra.empty() ? "" : ", ") + name;
    }
    if (!extra.empty())
      throw Error("weights hold tensors the configuration does not use: " + extra);
  }

 private:
  const TensorMap& tensors_;
  std::set<std::string> used_;
};

std::string layer_prefix(int l) { return "attn_proj.layers." + std::to_string(l); }

void activate(RowMatrixXf& x, Activation a) {
  switch (a) {
    case Activation::kNone:
      break;
    case Activation::kReLU:
      x = x.cwiseMax(0.0F);
      break;
    case Activation::kSigmoid:
      x = (1.0F / (1.0F + (-x.array()).exp())).matrix();
      break;
    case Activation::kTanh:
      x = x.array().tanh().matrix();
      break;
  }
}

}  // namespace

RowMatrixXf Network::Linear::apply(const RowMatrixXf& x) const {
  RowMatrixXf y = x * weight.transpose();
  y.rowwise() += bias;
  return y;
}

void Network::LayerNorm::apply_in_place(RowMatrixXf& x) const {
  const auto d = static_cast<float>(x.cols());
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    auto row = x.row(i);
    const float mean = row.sum() / d;
    row.array() -= mean;
    const float var = row.squaredNorm() / d;
    row = (row.array() / std::sqrt(var + eps) * gamma.array() + beta.array()).matrix();
  }
}

RowMatrixXf Network::Mlp::apply(const RowMatrixXf& x) const {
  RowMatrixXf y = x;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    y = layers[i].apply(y);
    if (i + 1 < layers.size()) y = y.cwiseMax(0.0F);
  }
  return y;
}

ShapeList Network::parameter_shapes(const ModelConfig& c) {
  ShapeList s;
  const int d = c.descriptor_dim;
  add_mlp(s, "kenc.encoder", widths(c.keypoint_dim, c.keypoint_encoder, d));
  if (!c.descriptor_encoder.empty()) add_mlp(s, "denc.encoder", widths(d, c.descriptor_encoder, d));
  for (int l = 0; l < c.attentional_layers; ++l) {
    const std::string p = layer_prefix(l);
    for (const char* part : {"query", "key", "value", "proj"})
      add_linear(s, p + ".attn." + part, d, d);
    add_norm(s, p + ".attn.layer_norm", d);
    add_mlp(s, p + ".ffn.mlp", {d, 2 * d, d});
    add_norm(s, p + ".ffn.layer_norm", d);
  }
  add_linear(s, "final_proj", d, c.network_output_dim());
  add_norm(s, "layer_norm", d);
  return s;
}

Network::Network(const ModelConfig& config, const TensorMap& tensors) : config_(config) {
  config_.check();
  const int d = config_.descriptor_dim;
  const float eps = config_.layer_norm_eps;
  Binder b(tensors);
  keypoint_encoder_ =
      b.mlp("kenc.encoder", widths(config_.keypoint_dim, config_.keypoint_encoder, d));
  if (!config_.descriptor_encoder.empty()) {
    descriptor_encoder_ = b.mlp("denc.encoder", widths(d, config_.descriptor_encoder, d));
  }
  for (int l = 0; l < config_.attentional_layers; ++l) {
    const std::string p = layer_prefix(l);
    TransformerLayer t;
    t.query = b.linear(p + ".attn.query", d, d);
    t.key = b.linear(p + ".attn.key", d, d);
    t.value = b.linear(p + ".attn.value", d, d);
    t.proj = b.linear(p + ".attn.proj", d, d);
    t.attn_norm = b.norm(p + ".attn.layer_norm", d, eps);
    t.ffn = b.mlp(p + ".ffn.mlp", {d, 2 * d, d});
    t.ffn_norm = b.norm(p + ".ffn.layer_norm", d, eps);
    layers_.push_back(std::move(t));
  }
  final_proj_ = b.linear("final_proj", d, config_.network_output_dim());
  input_norm_ = b.norm("layer_norm", d, eps);
  b.check_all_used();
}

// Attention-free transformer (AFT-simple): each channel pools the values of all keypoints with
// softmax weights over the keys, and every keypoint gates that pooled value by sigmoid(query).
// The vanilla variant is standard scaled dot-product multi-head attention.
RowMatrixXf Network::attend(const TransformerLayer& t, const RowMatrixXf& x) const {
  const RowMatrixXf q = t.query.apply(x);
  const RowMatrixXf k = t.key.apply(x);
  const RowMatrixXf v = t.value.apply(x);
  RowMatrixXf mixed(x.rows(), x.cols());
  if (config_.attention == Attention::kAFT) {
    const Eigen::RowVectorXf k_max = k.colwise().maxCoeff();
    const RowMatrixXf weights = (k.rowwise() - k_max).array().exp().matrix();
    const Eigen::RowVectorXf pooled =
        weights.cwiseProduct(v).colwise().sum().cwiseQuotient(weights.colwise().sum());
    const RowMatrixXf gate = (1.0F / (1.0F + (-q.array()).exp())).matrix();
    mixed = gate.array().rowwise() * pooled.array();
  } else {
    const int heads = config_.num_heads;
    const Eigen::Index dh = x.cols() / heads;
    const float scale = 1.0F / std::sqrt(static_cast<float>(dh));
    for (int h = 0; h < heads; ++h) {
      const Eigen::Index c0 = h * dh;
      RowMatrixXf scores = q.middleCols(c0, dh) * k.middleCols(c0, dh).transpose() * scale;
      const Eigen::VectorXf row_max = scores.rowwise().maxCoeff();
      scores = (scores.colwise() - row_max).array().exp().matrix();
      const Eigen::VectorXf row_sum = scores.rowwise().sum();
      scores = scores.array().colwise() / row_sum.array();
      mixed.middleCols(c0, dh) = scores * v.middleCols(c0, dh);
    }
  }
  RowMatrixXf out = t.proj.apply(mixed) + x;
  t.attn_norm.apply_in_place(out);
  return out;
}

RowMatrixXf Network::forward(const RowMatrixXf& geometry, const RowMatrixXf& descriptors) const {
  const Eigen::Index n = descriptors.rows();
  if (n == 0) return RowMatrixXf(0, config_.network_output_dim());
  // Self-boosting: residual descriptor MLP plus the geometry embedding.
  RowMatrixXf x = descriptors;
  if (!descriptor_encoder_.layers.empty()) x += descriptor_encoder_.apply(descriptors);
  x += keypoint_encoder_.apply(geometry);
  // Cross-boosting over all keypoints of the image.
  if (!layers_.empty()) {
    input_norm_.apply_in_place(x);
    for (const auto& t : layers_) {
      x = attend(t, x);
      RowMatrixXf ff = t.ffn.apply(x) + x;
      t.ffn_norm.apply_in_place(ff);
      x = std::move(ff);
    }
  }
  RowMatrixXf y = final_proj_.apply(x);
  activate(y, config_.last_activation);
  if (config_.l2_normalization) {
    for (Eigen::Index i = 0; i < y.rows(); ++i) {
      // torch.nn.functional.normalize divides by max(norm, 1e-12).
      y.row(i) /= std::max(y.row(i).norm(), 1e-12F);
    }
  }
  return y;
}

}  // namespace featurebooster
