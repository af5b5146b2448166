// colmap_boost as a user runs it: help for every verb, one-line errors, non-zero exits.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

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

// The verbs `colmap_boost --help` lists under "Subcommands:", one per line.
std::vector<std::string> registered_verbs() {
  const auto top = colmap_boost("--help");
  EXPECT_EQ(top.status, 0);
  std::istringstream lines(
      top.output.substr(std::min(top.output.find("Subcommands:"), top.output.size())));
  std::vector<std::string> verbs;
  std::string line;
  std::getline(lines, line);  // the heading
  while (std::getline(lines, line)) {
    std::istringstream words(line);
    std::string verb;
    if (words >> verb) verbs.push_back(verb);
  }
  return verbs;
}

}  // namespace

TEST(Cli, EveryVerbDocumentsItsOptionsAndRefusesUnknownOnes) {
  const std::vector<std::string> verbs = registered_verbs();
  for (const char* verb : {"boost", "match", "pipeline", "restore", "eval_hpatches", "models"}) {
    EXPECT_NE(std::find(verbs.begin(), verbs.end(), verb), verbs.end()) << verb;
  }
  for (const std::string& verb : verbs) {
    const auto help = colmap_boost(verb + " --help");
    EXPECT_EQ(help.status, 0) << verb;
    EXPECT_NE(help.output.find(" " + verb + " [OPTIONS]"), std::string::npos) << help.output;
    // Every option says what it does: CLI11 starts descriptions at column 30, on the option's
    // line, or on the next line when the option is wider than that.
    std::istringstream lines(help.output);
    std::string line;
    int options = 0;
    bool wants_description = false;
    while (std::getline(lines, line)) {
      if (wants_description) {
        EXPECT_TRUE(line.size() > 30 && line.find_first_not_of(' ') == 30)
            << verb << ": no description after an option, but: " << line;
        wants_description = false;
        continue;
      }
      if (line.rfind("  --", 0) != 0) continue;
      ++options;
      wants_description = !(line.size() > 30 && line[29] == ' ' && line[30] != ' ');
    }
    EXPECT_FALSE(wants_description) << verb << ": the last option has no description";
    EXPECT_GT(options, 0) << verb;
    const auto unknown = colmap_boost(verb + " --no_such_option 1");
    EXPECT_NE(unknown.status, 0) << verb;
    // Missing required options are named first, else the unknown one.
    EXPECT_TRUE(unknown.output.find("--no_such_option") != std::string::npos ||
                unknown.output.find(" is required") != std::string::npos)
        << unknown.output;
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

TEST(Cli, OldSpellingsStillWorkWithANote) {
  const std::string dir = fbtest::temp_dir("cli_renamed");
  // 0.1.0's --root reaches the same option as --dataset_path: same error, plus a note.
  const auto old = colmap_boost("eval_hpatches --root " + dir + " --method orb --output_path " +
                                dir + "/x.json");
  EXPECT_NE(old.status, 0);
  EXPECT_NE(old.output.find("note: --root is deprecated"), std::string::npos) << old.output;
  EXPECT_NE(old.output.find("--dataset_path"), std::string::npos) << old.output;
  EXPECT_NE(old.output.find("no HPatches sequences"), std::string::npos) << old.output;
  const auto now = colmap_boost("eval_hpatches --dataset_path " + dir +
                                " --method orb --output_path " + dir + "/x.json");
  EXPECT_EQ(now.output.find("deprecated"), std::string::npos) << now.output;
  EXPECT_NE(now.output.find("no HPatches sequences"), std::string::npos) << now.output;
  // Both spellings at once, or neither, are refused before anything runs.
  const auto both = colmap_boost("eval_hpatches --root " + dir + " --dataset_path " + dir +
                                 " --method orb --output_path " + dir + "/x.json");
  EXPECT_NE(both.status, 0);
  EXPECT_NE(both.output.find("--root is the old spelling of --dataset_path"), std::string::npos)
      << both.output;
  const auto neither = colmap_boost("eval_hpatches --method orb --output_path " + dir + "/x.json");
  EXPECT_NE(neither.status, 0);
  EXPECT_NE(neither.output.find("--dataset_path is required"), std::string::npos) << neither.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.json"));
  // --help shows the new spelling only.
  const auto help = colmap_boost("eval_hpatches --help");
  EXPECT_NE(help.output.find("--dataset_path"), std::string::npos);
  EXPECT_EQ(help.output.find("--root"), std::string::npos) << help.output;
}
