#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/sfm_evaluation.hpp>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "json_output.hpp"

namespace {

namespace fb = featurebooster;
namespace fs = std::filesystem;

bool holds_model(const fs::path& dir) {
  return fs::exists(dir / "images.bin") || fs::exists(dir / "images.txt");
}

// A model folder, or a mapper output folder (sparse/0, sparse/1, ...): its largest model.
std::pair<std::string, std::vector<fb::CameraPose>> read_largest_model(const std::string& path) {
  if (holds_model(path)) return {path, fb::read_colmap_poses(path)};
  std::pair<std::string, std::vector<fb::CameraPose>> best;
  if (fs::is_directory(path)) {
    for (const auto& e : fs::directory_iterator(path)) {
      if (!e.is_directory() || !holds_model(e.path())) continue;
      auto poses = fb::read_colmap_poses(e.path().string());
      if (best.first.empty() || poses.size() > best.second.size()) {
        best = {e.path().string(), std::move(poses)};
      }
    }
  }
  if (best.first.empty()) throw fb::Error("'" + path + "' holds no COLMAP model");
  return best;
}

}  // namespace

void add_eval_sfm_command(CLI::App& app) {
  auto model = std::make_shared<std::string>();
  auto gt = std::make_shared<std::string>();
  auto output = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand(
      "eval_sfm",
      "Accuracy of a COLMAP reconstruction against ground-truth cameras (Strecha or COLMAP)");
  cmd->add_option("--model_path", *model,
                  "COLMAP model folder, or the mapper's output folder (its largest model)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--gt_path", *gt,
                  "Ground truth: a folder of Strecha NAME.camera files, or a COLMAP model")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--output_path", *output, "Results JSON");
  cmd->callback([model, gt, output] {
    const auto [path, poses] = read_largest_model(*model);
    const fb::SfmAccuracy a = fb::evaluate_sfm(poses, fb::read_ground_truth_poses(*gt));
    const nlohmann::json j = {{"model_path", path},
                              {"gt_path", *gt},
                              {"num_gt_images", a.num_gt_images},
                              {"num_reg_images", a.num_registered},
                              {"centre_rmse", a.centre_rmse},
                              {"centre_max", a.centre_max},
                              {"rotation_median_deg", a.rotation_median_deg},
                              {"rotation_max_deg", a.rotation_max_deg},
                              {"alignment_scale", a.alignment.scale}};
    std::cout << std::fixed << std::setprecision(4) << "registered " << a.num_registered << " / "
              << a.num_gt_images << " images; camera centres after a similarity alignment: RMSE "
              << a.centre_rmse << ", max " << a.centre_max
              << " (ground-truth units); pairwise rotation error: median " << a.rotation_median_deg
              << " deg, max " << a.rotation_max_deg << " deg\n";
    if (!output->empty()) {
      write_json_file(*output, j);
      std::cout << "results: " << *output << '\n';
    }
  });
}
