// colmap_boost as a user runs it: help for every verb, one-line errors, non-zero exits.
#include <filesystem>
#include <fstream>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

int line_count(const std::string& s) {
  return static_cast<int>(std::count(s.begin(), s.end(), '\n'));
}

}  // namespace

TEST(Cli, EveryVerbDocumentsItsOptions) {
  const auto top = colmap_boost("--help");
  EXPECT_EQ(top.status, 0);
  for (const char* verb : {"convert", "models", "boost_image"}) {
    EXPECT_NE(top.output.find(verb), std::string::npos) << verb;
  }
  const auto convert = colmap_boost("convert --help");
  EXPECT_EQ(convert.status, 0);
  for (const char* option : {"--input_path", "--output_path", "--model_config"}) {
    EXPECT_NE(convert.output.find(option), std::string::npos) << option;
  }
  const auto boost = colmap_boost("boost_image --help");
  for (const char* option : {"--image_path", "--model", "--output_path", "--max_num_features"}) {
    EXPECT_NE(boost.output.find(option), std::string::npos) << option;
  }
}

TEST(Cli, BadInputGivesOneLineErrorAndNonZeroExit) {
  const std::string dir = fbtest::temp_dir("cli_errors");
  const auto unknown = colmap_boost("models --model SIFT+Boost-Z");
  EXPECT_NE(unknown.status, 0);
  EXPECT_EQ(line_count(unknown.output), 1) << unknown.output;
  EXPECT_EQ(unknown.output.rfind("error: unknown model 'SIFT+Boost-Z'", 0), 0U) << unknown.output;

  fbtest::write_bytes(dir + "/broken.pth", "PK not really a zip");
  const auto broken = colmap_boost("convert --input_path " + dir + "/broken.pth --output_path " +
                                   dir + "/out.safetensors --model_config SIFT+Boost-F");
  EXPECT_NE(broken.status, 0);
  EXPECT_EQ(line_count(broken.output), 1) << broken.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/out.safetensors"));  // nothing half-written

  const auto missing = colmap_boost("convert --output_path x.safetensors");
  EXPECT_NE(missing.status, 0);
  EXPECT_NE(missing.output.find("--input_path"), std::string::npos);
}

TEST(Cli, ConvertHandMadeCheckpointAndListModels) {
  const std::string dir = fbtest::temp_dir("cli_convert");
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.attentional_layers = 1;
  const fb::TensorMap w = fb::random_weights(c, 3);
  fbtest::write_bytes(dir + "/mine.pth", fbtest::make_torch_checkpoint(w));
  std::ofstream(dir + "/mine.json") << c.to_json().dump();
  const auto r = colmap_boost("convert --input_path " + dir + "/mine.pth --output_path " + dir +
                              "/mine.safetensors --model_config " + dir + "/mine.json");
  ASSERT_EQ(r.status, 0) << r.output;
  const fb::SafetensorsFile f = fb::read_safetensors(dir + "/mine.safetensors");
  EXPECT_EQ(f.tensors.size(), w.size());
  EXPECT_EQ(f.tensors.at("final_proj.weight").data, w.at("final_proj.weight").data);
  EXPECT_EQ(fb::Booster::load(dir + "/mine.safetensors").config().attentional_layers, 1);

  const auto list = colmap_boost("models");
  EXPECT_EQ(list.status, 0);
  for (const auto& name : fb::registry_model_names()) {
    EXPECT_NE(list.output.find(name), std::string::npos) << name;
  }
}
