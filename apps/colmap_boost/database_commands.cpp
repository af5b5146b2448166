#include <featurebooster/featurebooster.hpp>
#include <iostream>

#include "cli_options.hpp"
#include "cli_progress.hpp"
#include "commands.hpp"

namespace {

namespace fb = featurebooster;

void add_database_option(CLI::App* cmd, std::string& path) {
  cmd->add_option("--database_path", path, "COLMAP database")->required()->check(CLI::ExistingFile);
}

}  // namespace

void add_boost_command(CLI::App& app) {
  auto o = std::make_shared<fb::BoostDatabaseOptions>();
  CLI::App* cmd = app.add_subcommand(
      "boost", "Boost the SIFT descriptors of a COLMAP database (one transaction; originals kept)");
  add_database_option(cmd, o->database_path);
  add_model_options(cmd, o->model, o->model_config);
  cmd->add_option("--output_database_path", o->output_database_path,
                  "Write the boosted database here and leave the input untouched");
  add_num_threads_option(cmd, o->num_threads);
  add_backend_option(cmd, o->backend);
  cmd->callback([o] {
    o->progress = progress_printer("boost", "images");
    const fb::BoostDatabaseSummary s = fb::boost_database(*o);
    std::cout << "boosted " << s.num_images << " images, " << s.num_keypoints << " keypoints with "
              << s.state.model << " (" << s.state.kind << ", " << s.state.width << ") in "
              << s.seconds << " s -> "
              << (o->output_database_path.empty() ? o->database_path : o->output_database_path)
              << '\n';
    if (s.num_featureless_images > 0) {
      std::cout << s.num_featureless_images << " images without keypoints (empty blobs)\n";
    }
  });
}

void add_restore_command(CLI::App& app) {
  auto path = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand("restore", "Put a boosted database's original SIFT back");
  add_database_option(cmd, *path);
  cmd->callback([path] {
    const std::size_t n = fb::restore_database(*path);  // nothing is printed when it fails
    std::cout << "restored the original descriptors of " << n << " images\n";
  });
}
