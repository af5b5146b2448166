#pragma once

#include <torch/torch.h>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/weights.hpp"

namespace featurebooster {

// The trainer's model: the same network as the native engine, in LibTorch, with the same
// parameter names (the authors' state_dict layout), so weights move both ways unchanged.
class TorchBoosterImpl : public torch::nn::Module {
 public:
  explicit TorchBoosterImpl(const ModelConfig& config);
  // geometry N x keypoint_dim, descriptors N x descriptor_dim -> N x output_dim (after the
  // last activation and L2 normalisation, then the input's bits where the configuration
  // appends them; binarisation is left to the loss).
  torch::Tensor forward(const torch::Tensor& geometry, const torch::Tensor& descriptors);
  // The final projection's output, before the last activation and L2 normalisation: what a
  // binary model's signs are taken of (see annealed_binary_distances()).
  torch::Tensor projection(const torch::Tensor& geometry, const torch::Tensor& descriptors);

  const ModelConfig& config() const { return config_; }
  TensorMap export_tensors() const;               // float32, for save_model()
  void import_tensors(const TensorMap& tensors);  // shapes checked, every parameter set

 private:
  torch::Tensor attend(std::size_t layer, const torch::Tensor& x);
  ModelConfig config_;
  torch::nn::Sequential kenc_{nullptr}, denc_{nullptr};
  struct Layer {
    torch::nn::Linear query{nullptr}, key{nullptr}, value{nullptr}, proj{nullptr};
    torch::nn::LayerNorm attn_norm{nullptr}, ffn_norm{nullptr};
    torch::nn::Sequential ffn{nullptr};
  };
  std::vector<Layer> layers_;
  torch::nn::Linear final_proj_{nullptr};
  torch::nn::LayerNorm layer_norm_{nullptr};
};
TORCH_MODULE(TorchBooster);

// The parameters to optimise: all of them, or (projection_only) final_proj's alone, the rest
// frozen (no gradients), so that a binary model learns its hash of a fixed trunk's output.
std::vector<torch::Tensor> trainable_parameters(TorchBooster& model, bool projection_only);

// A binary model's Hamming distances between two images' keypoints on signs relaxed at
// `sharpness` (annealed_binary_distances() of the projections), plus the appended input bits'
// exact distances where the configuration appends them: what forward()'s bits give as the
// sharpness grows.
torch::Tensor relaxed_hamming(TorchBooster& model, const torch::Tensor& geometry1,
                              const torch::Tensor& descriptors1, const torch::Tensor& geometry2,
                              const torch::Tensor& descriptors2, double sharpness);

}  // namespace featurebooster
