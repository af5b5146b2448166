#include <featurebooster/colmap/eth_features.hpp>
#include <iostream>

#include "commands.hpp"

namespace fb = featurebooster;

void add_export_command(CLI::App& app) {
  auto db = std::make_shared<std::string>();
  auto dir = std::make_shared<std::string>();
  CLI::App* ex = app.add_subcommand(
      "export",
      "Write a database's features in the ETH benchmark layout (keypoints/, descriptors/)");
  ex->add_option("--database_path", *db, "COLMAP database")->required()->check(CLI::ExistingFile);
  ex->add_option("--output_path", *dir, "Folder receiving keypoints/NAME.bin, descriptors/NAME.bin")
      ->required();
  ex->callback([db, dir] {
    const fb::EthTransferSummary s = fb::export_eth_features(*db, *dir);
    std::cout << "exported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
              << s.descriptor_kind << ") to " << *dir << '\n';
  });
}

void add_import_command(CLI::App& app) {
  auto db = std::make_shared<std::string>();
  auto dir = std::make_shared<std::string>();
  auto type = std::make_shared<std::string>("auto");
  CLI::App* im = app.add_subcommand(
      "import", "Read ETH-layout features into a database's images (one transaction)");
  im->add_option("--database_path", *db, "COLMAP database")->required()->check(CLI::ExistingFile);
  im->add_option("--input_path", *dir, "Folder holding keypoints/NAME.bin, descriptors/NAME.bin")
      ->required()
      ->check(CLI::ExistingDirectory);
  im->add_option("--descriptor_type", *type, "auto, sift_uint8, float32 or binary")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "sift_uint8", "float32", "binary"}));
  im->callback([db, dir, type] {
    const fb::EthTransferSummary s = fb::import_eth_features(*db, *dir, *type);
    std::cout << "imported " << s.num_images << " images, " << s.num_keypoints << " keypoints ("
              << s.descriptor_kind << ") into " << *db << '\n';
  });
}
