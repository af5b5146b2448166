#include "featurebooster/core/config.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>

#include "featurebooster/core/error.hpp"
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
    {DescriptorInput::kFloat, "float"},
    {DescriptorInput::kL2FromRootSiftBytes, "l2_from_rootsift_bytes"}};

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

// Every key a model configuration may hold: what to_json() writes, "base" (a registry entry
// the other keys override) and "weights" (a user JSON's weights file, read by load_model).
// Anything else is most likely a typo that would silently leave a default in place.
constexpr const char* kConfigKeys[] = {
    "name", "feature", "keypoint_dim", "keypoint_encoder", "descriptor_dim", "descriptor_encoder",
    "attentional_layers", "attention", "num_heads", "last_activation", "l2_normalization",
    "output_dim", "binary", "append_input_bits", "append_input_weight", "layer_norm_eps",
    "geometry", "descriptor_input", "opencv_size_divisor", "match", "reduced_precision",
    // not written by to_json():
    "base", "weights"};
constexpr const char* kMatchKeys[] = {"max_ratio", "max_distance"};

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

template <std::size_t N>
void refuse_unknown_keys(const json& j, const char* const (&known)[N], const std::string& where) {
  for (const auto& item : j.items()) {
    const std::string& key = item.key();
    if (std::any_of(std::begin(known), std::end(known), [&](const char* k) { return key == k; })) {
      continue;
    }
    std::string closest;
    std::size_t best = 3;  // suggest only near misses
    std::string all;
    for (const char* k : known) {
      all += std::string(all.empty() ? "" : ", ") + k;
      const std::size_t d = edit_distance(key, k);
      if (d < best) {
        best = d;
        closest = k;
      }
    }
    throw Error(where + ": unknown key '" + key + "'" +
                (closest.empty() ? "" : " (did you mean '" + closest + "'?)") +
                "; known keys: " + all);
  }
}

[[noreturn]] void field_error(const std::string& key, const std::string& message) {
  throw Error("configuration field '" + key + "' " + message);
}

// JSON integers are 64-bit; get<int>() would silently truncate 99999999999. Integers must
// also be written as integers: 4.5 layers is an error, not 4.
int json_int(const json& v, const std::string& key, const char* expected) {
  if (!v.is_number_integer()) field_error(key, expected);
  const bool fits =
      v.is_number_unsigned()
          ? v.get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<int>::max())
          : v.get<std::int64_t>() >= std::numeric_limits<int>::min() &&
                v.get<std::int64_t>() <= std::numeric_limits<int>::max();
  if (!fits) field_error(key, "holds " + v.dump() + ", which does not fit a 32-bit integer");
  return static_cast<int>(v.get<std::int64_t>());
}

// A finite number within a float's range (1e39 would become infinity).
double json_number(const json& v, const std::string& key) {
  if (!v.is_number()) field_error(key, "must be a number");
  const double d = v.get<double>();
  if (!std::isfinite(d) || std::abs(d) > std::numeric_limits<float>::max()) {
    field_error(key, "holds " + v.dump() + ", which is not a finite number");
  }
  return d;
}

void read_int(const json& j, const char* key, int& out) {
  if (j.contains(key)) out = json_int(j.at(key), key, "must be an integer");
}

void read_int_list(const json& j, const char* key, std::vector<int>& out) {
  if (!j.contains(key)) return;
  const json& v = j.at(key);
  if (!v.is_array()) field_error(key, "must be a list of integers");
  std::vector<int> values;
  for (const json& item : v) values.push_back(json_int(item, key, "must be a list of integers"));
  out = std::move(values);
}

void read_float(const json& j, const char* key, float& out) {
  if (j.contains(key)) out = static_cast<float>(json_number(j.at(key), key));
}

void read_bool(const json& j, const char* key, bool& out) {
  if (!j.contains(key)) return;
  if (!j.at(key).is_boolean()) field_error(key, "must be true or false");
  out = j.at(key).get<bool>();
}

std::string json_string(const json& j, const char* key) {
  if (!j.at(key).is_string()) field_error(key, "must be a string");
  return j.at(key).get<std::string>();
}

void read_string(const json& j, const char* key, std::string& out) {
  if (j.contains(key)) out = json_string(j, key);
}

