#include "torch_model.hpp"

#include <cmath>

#include "fastap.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

// torch.nn.Sequential of Linear layers with ReLU between: Linear at 0, 2, 4, ...
torch::nn::Sequential mlp(const std::vector<int>& widths) {
  torch::nn::Sequential s;
  for (std::size_t i = 0; i + 1 < widths.size(); ++i) {
    s->push_back(torch::nn::Linear(widths[i], widths[i + 1]));
    if (i + 2 < widths.size()) s->push_back(torch::nn::ReLU());
  }
  return s;
}

std::vector<int> widths(int in, const std::vector<int>& hidden, int out) {
  std::vector<int> w{in};
  w.insert(w.end(), hidden.begin(), hidden.end());
  w.push_back(out);
  return w;
}

torch::nn::LayerNorm layer_norm(int dim, float eps) {
  return torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(eps));
}

}  // namespace

TorchBoosterImpl::TorchBoosterImpl(const ModelConfig& config) : config_(config) {
  config_.check();
  const int d = config_.descriptor_dim;
  const float eps = config_.layer_norm_eps;
  auto kenc = register_module("kenc", std::make_shared<torch::nn::Module>());
  kenc_ = kenc->register_module("encoder",
                                mlp(widths(config_.keypoint_dim, config_.keypoint_encoder, d)));
  if (!config_.descriptor_encoder.empty()) {
    auto denc = register_module("denc", std::make_shared<torch::nn::Module>());
    denc_ = denc->register_module("encoder", mlp(widths(d, config_.descriptor_encoder, d)));
  }
  auto attn_proj = register_module("attn_proj", std::make_shared<torch::nn::Module>());
  auto layers = attn_proj->register_module("layers", std::make_shared<torch::nn::Module>());
  for (int l = 0; l < config_.attentional_layers; ++l) {
    auto layer = layers->register_module(std::to_string(l), std::make_shared<torch::nn::Module>());
    auto attn = layer->register_module("attn", std::make_shared<torch::nn::Module>());
    auto ffn = layer->register_module("ffn", std::make_shared<torch::nn::Module>());
    Layer t;
    t.query = attn->register_module("query", torch::nn::Linear(d, d));
    t.key = attn->register_module("key", torch::nn::Linear(d, d));
    t.value = attn->register_module("value", torch::nn::Linear(d, d));
    t.proj = attn->register_module("proj", torch::nn::Linear(d, d));
    t.attn_norm = attn->register_module("layer_norm", layer_norm(d, eps));
    t.ffn = ffn->register_module("mlp", mlp({d, 2 * d, d}));
    t.ffn_norm = ffn->register_module("layer_norm", layer_norm(d, eps));
    layers_.push_back(t);
  }
  final_proj_ = register_module("final_proj", torch::nn::Linear(d, config_.network_output_dim()));
  layer_norm_ = register_module("layer_norm", layer_norm(d, eps));
}

torch::Tensor TorchBoosterImpl::attend(std::size_t l, const torch::Tensor& x) {
  Layer& t = layers_[l];  // LibTorch modules are called through non-const handles
  const torch::Tensor q = t.query->forward(x);
  const torch::Tensor k = t.key->forward(x);
  const torch::Tensor v = t.value->forward(x);
  torch::Tensor mixed;
  if (config_.attention == Attention::kAFT) {
    // Softmax of the keys over the keypoints, per channel; sigmoid(query) gates the pool.
    const torch::Tensor pooled = (torch::softmax(k, 0) * v).sum(0, true);
    mixed = torch::sigmoid(q) * pooled;
  } else {
    const int64_t heads = config_.num_heads;
    const int64_t dh = x.size(1) / heads;
    const auto split = [&](const torch::Tensor& m) {
      return m.view({x.size(0), heads, dh}).transpose(0, 1);
    };
    const torch::Tensor scores =
        torch::matmul(split(q), split(k).transpose(1, 2)) / std::sqrt(static_cast<double>(dh));
    mixed = torch::matmul(torch::softmax(scores, -1), split(v))
                .transpose(0, 1)
                .reshape({x.size(0), x.size(1)});
  }
  return t.attn_norm->forward(t.proj->forward(mixed) + x);
}

