#include <featurebooster/featurebooster.hpp>
#include <iostream>

#include "commands.hpp"

namespace {

struct ConvertOptions {
  std::string input_path;
  std::string output_path;
  std::string model_config;
};

void run_convert(const ConvertOptions& o) {
  const featurebooster::LoadedModel m = featurebooster::load_model(o.input_path, o.model_config);
  featurebooster::save_model(o.output_path, m.config, m.tensors);
  std::cout << "wrote " << o.output_path << " (" << m.config.name << ", " << m.tensors.size()
            << " tensors)\n";
}

}  // namespace

void add_convert_command(CLI::App& app) {
  auto opts = std::make_shared<ConvertOptions>();
  CLI::App* cmd = app.add_subcommand(
      "convert", "Convert an authors' .pth checkpoint (or any loadable model) to .safetensors");
  cmd->add_option("--input_path", opts->input_path, "Checkpoint to read (.pth, .safetensors)")
      ->required();
  cmd->add_option("--output_path", opts->output_path, "The .safetensors file to write")->required();
  cmd->add_option("--model_config", opts->model_config,
                  "Registry name or JSON configuration (default: from the input's file name)");
  cmd->callback([opts] { run_convert(*opts); });
}