void read_string_list(const json& j, const char* key, std::vector<std::string>& out) {
  if (!j.contains(key)) return;
  const json& v = j.at(key);
  if (!v.is_array() ||
      !std::all_of(v.begin(), v.end(), [](const json& s) { return s.is_string(); })) {
    field_error(key, "must be a list of strings");
  }
  out = v.get<std::vector<std::string>>();
}

template <typename Enum, std::size_t N>
void read_enum(const json& j, const char* key, const EnumName<Enum> (&table)[N], Enum& out) {
  if (j.contains(key)) out = parse_enum(table, json_string(j, key), key);
}

void check_match(const MatchDefaults& m, const std::string& where) {
  if (m.max_ratio && !(*m.max_ratio > 0.0 && *m.max_ratio <= 1.0)) {
    throw Error(where + "match.max_ratio must be in (0, 1], got " + std::to_string(*m.max_ratio));
  }
  if (m.max_distance && !(std::isfinite(*m.max_distance) && *m.max_distance >= 0.0)) {
    throw Error(where + "match.max_distance must be a finite number >= 0, got " +
                std::to_string(*m.max_distance));
  }
}

MatchDefaults parse_match(const json& j) {
  if (!j.is_object()) field_error("match", "must be an object");
  refuse_unknown_keys(j, kMatchKeys, "configuration field 'match'");
  MatchDefaults m;
  if (j.contains("max_ratio")) m.max_ratio = json_number(j.at("max_ratio"), "match.max_ratio");
  if (j.contains("max_distance")) {
    m.max_distance = json_number(j.at("max_distance"), "match.max_distance");
  }
  check_match(m, "configuration field ");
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

// Fills `c` from `j`, leaving fields that `j` does not mention untouched. Every value is
// checked for its type and for fitting its field; ModelConfig::check() judges the ranges.
void apply_json(const json& j, ModelConfig& c) {
  refuse_unknown_keys(j, kConfigKeys, "model configuration");
  read_string(j, "name", c.name);
  if (j.contains("feature")) {
    read_string(j, "feature", c.feature);
    const json& f = feature_entry(c.feature);  // the registry's own data: trusted
    c.geometry = parse_enum(kGeometries, f.at("geometry").get<std::string>(), "geometry");
    c.descriptor_input = parse_enum(kDescriptorInputs, f.at("descriptor_input").get<std::string>(),
                                    "descriptor_input");
    c.opencv_size_divisor = f.value("opencv_size_divisor", 1.0F);
    c.descriptor_dim = f.at("descriptor_dim").get<int>();
    c.match = parse_match(f.at("match"));
  }
  read_int(j, "keypoint_dim", c.keypoint_dim);
  read_int_list(j, "keypoint_encoder", c.keypoint_encoder);
  read_int(j, "descriptor_dim", c.descriptor_dim);
  read_int_list(j, "descriptor_encoder", c.descriptor_encoder);
  read_int(j, "attentional_layers", c.attentional_layers);
  read_int(j, "num_heads", c.num_heads);
  read_bool(j, "l2_normalization", c.l2_normalization);
  read_int(j, "output_dim", c.output_dim);
  read_bool(j, "binary", c.binary);
  read_bool(j, "append_input_bits", c.append_input_bits);
  read_float(j, "append_input_weight", c.append_input_weight);
  read_float(j, "layer_norm_eps", c.layer_norm_eps);
  read_float(j, "opencv_size_divisor", c.opencv_size_divisor);
  read_enum(j, "attention", kAttentions, c.attention);
  read_enum(j, "last_activation", kActivations, c.last_activation);
  read_enum(j, "geometry", kGeometries, c.geometry);
  read_enum(j, "descriptor_input", kDescriptorInputs, c.descriptor_input);
  if (j.contains("match")) c.match = parse_match(j.at("match"));
  read_string_list(j, "reduced_precision", c.reduced_precision);
}

void require(bool ok, const std::string& name, const std::string& message) {
  if (!ok) throw Error("configuration '" + name + "': " + message);
}

}  // namespace

