#include "cli_options.hpp"

#include <charconv>
#include <iostream>
#include <limits>
#include <thread>

namespace {

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n > 0 ? static_cast<int>(n) : 1;
}

}  // namespace

int run_command_line(CLI::App& app, int argc, char** argv, const std::function<void()>& run) {
  try {
    app.parse(argc, argv);
    if (run) run();
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << '\n';
    return 1;
  }
  return 0;
}

CLI::Option* add_num_threads_option(CLI::App* cmd, int& num_threads,
                                    const std::string& description) {
  const CLI::Validator threads(
      [](std::string& text) -> std::string {
        int value = 0;
        const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
        if (ec != std::errc() || end != text.data() + text.size()) {
          return "--num_threads takes a whole number, not '" + text + "'";
        }
        if (value < 0) return "--num_threads must be 0 (one per core) or positive, not " + text;
        if (value > hardware_threads()) {
          std::cerr << "note: --num_threads " << value << " capped at this machine's "
                    << hardware_threads() << " cores\n";
          text = std::to_string(hardware_threads());
        }
        return "";
      },
      "0..CORES");
  return cmd->add_option("--num_threads", num_threads, description)
      ->transform(threads)
      ->capture_default_str();
}

CLI::Option* add_boolean_option(CLI::App* cmd, const std::string& name, bool& value,
                                const std::string& description) {
  return cmd->add_option(name, value, description + " (0 or 1)")
      ->check(CLI::IsMember({"0", "1", "true", "false"}))
      ->default_str(value ? "1" : "0");
}

CLI::Option* add_switch(CLI::App* cmd, const std::string& name, bool& value,
                        const std::string& description) {
  return cmd->add_flag(name, value, description)->check(CLI::IsMember({"0", "1", "true", "false"}));
}

void add_model_options(CLI::App* cmd, std::string& model, std::string& model_config,
                       const std::string& what_else) {
  const std::string models = "registry name, .safetensors, authors' .pth or JSON configuration";
  cmd->add_option("--model", model, what_else.empty() ? "A " + models : what_else + "a " + models)
      ->required();
  cmd->add_option("--model_config", model_config,
                  "Registry name or JSON configuration for a .pth not named after one");
}

CLI::Option* add_backend_option(CLI::App* cmd, std::string& backend) {
  return cmd->add_option("--backend", backend, "Engine: fast, bf16, int8 or reference")
      ->capture_default_str();
}

CLI::Option* add_renamed_option(CLI::App* cmd, const std::string& name, const std::string& old_name,
                                std::string& value, const std::string& description, bool required) {
  CLI::Option* now = cmd->add_option(name, value, description + (required ? " (required)" : ""));
  CLI::Option* old = cmd->add_option(old_name, value)->group("");
  // Option callbacks run once parsing is complete, so `now` has its final count here.
  old->each([old_name, name, now](const std::string&) {
    if (now->count() > 0) {
      throw CLI::ValidationError(old_name + " is the old spelling of " + name + ": give one");
    }
    std::cerr << "note: " << old_name << " is deprecated (it goes in 0.3); use " << name << '\n';
  });
  if (required) {
    cmd->parse_complete_callback([now, old, name] {
      if (now->count() + old->count() == 0) throw CLI::RequiredError(name);
    });
  }
  return now;
}

CLI::Option* add_colmap_path_option(CLI::App* cmd, std::string& colmap_path) {
  return cmd->add_option("--colmap_path", colmap_path,
                         "COLMAP binary, 3.8 to 4.1 (default: $COLMAP_EXE, else colmap on PATH)");
}

CLI::Option* add_random_seed_option(CLI::App* cmd, int& random_seed) {
  return cmd
      ->add_option("--random_seed", random_seed,
                   "Seed for COLMAP's RANSAC and mappers: with --num_threads 1 a run repeats "
                   "exactly; -1: COLMAP's own seeding")
      ->check(CLI::Range(-1, std::numeric_limits<int>::max()))
      ->capture_default_str();
}

CLI::Option* add_max_ratio_option(CLI::App* cmd, double& max_ratio,
                                  const std::string& description) {
  const CLI::Validator above_zero(
      [](const std::string& text) -> std::string {
        double value = 0.0;
        const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
        if (ec != std::errc() || end != text.data() + text.size() || !(value > 0.0)) {
          return "--max_ratio must be a number above 0 (1 switches the test off), not '" + text +
                 "'";
        }
        return "";
      },
      "POSITIVE");
  return cmd->add_option("--max_ratio", max_ratio, description)->check(above_zero);
}
