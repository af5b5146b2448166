#include <featurebooster/colmap/eth_features.hpp>
#include <featurebooster/colmap/hloc_files.hpp>
#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <iostream>

#include "commands.hpp"

namespace fb = featurebooster;

namespace {

// --format: the ETH benchmark's folders (the default, as before) or hloc's HDF5 files.
CLI::Option* add_format_option(CLI::App* cmd, std::string& format) {
  return cmd->add_option("--format", format, "eth (folders of .bin files) or hloc (HDF5 files)")
      ->capture_default_str()
      ->check(CLI::IsMember({"eth", "hloc"}));
}

CLI::Option* add_matches_path_option(CLI::App* cmd, std::string& path, const std::string& what) {
  return cmd->add_option("--matches_path", path, "With --format hloc: " + what);
}

void refuse_matches_for_eth(const std::string& format, const std::string& matches_path) {
  if (format == "eth" && !matches_path.empty()) {
    throw fb::Error("--matches_path goes with --format hloc (the ETH layout holds no matches)");
  }
}

std::string pairs_text(const fb::HlocTransferSummary& s) {
  return ", " + std::to_string(s.num_pairs) + " pairs (" + std::to_string(s.num_matches) +
         " matches)";
}

struct ExportOptions {
  std::string database_path;
  std::string output_path;
  std::string format = "eth";
  std::string matches_path;
};

void run_export(const ExportOptions& o) {
  refuse_matches_for_eth(o.format, o.matches_path);
  if (o.format == "eth") {
    const fb::EthTransferSummary s = fb::export_eth_features(o.database_path, o.output_path);
    std::cout << "exported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
              << s.descriptor_kind << ") to " << o.output_path << '\n';
    return;
  }
  const fb::HlocTransferSummary s =
      fb::export_hloc_features(o.database_path, o.output_path, o.matches_path);
  std::cout << "exported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
            << s.descriptor_kind << ") to " << o.output_path
            << (o.matches_path.empty() ? "" : pairs_text(s) + " to " + o.matches_path) << '\n';
}

struct ImportOptions {
  std::string database_path;
  std::string input_path;
  std::string format = "eth";
  std::string matches_path;
  std::string descriptor_type = "auto";
};

void run_import(const ImportOptions& o) {
  refuse_matches_for_eth(o.format, o.matches_path);
  if (o.format == "eth") {
    if (!std::filesystem::is_directory(o.input_path)) {
      throw fb::Error("--input_path '" + o.input_path + "' is not a folder (--format eth)");
    }
    const fb::EthTransferSummary s =
        fb::import_eth_features(o.database_path, o.input_path, o.descriptor_type);
    std::cout << "imported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
              << s.descriptor_kind << ") into " << o.database_path << '\n';
    return;
  }
  if (o.descriptor_type != "auto") {
    throw fb::Error("--descriptor_type goes with --format eth; hloc files say it by their dtype");
  }
  const fb::HlocTransferSummary s =
      fb::import_hloc_features(o.database_path, o.input_path, o.matches_path);
  std::cout << "imported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
            << s.descriptor_kind << ")" << (o.matches_path.empty() ? "" : pairs_text(s)) << " into "
            << o.database_path;
  if (s.num_skipped_pairs > 0) {
    std::cout << "; skipped " << s.num_skipped_pairs << " pairs of images not in the database";
  }
  std::cout << '\n';
}

}  // namespace

void add_export_command(CLI::App& app) {
  auto o = std::make_shared<ExportOptions>();
  CLI::App* ex = app.add_subcommand(
      "export", "Write a database's features in the ETH benchmark layout or as hloc's HDF5 files");
  ex->add_option("--database_path", o->database_path, "COLMAP database")
      ->required()
      ->check(CLI::ExistingFile);
  ex->add_option("--output_path", o->output_path,
                 "eth: folder receiving keypoints/NAME.bin, descriptors/NAME.bin; hloc: "
                 "features.h5")
      ->required();
  add_format_option(ex, o->format);
  add_matches_path_option(ex, o->matches_path, "matches.h5 receiving the matches table");
  ex->callback([o] { run_export(*o); });
}

void add_import_command(CLI::App& app) {
  auto o = std::make_shared<ImportOptions>();
  CLI::App* im = app.add_subcommand(
      "import", "Read ETH-layout or hloc features into a database's images (one transaction)");
  im->add_option("--database_path", o->database_path, "COLMAP database")
      ->required()
      ->check(CLI::ExistingFile);
  im->add_option("--input_path", o->input_path,
                 "eth: folder holding keypoints/NAME.bin, descriptors/NAME.bin; hloc: features.h5")
      ->required()
      ->check(CLI::ExistingPath);
  add_format_option(im, o->format);
  add_matches_path_option(im, o->matches_path, "matches.h5 whose pairs become the matches table")
      ->check(CLI::ExistingFile);
  im->add_option("--descriptor_type", o->descriptor_type,
                 "eth: auto, sift_uint8, float32 or binary")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "sift_uint8", "float32", "binary"}));
  im->callback([o] { run_import(*o); });
}
