#include "featurebooster/config.hpp"

#include <algorithm>
#include <fstream>
#include <type_traits>

#include "featurebooster/error.hpp"
#include "registry_data.hpp"

namespace featurebooster {
namespace {

using nlohmann::json;

const json& registry() {
  static const json parsed = json::parse(detail::registry_json());
  return parsed;
}

template <typename Enum>
struct EnumName {
  Enum value;
  const char* name;
};

constexpr EnumName<Activation> kActivations[] = {{Activation::kNone, "none"},
                                                 {Activation::kReLU, "relu"},
                                                 {Activation::kSigmoid, "sigmoid"},
                                                 {Activation::kTanh, "tanh"}};
constexpr EnumName<Attention> kAttentions[] = {{Attention::kAFT, "aft"},
                                               {Attention::kMultiHead, "multihead"}};
constexpr EnumName<GeometryInput> kGeometries[] = {
    {GeometryInput::kXYScaleOrientation, "xy_scale_orientation"},
    {GeometryInput::kXYScore, "xy_score"}};
constexpr EnumName<DescriptorInput> kDescriptorInputs[] = {
    {DescriptorInput::kL2Normalized, "l2_normalized"},
    {DescriptorInput::kBitsPlusMinusOne, "bits_pm1"},
    {DescriptorInput::kFloat, "float"}};

template <typename Enum, std::size_t N>
Enum parse_enum(const EnumName<Enum> (&table)[N], const std::string& text, const char* field) {
  for (const auto& entry : table) {
    if (text == entry.name) return entry.value;
  }
  std::string allowed;
  for (const auto& entry : table) allowed += std::string(allowed.empty() ? "" : ", ") + entry.name;
  throw Error("configuration field '" + std::string(field) + "': unknown value '" + text +
              "' (expected one of: " + allowed + ")");
}

template <typename Enum, std::size_t N>
std::string enum_name(const EnumName<Enum> (&table)[N], Enum value) {
  for (const auto& entry : table) {
    if (entry.value == value) return entry.name;
  }
  return "?";
}

// Integers must be written as integers: 4.5 layers is an error, not 4.
bool integral_json(const json& v) {
  if (v.is_array()) return std::all_of(v.begin(), v.end(), integral_json);
  return v.is_number_integer();
}

template <typename T>
void read_field(const json& j, const char* key, T& out) {
  if (!j.contains(key)) return;
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    if (!integral_json(j.at(key)))
      throw Error("configuration field '" + std::string(key) + "' must be an integer");
  }
  if constexpr (std::is_same_v<T, std::vector<int>>) {
    if (!j.at(key).is_array() || !integral_json(j.at(key))) {
      throw Error("configuration field '" + std::string(key) + "' must be a list of integers");
    }
  }
  try {
    out = j.at(key).get<T>();
  } catch (const json::exception& e) {
    throw Error("configuration field '" + std::string(key) + "': " + e.what());
  }
}

MatchDefaults parse_match(const json& j) {
  MatchDefaults m;
  if (j.contains("max_ratio")) m.max_ratio = j.at("max_ratio").get<double>();
  if (j.contains("max_distance")) m.max_distance = j.at("max_distance").get<double>();
  return m;
}

std::string join_names(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

const json& feature_entry(const std::string& feature) {
  const json& features = registry().at("features");
  if (!features.contains(feature)) {
    throw Error("unknown feature '" + feature +
                "' (known: " + join_names(registry_feature_names()) + ")");
  }
  return features.at(feature);
}

// Fills `c` from `j`, leaving fields that `j` does not mention untouched.
void apply_json(const json& j, ModelConfig& c) {
  read_field(j, "name", c.name);
  if (j.contains("feature")) {
    read_field(j, "feature", c.feature);
    const json& f = feature_entry(c.feature);
    c.geometry = parse_enum(kGeometries, f.at("geometry").get<std::string>(), "geometry");
    c.descriptor_input = parse_enum(kDescriptorInputs, f.at("descriptor_input").get<std::string>(),
                                    "descriptor_input");
    c.opencv_size_divisor = f.value("opencv_size_divisor", 1.0F);
    c.descriptor_dim = f.at("descriptor_dim").get<int>();
    c.match = parse_match(f.at("match"));
  }
  read_field(j, "keypoint_dim", c.keypoint_dim);
  read_field(j, "keypoint_encoder", c.keypoint_encoder);
  read_field(j, "descriptor_dim", c.descriptor_dim);
  read_field(j, "descriptor_encoder", c.descriptor_encoder);
  read_field(j, "attentional_layers", c.attentional_layers);
  read_field(j, "num_heads", c.num_heads);
  read_field(j, "l2_normalization", c.l2_normalization);
  read_field(j, "output_dim", c.output_dim);
  read_field(j, "binary", c.binary);
  read_field(j, "layer_norm_eps", c.layer_norm_eps);
  read_field(j, "opencv_size_divisor", c.opencv_size_divisor);
  if (j.contains("attention")) {
    c.attention = parse_enum(kAttentions, j.at("attention").get<std::string>(), "attention");
  }
  if (j.contains("last_activation")) {
    c.last_activation =
        parse_enum(kActivations, j.at("last_activation").get<std::string>(), "last_activation");
  }
  if (j.contains("geometry")) {
    c.geometry = parse_enum(kGeometries, j.at("geometry").get<std::string>(), "geometry");
  }
  if (j.contains("descriptor_input")) {
    c.descriptor_input = parse_enum(kDescriptorInputs, j.at("descriptor_input").get<std::string>(),
                                    "descriptor_input");
  }
  if (j.contains("match")) c.match = parse_match(j.at("match"));
  read_field(j, "reduced_precision", c.reduced_precision);
}

void require(bool ok, const std::string& name, const std::string& message) {
  if (!ok) throw Error("configuration '" + name + "': " + message);
}

}  // namespace

void ModelConfig::check() const {
  const std::string& n = name.empty() ? std::string("(unnamed)") : name;
  require(keypoint_dim > 0, n, "keypoint_dim must be positive");
  require(descriptor_dim > 0, n, "descriptor_dim must be positive");
  require(output_dim > 0, n, "output_dim must be positive");
  require(attentional_layers >= 0, n, "attentional_layers must be >= 0");
  for (int w : keypoint_encoder) require(w > 0, n, "keypoint_encoder widths must be positive");
  for (int w : descriptor_encoder) require(w > 0, n, "descriptor_encoder widths must be positive");
  require(!binary || output_dim % 8 == 0, n, "binary output_dim must be a multiple of 8");
  require(attention != Attention::kMultiHead || (num_heads > 0 && descriptor_dim % num_heads == 0),
          n, "num_heads must divide descriptor_dim");
  require(layer_norm_eps > 0.0F, n, "layer_norm_eps must be positive");
  const int geometry_width = geometry == GeometryInput::kXYScore ? 3 : 4;
  require(keypoint_dim == geometry_width, n,
          "keypoint_dim " + std::to_string(keypoint_dim) + " does not match the geometry recipe (" +
              std::to_string(geometry_width) + " columns)");
  require(opencv_size_divisor > 0.0F, n, "opencv_size_divisor must be positive");
  for (const std::string& p : reduced_precision)
    require(p == "bf16" || p == "int8", n, "reduced_precision holds bf16 or int8, not '" + p + "'");
}

nlohmann::json ModelConfig::to_json() const {
  json j;
  j["name"] = name;
  j["feature"] = feature;
  j["keypoint_dim"] = keypoint_dim;
  j["keypoint_encoder"] = keypoint_encoder;
  j["descriptor_dim"] = descriptor_dim;
  j["descriptor_encoder"] = descriptor_encoder;
  j["attentional_layers"] = attentional_layers;
  j["attention"] = enum_name(kAttentions, attention);
  j["num_heads"] = num_heads;
  j["last_activation"] = enum_name(kActivations, last_activation);
  j["l2_normalization"] = l2_normalization;
  j["output_dim"] = output_dim;
  j["binary"] = binary;
  j["layer_norm_eps"] = layer_norm_eps;
  j["geometry"] = enum_name(kGeometries, geometry);
  j["descriptor_input"] = enum_name(kDescriptorInputs, descriptor_input);
  j["opencv_size_divisor"] = opencv_size_divisor;
  json m = json::object();
  if (match.max_ratio) m["max_ratio"] = *match.max_ratio;
  if (match.max_distance) m["max_distance"] = *match.max_distance;
  j["match"] = m;
  j["reduced_precision"] = reduced_precision;
  return j;
}

ModelConfig ModelConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw Error("a model configuration must be a JSON object");
  ModelConfig c;
  if (j.contains("base")) c = registry_model(j.at("base").get<std::string>());
  apply_json(j, c);
  c.check();
  return c;
}

