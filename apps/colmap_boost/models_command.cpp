#include <featurebooster/featurebooster.hpp>
#include <iomanip>
#include <iostream>

#include "commands.hpp"

namespace {

std::string match_text(const featurebooster::MatchDefaults& m) {
  std::ostringstream s;
  if (m.max_ratio) s << "ratio " << *m.max_ratio;
  if (m.max_distance) s << (s.tellp() > 0 ? ", " : "") << "distance " << *m.max_distance;
  return s.str();
}

void run_models(const std::string& model) {
  if (!model.empty()) {
    std::cout << featurebooster::resolve_config(model).to_json().dump(2) << '\n';
    return;
  }
  std::cout << std::left << std::setw(20) << "model" << std::setw(12) << "feature" << std::setw(8)
            << "layers" << std::setw(10) << "output"
            << "match defaults\n";
  for (const auto& name : featurebooster::registry_model_names()) {
    const auto c = featurebooster::registry_model(name);
    std::cout << std::setw(20) << name << std::setw(12) << c.feature << std::setw(8)
              << c.attentional_layers << std::setw(10)
              << (std::to_string(c.output_dim) + (c.binary ? " bits" : " f32"))
              << match_text(c.match) << '\n';
  }
}

}  // namespace

void add_models_command(CLI::App& app) {
  auto model = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand("models", "List the published configurations, or show one");
  cmd->add_option("--model", *model, "Registry name or JSON file: print its full configuration");
  cmd->callback([model] { run_models(*model); });
}
