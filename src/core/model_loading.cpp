#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/weights.hpp"
#include "file_io.hpp"
#include "network.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;
constexpr const char* kConfigKey = "featurebooster_config";

bool has_extension(const std::string& path, const std::string& ext) {
  return fs::path(path).extension() == ext;
}

// A .pth carries no configuration: take it from `config`, or from a registry file name.
// The authors' SIFT checkpoints (.pth) were trained on L2 SIFT; a COLMAP database holds
// RootSIFT bytes. Given a registry configuration, they get L2 SIFT back as their input; a JSON
// configuration says its own recipe.
ModelConfig with_authors_recipe(const std::string& path, ModelConfig c) {
  if (has_extension(path, ".pth") && c.feature == "sift" &&
      c.descriptor_input == DescriptorInput::kL2Normalized) {
    c.descriptor_input = DescriptorInput::kL2FromRootSiftBytes;
  }
  return c;
}

ModelConfig config_for_file(const std::string& path, const std::string& config) {
  if (!config.empty()) {
    return is_registry_model(config) ? with_authors_recipe(path, registry_model(config))
                                     : resolve_config(config);
  }
  const std::string stem = fs::path(path).stem().string();
  if (is_registry_model(stem)) return with_authors_recipe(path, registry_model(stem));
  throw Error("cannot tell the configuration of '" + path +
              "': name the file after a published model (e.g. SIFT+Boost-F.pth) or pass "
              "--model_config NAME_OR_JSON");
}

// A NaN or infinite weight makes every output NaN, which would be written out as descriptors
// without a word: refuse it here, naming the tensor, the one place every loader passes.
void check_finite_weights(const TensorMap& tensors, const std::string& path) {
  for (const auto& [name, t] : tensors) {
    const auto bad =
        std::find_if(t.data.begin(), t.data.end(), [](float v) { return !std::isfinite(v); });
    if (bad != t.data.end()) {
      throw Error(path + ": tensor '" + name + "' holds " +
                  (std::isnan(*bad) ? "NaN" : "infinite") + " values (first at element " +
                  std::to_string(bad - t.data.begin()) + "); the weights are corrupt");
    }
  }
}

LoadedModel load_tensors_and_config(const std::string& path, const std::string& config) {
  LoadedModel m;
  m.weights_path = path;
  if (has_extension(path, ".pth") || has_extension(path, ".pt")) {
    m.tensors = read_torch_checkpoint(path);
    m.config = config_for_file(path, config);
    return m;
  }
  if (!has_extension(path, ".safetensors")) {
    throw Error("'" + path + "': expected a .safetensors, .pth or .json model file");
  }
  SafetensorsFile file = read_safetensors(path);
  m.tensors = std::move(file.tensors);
  const auto it = file.metadata.find(kConfigKey);
  if (!config.empty() || it == file.metadata.end()) {
    m.config = config_for_file(path, config);
  } else {
    try {
      m.config = ModelConfig::from_json(nlohmann::json::parse(it->second));
    } catch (const nlohmann::json::exception& e) {
      throw Error(path + ": metadata '" + kConfigKey + "' is not valid JSON: " + e.what());
    } catch (const Error& e) {
      throw Error(path + ": metadata '" + kConfigKey + "': " + e.what());
    }
  }
  return m;
}

LoadedModel load_weights_file(const std::string& path, const std::string& config) {
  LoadedModel m = load_tensors_and_config(path, config);
  check_finite_weights(m.tensors, path);
  return m;
}

// A user's JSON configuration; "weights" is a path relative to the JSON file.
LoadedModel load_json_model(const std::string& path) {
  const ModelConfig config = resolve_config(path);
  std::ifstream in(path);
  const nlohmann::json j = nlohmann::json::parse(in);
  if (!j.contains("weights")) {
    throw Error("configuration '" + path + "' names no weights: add \"weights\": \"FILE\"");
  }
  if (!j.at("weights").is_string()) {
    throw Error("configuration '" + path + "': \"weights\" must be a file name (a string)");
  }
  fs::path weights = j.at("weights").get<std::string>();
  if (weights.is_relative()) weights = fs::path(path).parent_path() / weights;
  LoadedModel m = load_weights_file(weights.string(), path);
  m.config = config;
  return m;
}

std::string find_default_weights(const std::string& name) {
  std::string searched;
  for (const auto& dir : model_search_path()) {
    for (const char* ext : {".safetensors", ".pth"}) {
      const fs::path candidate = fs::path(dir) / (name + ext);
      if (detail::file_exists(candidate.string())) return candidate.string();
    }
    searched += (searched.empty() ? "" : ", ") + dir;
  }
  throw Error("no weights installed for '" + name + "' (searched " + searched +
              "); give a weights file, or add its folder to FEATUREBOOSTER_MODEL_PATH");
}

}  // namespace

std::vector<std::string> model_search_path() {
  std::vector<std::string> dirs;
  if (const char* env = std::getenv("FEATUREBOOSTER_MODEL_PATH")) {
    std::string s = env;
    std::size_t start = 0;
    while (start <= s.size()) {
      const std::size_t end = std::min(s.find(':', start), s.size());
      if (end > start) dirs.push_back(s.substr(start, end - start));
      start = end + 1;
    }
  }
  dirs.emplace_back(FEATUREBOOSTER_MODEL_DIR);
  return dirs;
}

LoadedModel load_model(const std::string& model, const std::string& config) {
  std::error_code ec;
  const fs::file_status status = fs::status(model, ec);
  if (fs::is_directory(status)) throw Error("model '" + model + "' is a folder, not a file");
  if (fs::exists(status) && !fs::is_regular_file(status)) {
    throw Error("model '" + model + "' is not a regular file");
  }
  if (detail::file_exists(model)) {
    return has_extension(model, ".json") ? load_json_model(model)
                                         : load_weights_file(model, config);
  }
  if (is_registry_model(model)) {
    return load_weights_file(find_default_weights(model), config.empty() ? model : config);
  }
  if (model.find('/') != std::string::npos || fs::path(model).has_extension()) {
    throw Error("model file '" + model + "' does not exist");
  }
  registry_model(model);  // throws the unknown-name error listing the published models
  throw Error("unknown model '" + model + "'");
}

void save_model(const std::string& path, const ModelConfig& config, const TensorMap& tensors) {
  const Network check(config, tensors);  // refuses tensors that do not fit the configuration
  (void)check;
  write_safetensors(path, tensors, {{kConfigKey, config.to_json().dump()}});
}

TensorMap random_weights(const ModelConfig& config, unsigned seed) {
  std::mt19937 rng(seed);
  TensorMap out;
  float bound = 0.1F;  // a Linear bias shares the bound of the weight listed just before it
  for (const auto& [name, shape] : Network::parameter_shapes(config)) {
    Tensor t;
    t.shape = shape;
    t.data.resize(static_cast<std::size_t>(shape.size() == 2 ? shape[0] * shape[1] : shape[0]));
    const bool is_norm = name.find("layer_norm") != std::string::npos;
    float centre = 0.0F;
    if (is_norm) {
      bound = 0.1F;
      centre = name.compare(name.size() - 7, 7, ".weight") == 0 ? 1.0F : 0.0F;
    } else if (shape.size() == 2) {
      bound = 1.0F / std::sqrt(static_cast<float>(shape[1]));
    }
    std::uniform_real_distribution<float> dist(centre - bound, centre + bound);
    for (float& v : t.data) v = dist(rng);
    out.emplace(name, std::move(t));
  }
  return out;
}

}  // namespace featurebooster