void ModelConfig::check() const {
  const std::string& n = name.empty() ? std::string("(unnamed)") : name;
  // Sane upper bounds: far above any published model, far below sizes whose weights or
  // activations could not be allocated (a typo of 99999 must not try to).
  constexpr int kMaxWidth = 65536;
  constexpr int kMaxLayers = 64;
  const auto in_range = [&](int value, int low, int high, const char* key) {
    require(value >= low && value <= high, n,
            std::string(key) + " must be between " + std::to_string(low) + " and " +
                std::to_string(high) + ", got " + std::to_string(value));
  };
  in_range(keypoint_dim, 1, kMaxWidth, "keypoint_dim");
  in_range(descriptor_dim, 1, kMaxWidth, "descriptor_dim");
  in_range(output_dim, 1, kMaxWidth, "output_dim");
  in_range(attentional_layers, 0, kMaxLayers, "attentional_layers");
  for (const auto* list : {&keypoint_encoder, &descriptor_encoder}) {
    const char* key = list == &keypoint_encoder ? "keypoint_encoder" : "descriptor_encoder";
    require(list->size() <= static_cast<std::size_t>(kMaxLayers), n,
            std::string(key) + " has " + std::to_string(list->size()) + " layers (at most " +
                std::to_string(kMaxLayers) + ")");
    for (int w : *list) in_range(w, 1, kMaxWidth, key);
  }
  require(!binary || output_dim % 8 == 0, n, "binary output_dim must be a multiple of 8");
  require(!append_input_bits || (binary && descriptor_input == DescriptorInput::kBitsPlusMinusOne),
          n, "append_input_bits needs binary input and output");
  require(std::isfinite(append_input_weight) && append_input_weight >= 0.0F, n,
          "append_input_weight must be a finite number >= 0");
  require(append_input_weight == 0.0F || (!binary && l2_normalization), n,
          "append_input_weight needs float, L2-normalised output (binary models append bits)");
  require(!appends_input() || network_output_dim() >= 1, n,
          "an appended input: output_dim must exceed descriptor_dim");
  in_range(num_heads, 1, descriptor_dim, "num_heads");
  require(attention != Attention::kMultiHead || descriptor_dim % num_heads == 0, n,
          "num_heads must divide descriptor_dim");
  require(std::isfinite(layer_norm_eps) && layer_norm_eps > 0.0F, n,
          "layer_norm_eps must be a finite positive number");
  const int geometry_width = geometry == GeometryInput::kXYScore ? 3 : 4;
  require(keypoint_dim == geometry_width, n,
          "keypoint_dim " + std::to_string(keypoint_dim) + " does not match the geometry recipe (" +
              std::to_string(geometry_width) + " columns)");
  require(std::isfinite(opencv_size_divisor) && opencv_size_divisor > 0.0F, n,
          "opencv_size_divisor must be a finite positive number");
  check_match(match, "configuration '" + n + "': ");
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
  j["append_input_bits"] = append_input_bits;
  j["append_input_weight"] = append_input_weight;
  j["layer_norm_eps"] = layer_norm_eps;
  j["geometry"] = enum_name(kGeometries, geometry);
  j["descriptor_input"] = enum_name(kDescriptorInputs, descriptor_input);
  j["opencv_size_divisor"] = opencv_size_divisor;
  j["match"] = match_defaults_to_json(match);
  j["reduced_precision"] = reduced_precision;
  return j;
}

ModelConfig ModelConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw Error("a model configuration must be a JSON object");
  ModelConfig c;
  if (j.contains("base")) c = registry_model(json_string(j, "base"));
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

nlohmann::json match_defaults_to_json(const MatchDefaults& m) {
  json j = json::object();
  if (m.max_ratio) j["max_ratio"] = *m.max_ratio;
  if (m.max_distance) j["max_distance"] = *m.max_distance;
  return j;
}

MatchDefaults match_defaults_from_json(const nlohmann::json& j) { return parse_match(j); }

MatchDefaults registry_feature_match(const std::string& feature) {
  return parse_match(feature_entry(feature).at("match"));
}

ModelConfig resolve_config(const std::string& name_or_json_path) {
  if (is_registry_model(name_or_json_path)) return registry_model(name_or_json_path);
  std::error_code ec;
  // A folder opens as a stream on Linux and would be reported as invalid JSON.
  if (std::filesystem::is_directory(name_or_json_path, ec)) {
    throw Error("configuration '" + name_or_json_path + "' is a folder, not a file");
  }
  std::ifstream in(name_or_json_path);
  if (!in) return registry_model(name_or_json_path);  // reports the unknown name
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw Error("configuration file '" + name_or_json_path + "' is not valid JSON: " + e.what());
  }
  try {
    return ModelConfig::from_json(j);
  } catch (const Error& e) {
    throw Error("configuration file '" + name_or_json_path + "': " + e.what());
  }
}

}  // namespace featurebooster
