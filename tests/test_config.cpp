// The registry of published configurations and user JSON configurations.
#include <fstream>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

TEST(Registry, PublishedTableIsReproduced) {
  struct Row {
    const char* name;
    int keypoint_dim;
    std::vector<int> kenc;
    int descriptor_dim;
    std::vector<int> denc;
    int layers;
    fb::Activation last;
    bool l2;
    int output;
    bool binary;
  };
  const fb::Activation tanh = fb::Activation::kTanh;
  const fb::Activation none = fb::Activation::kNone;
  const std::vector<Row> table = {
      {"ORB+Boost-B", 4, {32, 64, 128, 256}, 256, {512, 256}, 4, tanh, false, 256, true},
      // The project's: ORB+Boost-B's network, then ORB's own 256 bits.
      {"ORB+Boost-B512", 4, {32, 64, 128, 256}, 256, {512, 256}, 4, tanh, false, 512, true},
      {"SIFT+Boost-F", 4, {32, 64, 128, 128}, 128, {256, 128}, 4, none, true, 128, false},
      {"SIFT+Boost-B", 4, {32, 64, 128, 128}, 128, {256, 128}, 4, tanh, false, 256, true},
      {"SIFT+Boost-B512", 4, {32, 64, 128, 128}, 128, {256, 128}, 4, tanh, false, 512, true},
      {"SuperPoint+Boost-F", 3, {32, 64, 128, 256}, 256, {256, 256}, 9, none, true, 256, false},
      {"SuperPoint+Boost-B", 3, {32, 64, 128, 256}, 256, {256, 256}, 9, tanh, false, 256, true},
      {"ALIKE+Boost-F", 3, {32, 64, 128, 128}, 128, {256, 128}, 9, none, true, 128, false},
      {"ALIKE+Boost-B", 3, {32, 64, 128, 128}, 128, {256, 128}, 9, tanh, false, 256, true},
  };
  EXPECT_EQ(fb::registry_model_names().size(), table.size());
  for (const Row& r : table) {
    SCOPED_TRACE(r.name);
    const fb::ModelConfig c = fb::registry_model(r.name);
    EXPECT_EQ(c.keypoint_dim, r.keypoint_dim);
    EXPECT_EQ(c.keypoint_encoder, r.kenc);
    EXPECT_EQ(c.descriptor_dim, r.descriptor_dim);
    EXPECT_EQ(c.descriptor_encoder, r.denc);
    EXPECT_EQ(c.attentional_layers, r.layers);
    EXPECT_EQ(c.last_activation, r.last);
    EXPECT_EQ(c.l2_normalization, r.l2);
    EXPECT_EQ(c.output_dim, r.output);
    EXPECT_EQ(c.binary, r.binary);
    EXPECT_EQ(c.attention, fb::Attention::kAFT);
    EXPECT_EQ(c.append_input_bits, std::string(r.name) == "ORB+Boost-B512");
  }
}

TEST(Registry, RecipesAndMatchDefaultsFollowThePaper) {
  const fb::ModelConfig orb = fb::registry_model("ORB+Boost-B");
  EXPECT_EQ(orb.descriptor_input, fb::DescriptorInput::kBitsPlusMinusOne);
  EXPECT_FLOAT_EQ(orb.opencv_size_divisor, 31.0F);
  EXPECT_EQ(orb.match.max_distance, 50.0);
  EXPECT_EQ(fb::registry_model("SIFT+Boost-F").match.max_ratio, 0.85);
  EXPECT_EQ(fb::registry_model("SIFT+Boost-B").match.max_ratio, 0.8);
  EXPECT_EQ(fb::registry_feature_match("sift").max_ratio, 0.8);
  EXPECT_EQ(fb::registry_feature_match("orb").max_distance, 45.0);
  EXPECT_EQ(fb::registry_model("ALIKE+Boost-F").geometry, fb::GeometryInput::kXYScore);
}

TEST(Registry, UnknownNamesAreRefusedWithTheKnownOnes) {
  try {
    fb::registry_model("SIFT+Boost-X");
    FAIL() << "no error";
  } catch (const fb::Error& e) {
    EXPECT_NE(std::string(e.what()).find("SIFT+Boost-F"), std::string::npos) << e.what();
  }
  EXPECT_THROW(fb::Booster::load("NoSuchModel"), fb::Error);
  EXPECT_THROW(fb::registry_feature_match("surf"), fb::Error);
}

