#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace featurebooster {

enum class Activation { kNone, kReLU, kSigmoid, kTanh };
enum class Attention { kAFT, kMultiHead };  // kMultiHead: the supplement's vanilla variant
enum class GeometryInput { kXYScaleOrientation, kXYScore };
// How a feature's stored descriptors become the network's input. kL2FromRootSiftBytes is for
// networks trained on L2 SIFT (the authors' checkpoints) fed from `colmap feature_extractor`'s
// bytes, which hold round(512 sqrt(L1 SIFT)): (u / 512)^2, L2-normalised, gives L2 SIFT back.
enum class DescriptorInput { kL2Normalized, kBitsPlusMinusOne, kFloat, kL2FromRootSiftBytes };

struct MatchDefaults {
  std::optional<double> max_ratio;     // Lowe's ratio test
  std::optional<double> max_distance;  // Hamming bits (binary) or L2 (float)
};

// Everything needed to build and use one booster; the registry holds the published ones.
struct ModelConfig {
  std::string name;
  std::string feature;  // key of the registry's feature table ("sift", "orb", ...)
  int keypoint_dim = 4;
  std::vector<int> keypoint_encoder;
  int descriptor_dim = 128;
  std::vector<int> descriptor_encoder;  // empty: no descriptor MLP
  int attentional_layers = 4;
  Attention attention = Attention::kAFT;
  int num_heads = 4;  // only for Attention::kMultiHead
  Activation last_activation = Activation::kNone;
  bool l2_normalization = true;
  int output_dim = 128;
  bool binary = false;  // output thresholded at 0 and packed LSB-first
  // Binary in and out: the extractor's own bits follow the network's in the output, so that the
  // Hamming distance adds theirs (ORB's pyramid duplicates of one corner stay apart where the
  // network alone makes them alike). output_dim counts both.
  bool append_input_bits = false;
  // Float in and out (L2-normalised output): the input descriptor, L2-normalised and scaled by
  // this weight, follows the network's, and the whole row is L2-normalised again, so that the
  // squared distance is (network's + weight^2 * input's) / (1 + weight^2). 0: not appended.
  float append_input_weight = 0.0F;
  float layer_norm_eps = 1e-6F;
  GeometryInput geometry = GeometryInput::kXYScaleOrientation;
  DescriptorInput descriptor_input = DescriptorInput::kL2Normalized;
  float opencv_size_divisor = 1.0F;  // cv::KeyPoint::size / divisor = network scale input
  MatchDefaults match;
  // Reduced-precision backends ("bf16", "int8") measured within 0.5 MMA@3 points of float32
  // for the default weights (model cards); others are refused unless forced.
  std::vector<std::string> reduced_precision;

  bool appends_input() const { return append_input_bits || append_input_weight > 0.0F; }
  // The final projection's width: output_dim less the appended input.
  int network_output_dim() const { return output_dim - (appends_input() ? descriptor_dim : 0); }
  // Throws featurebooster::Error naming the first inconsistent field.
  void check() const;
  nlohmann::json to_json() const;
  // Keys absent from `j` come from `base` (a registry entry named by j["base"], if any).
  static ModelConfig from_json(const nlohmann::json& j);
};

// The published configurations (data in src/core/registry.json).
std::vector<std::string> registry_model_names();
std::vector<std::string> registry_feature_names();
bool is_registry_model(const std::string& name);
ModelConfig registry_model(const std::string& name);  // throws for an unknown name
// Match defaults of a raw feature ("sift", "rootsift", "orb", ...).
MatchDefaults registry_feature_match(const std::string& feature);
// Match defaults as JSON ({"max_ratio": 0.85}; a test that is off has no key) and back; reading
// refuses unknown keys and values out of range.
nlohmann::json match_defaults_to_json(const MatchDefaults& m);
MatchDefaults match_defaults_from_json(const nlohmann::json& j);
// A registry name or a path to a user JSON configuration.
ModelConfig resolve_config(const std::string& name_or_json_path);

}  // namespace featurebooster
