#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "featurebooster/core/config.hpp"

namespace featurebooster {

// A float32 tensor, row-major.
struct Tensor {
  std::vector<std::int64_t> shape;
  std::vector<float> data;
};
using TensorMap = std::map<std::string, Tensor>;

struct SafetensorsFile {
  TensorMap tensors;
  std::map<std::string, std::string> metadata;
};

// safetensors: 8-byte little-endian header length, JSON header, raw little-endian data.
SafetensorsFile read_safetensors(const std::string& path);
// Writes atomically (temporary file, then rename); metadata values are strings.
void write_safetensors(const std::string& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata);

// torch.save zip checkpoints holding a state_dict of float32 tensors. The pickle is
// interpreted by a restricted reader: no code runs, unknown opcodes or globals are refused.
TensorMap read_torch_checkpoint(const std::string& path);

// The weights and configuration of `model` (see Booster::load for what `model` may be).
struct LoadedModel {
  ModelConfig config;
  TensorMap tensors;
  std::string weights_path;
};
LoadedModel load_model(const std::string& model, const std::string& config = "");

// Checks the tensors against the configuration and writes them as safetensors, with the
// configuration in the metadata under "featurebooster_config".
void save_model(const std::string& path, const ModelConfig& config, const TensorMap& tensors);

// Weights drawn like torch.nn.Linear's default initialisation (uniform +-1/sqrt(fan_in)),
// LayerNorm scales near 1: deterministic for a seed. For tests, benchmarks, training starts.
TensorMap random_weights(const ModelConfig& config, unsigned seed);

// Directories searched for a registry name's default weights, in order.
std::vector<std::string> model_search_path();

}  // namespace featurebooster