TEST(Config, JsonRoundTripAndUserConfigurationWithBase) {
  for (const auto& name : fb::registry_model_names()) {
    const fb::ModelConfig c = fb::registry_model(name);
    EXPECT_EQ(fb::ModelConfig::from_json(c.to_json()).to_json(), c.to_json()) << name;
  }
  const std::string dir = fbtest::temp_dir("config");
  std::ofstream(dir + "/mine.json") << R"({"base": "SIFT+Boost-F", "name": "mine",
      "attentional_layers": 2, "attention": "multihead", "num_heads": 8})";
  const fb::ModelConfig mine = fb::resolve_config(dir + "/mine.json");
  EXPECT_EQ(mine.name, "mine");
  EXPECT_EQ(mine.attentional_layers, 2);
  EXPECT_EQ(mine.attention, fb::Attention::kMultiHead);
  EXPECT_EQ(mine.descriptor_dim, 128);  // from the base
  // A descriptor of a new kind, described from scratch.
  std::ofstream(dir + "/new.json") << R"({"name": "mydesc", "feature": "alike",
      "keypoint_dim": 3, "descriptor_dim": 64, "keypoint_encoder": [16], "descriptor_encoder": [],
      "attentional_layers": 1, "output_dim": 64, "last_activation": "none"})";
  const fb::ModelConfig fresh = fb::resolve_config(dir + "/new.json");
  EXPECT_EQ(fresh.keypoint_dim, 3);
  EXPECT_TRUE(fresh.descriptor_encoder.empty());
  const fb::Booster booster = fb::Booster::from_tensors(fresh, fb::random_weights(fresh, 1));
  EXPECT_EQ(booster.boost(fb::RowMatrixXf::Zero(5, 3), fb::RowMatrixXf::Ones(5, 64)).cols(), 64);
}

TEST(Config, InconsistentFieldsAreNamed) {
  auto error_of = [](const std::string& text) -> std::string {
    try {
      fb::ModelConfig::from_json(nlohmann::json::parse(text));
    } catch (const fb::Error& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(
      error_of(R"({"base": "SIFT+Boost-F", "last_activation": "gelu"})").find("last_activation"),
      std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-B", "output_dim": 250})").find("multiple of 8"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-F", "keypoint_dim": 3})").find("keypoint_dim"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-F", "attention": "multihead", "num_heads": 3})")
                .find("num_heads"),
            std::string::npos);
  EXPECT_NE(
      error_of(R"({"base": "SIFT+Boost-F", "descriptor_dim": "wide"})").find("descriptor_dim"),
      std::string::npos);
  EXPECT_NE(error_of("[1, 2]").find("JSON object"), std::string::npos);
  // Appended input bits: only bits after bits, and the network keeps a width of its own.
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-B", "append_input_bits": true, "output_dim": 384})")
                .find("binary input and output"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"base": "ORB+Boost-B", "append_input_bits": true})").find("exceed"),
            std::string::npos);
  const fb::ModelConfig appended = fb::ModelConfig::from_json(
      nlohmann::json::parse(R"({"base": "ORB+Boost-B", "append_input_bits": true,
                                "output_dim": 512})"));
  EXPECT_EQ(appended.network_output_dim(), 256);
  EXPECT_EQ(fb::ModelConfig::from_json(appended.to_json()).to_json(), appended.to_json());
  // An appended weighted input: float, unit output only, a weight >= 0, a width of its own.
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-B", "append_input_weight": 0.5, "output_dim": 384})")
                .find("float, L2-normalised output"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-F", "append_input_weight": -1, "output_dim": 256})")
                .find(">= 0"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-F", "append_input_weight": 0.5})").find("exceed"),
            std::string::npos);
  const fb::ModelConfig weighted = fb::ModelConfig::from_json(nlohmann::json::parse(
      R"({"base": "SIFT+Boost-F", "append_input_weight": 0.5, "output_dim": 256})"));
  EXPECT_EQ(weighted.network_output_dim(), 128);
  EXPECT_EQ(fb::ModelConfig::from_json(weighted.to_json()).append_input_weight, 0.5F);
  EXPECT_NE(
      error_of(R"({"base": "SIFT+Boost-F", "attentional_layers": 4.5})").find("must be an integer"),
      std::string::npos);
  EXPECT_NE(error_of(R"({"base": "SIFT+Boost-F", "keypoint_encoder": [32, 64.5]})")
                .find("list of integers"),
            std::string::npos);
}
