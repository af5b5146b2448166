#pragma once

#include <vector>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/types.hpp"
#include "featurebooster/core/weights.hpp"

namespace featurebooster {

// The reference engine: the published network as whole-matrix Eigen products over all N
// keypoints of one image (one row per keypoint). Parameter names follow the authors'
// state_dict, so their checkpoints and ours bind the same way.
class Network {
 public:
  // Throws Error naming any missing, unexpected or wrongly shaped tensor.
  Network(const ModelConfig& config, const TensorMap& tensors);

  // geometry N x keypoint_dim, descriptors N x descriptor_dim -> N x network_output_dim() (the
  // appended input bits, if any, are the Booster's).
  RowMatrixXf forward(const RowMatrixXf& geometry, const RowMatrixXf& descriptors) const;

  // Names and shapes this configuration needs, in state_dict order.
  static std::vector<std::pair<std::string, std::vector<std::int64_t>>> parameter_shapes(
      const ModelConfig& config);

  struct Linear {
    RowMatrixXf weight;  // out x in, as torch.nn.Linear stores it
    Eigen::RowVectorXf bias;
    RowMatrixXf apply(const RowMatrixXf& x) const;
  };
  struct LayerNorm {
    Eigen::RowVectorXf gamma;
    Eigen::RowVectorXf beta;
    float eps = 1e-6F;
    void apply_in_place(RowMatrixXf& x) const;
  };
  // Linear layers with ReLU between them (not after the last).
  struct Mlp {
    std::vector<Linear> layers;
    RowMatrixXf apply(const RowMatrixXf& x) const;
  };
  struct TransformerLayer {
    Linear query, key, value, proj;
    LayerNorm attn_norm;
    Mlp ffn;
    LayerNorm ffn_norm;
  };

 private:
  RowMatrixXf attend(const TransformerLayer& layer, const RowMatrixXf& x) const;

  ModelConfig config_;
  Mlp keypoint_encoder_;
  Mlp descriptor_encoder_;  // empty when the configuration has none
  LayerNorm input_norm_;
  std::vector<TransformerLayer> layers_;
  Linear final_proj_;
};

}  // namespace featurebooster