torch::Tensor TorchBoosterImpl::projection(const torch::Tensor& geometry,
                                           const torch::Tensor& descriptors) {
  torch::Tensor x = descriptors;
  if (denc_) x = x + denc_->forward(descriptors);
  x = x + kenc_->forward(geometry);
  if (!layers_.empty()) {
    x = layer_norm_->forward(x);
    for (std::size_t l = 0; l < layers_.size(); ++l) {
      x = attend(l, x);
      x = layers_[l].ffn_norm->forward(layers_[l].ffn->forward(x) + x);
    }
  }
  return final_proj_->forward(x);
}

torch::Tensor TorchBoosterImpl::forward(const torch::Tensor& geometry,
                                        const torch::Tensor& descriptors) {
  torch::Tensor y = projection(geometry, descriptors);
  switch (config_.last_activation) {
    case Activation::kNone:
      break;
    case Activation::kReLU:
      y = torch::relu(y);
      break;
    case Activation::kSigmoid:
      y = torch::sigmoid(y);
      break;
    case Activation::kTanh:
      y = torch::tanh(y);
      break;
  }
  if (config_.l2_normalization) {
    y = torch::nn::functional::normalize(y, torch::nn::functional::NormalizeFuncOptions().dim(1));
  }
  if (config_.append_input_bits) y = torch::cat({y, descriptors}, 1);
  if (config_.append_input_weight > 0.0F) {
    // As Booster::boost: the unit input, weighted, after the unit output, the row unit again.
    const double w = config_.append_input_weight;
    const torch::Tensor unit = torch::nn::functional::normalize(
        descriptors, torch::nn::functional::NormalizeFuncOptions().dim(1));
    y = torch::cat({y, w * unit}, 1) / std::sqrt(1.0 + w * w);
  }
  return y;
}

TensorMap TorchBoosterImpl::export_tensors() const {
  TensorMap out;
  for (const auto& p : named_parameters()) {
    const torch::Tensor t = p.value().detach().to(torch::kCPU, torch::kFloat32).contiguous();
    Tensor e;
    e.shape.assign(t.sizes().begin(), t.sizes().end());
    e.data.assign(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
    out.emplace(p.key(), std::move(e));
  }
  return out;
}

void TorchBoosterImpl::import_tensors(const TensorMap& tensors) {
  torch::NoGradGuard no_grad;
  auto params = named_parameters();
  if (params.size() != tensors.size()) {
    throw Error("weights hold " + std::to_string(tensors.size()) + " tensors, the model has " +
                std::to_string(params.size()));
  }
  for (auto& p : params) {
    const auto it = tensors.find(p.key());
    if (it == tensors.end()) throw Error("weights lack tensor '" + p.key() + "'");
    const std::vector<int64_t> shape(p.value().sizes().begin(), p.value().sizes().end());
    if (it->second.shape != shape) throw Error("tensor '" + p.key() + "' has the wrong shape");
    p.value().copy_(
        torch::from_blob(const_cast<float*>(it->second.data.data()), shape, torch::kFloat32));
  }
}

std::vector<torch::Tensor> trainable_parameters(TorchBooster& model, bool projection_only) {
  std::vector<torch::Tensor> trained;
  for (auto& p : model->named_parameters()) {
    const bool trains = !projection_only || p.key().rfind("final_proj.", 0) == 0;
    p.value().set_requires_grad(trains);
    if (trains) trained.push_back(p.value());
  }
  return trained;
}

torch::Tensor relaxed_hamming(TorchBooster& model, const torch::Tensor& geometry1,
                              const torch::Tensor& descriptors1, const torch::Tensor& geometry2,
                              const torch::Tensor& descriptors2, double sharpness) {
  torch::Tensor d =
      annealed_binary_distances(model->projection(geometry1, descriptors1),
                                model->projection(geometry2, descriptors2), sharpness);
  if (model->config().append_input_bits) d = d + binary_distances(descriptors1, descriptors2);
  return d;
}

}  // namespace featurebooster