std::vector<std::string> registry_model_names() {
  std::vector<std::string> names;
  for (const auto& item : registry().at("models").items()) names.push_back(item.key());
  return names;
}

std::vector<std::string> registry_feature_names() {
  std::vector<std::string> names;
  for (const auto& item : registry().at("features").items()) names.push_back(item.key());
  return names;
}

bool is_registry_model(const std::string& name) { return registry().at("models").contains(name); }

ModelConfig registry_model(const std::string& name) {
  if (!is_registry_model(name)) {
    throw Error("unknown model '" + name +
                "' (published models: " + join_names(registry_model_names()) +
                "; or give a .safetensors, .pth or .json path)");
  }
  ModelConfig c;
  c.name = name;
  apply_json(registry().at("models").at(name), c);
  c.check();
  return c;
}

MatchDefaults registry_feature_match(const std::string& feature) {
  return parse_match(feature_entry(feature).at("match"));
}

ModelConfig resolve_config(const std::string& name_or_json_path) {
  if (is_registry_model(name_or_json_path)) return registry_model(name_or_json_path);
  std::ifstream in(name_or_json_path);
  if (!in) return registry_model(name_or_json_path);  // reports the unknown name
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw Error("configuration file '" + name_or_json_path + "' is not valid JSON: " + e.what());
  }
  return ModelConfig::from_json(j);
}

}  // namespace featurebooster
