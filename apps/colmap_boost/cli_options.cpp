#include "cli_options.hpp"

#include <charconv>
#include <iostream>
#include <thread>

namespace {

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n > 0 ? static_cast<int>(n) : 1;
}

}  // namespace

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

CLI::Option* add_colmap_path_option(CLI::App* cmd, std::string& colmap_path) {
  return cmd->add_option("--colmap_path", colmap_path,
                         "COLMAP binary, 3.8 to 4.1 (default: $COLMAP_EXE, else colmap on PATH)");
}
