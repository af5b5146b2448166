#include "warm_start.hpp"

#include <cmath>
#include <random>
#include <string>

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
std::string last_linear(const std::string& mlp, std::size_t hidden_layers) {
  return mlp + "." + std::to_string(2 * hidden_layers);
}

}  // namespace

TensorMap raw_descriptor_start(const ModelConfig& config, unsigned seed) {
  TensorMap t = random_weights(config, seed);
  zero_linear(t, last_linear("kenc.encoder", config.keypoint_encoder.size()));
  if (!config.descriptor_encoder.empty())
    zero_linear(t, last_linear("denc.encoder", config.descriptor_encoder.size()));
  for (auto& [name, tensor] : t) {
    if (name.find("layer_norm.") == std::string::npos) continue;
    std::fill(tensor.data.begin(), tensor.data.end(),
              name.compare(name.size() - 7, 7, ".weight") == 0 ? 1.0F : 0.0F);
  }
  for (int l = 0; l < config.attentional_layers; ++l) {
    const std::string layer = "attn_proj.layers." + std::to_string(l);
    zero_linear(t, layer + ".attn.proj");
    zero_linear(t, last_linear(layer + ".ffn.mlp", 1));
  }
  Tensor& proj = t.at("final_proj.weight");
  const auto rows = static_cast<std::size_t>(proj.shape[0]);
  const auto cols = static_cast<std::size_t>(proj.shape[1]);
  std::mt19937 rng(seed + 1U);
  std::normal_distribution<float> gauss(0.0F, 1.0F);
  for (std::size_t r = 0; r < rows; ++r) {
    float* row = proj.data.data() + r * cols;
    if (rows == cols) {
      for (std::size_t c = 0; c < cols; ++c) row[c] = r == c ? 1.0F : 0.0F;
      continue;
    }
    float norm = 0.0F;
    for (std::size_t c = 0; c < cols; ++c) {
      row[c] = gauss(rng);
      norm += row[c] * row[c];
    }
    for (std::size_t c = 0; c < cols; ++c) row[c] /= std::sqrt(norm);
  }
  fill(t, "final_proj.bias", 0.0F);
  return t;
}

}  // namespace featurebooster
