#pragma once

#include <vector>

#include "fast/kernels.hpp"
#include "featurebooster/core/config.hpp"
#include "featurebooster/core/weights.hpp"

namespace featurebooster::fast {

// The fast engine: the reference network's arithmetic over row tiles of keypoints, with packed
// weights, SIMD kernels chosen at run time, fused bias/activation/residual, and the AFT
// pooling accumulated per tile in the same pass that computes the keys and values. Tiles are
// fixed (kTileRows) and their partial pools are combined in tile order, so the output does not
// depend on the thread count. Attention-free (AFT) models only; the reference engine runs the
// multi-head variant.
class FastNetwork {
 public:
  static constexpr int kTileRows = 64;
  static bool supports(const ModelConfig& config);

  // `tensors` must already have been checked by the reference Network (names, shapes).
  // Reduced precision applies to the descriptor-width products (descriptor encoder,
  // attention, feed-forward, final projection) and to the geometry encoder after its first
  // layer, which reads the raw geometry and stays float32; int8 keeps the final projection
  // in float32 too (its rounding would land directly in the output).
  FastNetwork(const ModelConfig& config, const TensorMap& tensors, Precision precision, Isa isa);

  // Row-major geometry n x keypoint_dim, descriptors n x descriptor_dim -> out n x
  // network_output_dim() (the appended input bits, if any, are the Booster's).
  void forward(const float* geometry, const float* descriptors, int n, float* out,
               int threads) const;

  Isa isa() const { return isa_; }
  Precision precision() const { return precision_; }

 private:
  struct Norm {
    std::vector<float> gamma, beta;
  };
  struct Layer {
    PackedLinear query_key_value, proj, ffn_in, ffn_out;  // query_key_value: 3d outputs
    Norm attn_norm, ffn_norm;
  };
  struct Scratch;
  struct Pools;

  void self_boost(const float* geometry, const float* descriptors, int rows, float* x,
                  Scratch& s) const;
  void keys_values(std::size_t layer, const float* x, int rows, float* gates, float* pool_max,
                   float* pool_sum, float* pool_acc, Scratch& s) const;
  void cross_boost(std::size_t layer, const PackedLinear& proj, const float* pooled,
                   const float* gates, int rows, float* x, Scratch& s) const;
  void finish(const float* x, int rows, float* out) const;
  void mlp(const std::vector<PackedLinear>& layers, const float* in, int in_stride, int rows,
           const float* residual, float* out, int out_stride, Scratch& s) const;
  void layer_norm(const Norm& norm, float* x, int rows) const;

  ModelConfig config_;
  Precision precision_;
  Isa isa_;
  bool fused_aft_;  // the AFT step in the query/key/value product's epilogue (linear_aft)
  std::vector<PackedLinear> keypoint_encoder_, descriptor_encoder_;
  Norm input_norm_;
  std::vector<Layer> layers_;
  PackedLinear final_proj_;
};

}  // namespace featurebooster::fast
