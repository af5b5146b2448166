// eval_multiview: matching accuracy on real pairs of a scene with known cameras, where
// homographies do not hold (parallax, occlusion, foreshortening).
#include <chrono>
#include <featurebooster/core/error.hpp>
#include <featurebooster/core/recipes.hpp>
#include <featurebooster/eval/multiview.hpp>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "eval_features.hpp"
#include "json_output.hpp"
#include "multiview_scene.hpp"
#include "results_table.hpp"

namespace {

namespace fb = featurebooster;

struct MultiviewOptions {
  std::string scene_path;
  std::vector<std::string> methods;
  std::string output_path;
  double scale = 0.5;
  int min_correspondences = 32;
  ExtractionCli extraction;
};

struct ScenePair {
  std::size_t first = 0, second = 0;
};

void run_multiview(const MultiviewOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<EvalMethod> methods;
  for (const auto& m : o.methods) methods.emplace_back(m);
  SiftCache sift(extraction_options(o.extraction));
  const MultiviewScene scene =
      resize_multiview_scene(o.scene_path, o.scale, sift.options().work_dir + "/images");
  const std::size_t n = scene.resized.size();
  sift.extract(scene.folder, scene.resized);
  // Depth from raw COLMAP SIFT matches that agree with the known cameras, for every method.
  std::vector<fb::RowMatrixXf> keypoints;
  std::vector<fb::RowMatrixXu8> descriptors;
  for (const std::string& name : scene.resized) {
    const SiftCache::Raw& raw = sift.get(scene.folder, name);
    keypoints.push_back(raw.keypoints);
    descriptors.push_back(raw.descriptors);
  }
  const std::vector<fb::DepthSamples> depths =
      fb::triangulate_colmap_sift(scene.cameras, keypoints, descriptors, {});
  // The pairs that overlap: enough labelled SIFT correspondences, whatever the method.
  std::vector<ScenePair> pairs;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = i + 1; j < n; ++j) {
      const Eigen::MatrixXi l = fb::multiview_labels(scene.cameras[i], keypoints[i], depths[i],
                                                     scene.cameras[j], keypoints[j], depths[j], {});
      if (fb::num_rows_with_positive(l) >= static_cast<std::size_t>(o.min_correspondences))
        pairs.push_back({i, j});
    }
  }
  if (pairs.empty()) throw fb::Error("no two images of '" + o.scene_path + "' overlap enough");
  std::cout << scene.name << ": " << pairs.size() << " of " << n * (n - 1) / 2
            << " pairs overlap (at least " << o.min_correspondences
            << " SIFT keypoints with a correspondence)\n";

  fb::MatchOptions mutual;
  mutual.cross_check = true;  // as eval_hpatches: mutual nearest neighbours, no ratio test
  nlohmann::json results = {{"scene", o.scene_path},
                            {"scale", o.scale},
                            {"num_pairs", pairs.size()},
                            {"methods", nlohmann::json::object()}};
  const std::vector<TableColumn> columns = {{"MMA@3"}, {"correct", 10, 1}, {"matches", 10, 1}};
  print_table_header(columns);
  for (const EvalMethod& method : methods) {
    std::vector<EvalFeatures> features;
    features.reserve(n);
    for (const std::string& name : scene.resized)
      features.push_back(method.features(scene.folder, name, sift));
    double accuracy = 0, correct = 0, matches = 0;
    for (const ScenePair& p : pairs) {
      const EvalFeatures& a = features[p.first];
      const EvalFeatures& b = features[p.second];
      std::vector<bool> known;
      const Eigen::MatrixXi l =
          fb::multiview_labels(scene.cameras[p.first], a.keypoints, depths[p.first],
                               scene.cameras[p.second], b.keypoints, depths[p.second], {}, &known);
      const fb::JudgedMatches j =
          fb::judge_matches(fb::match_descriptors(a.descriptors, b.descriptors, mutual), known,
                            [&](std::uint32_t r, std::uint32_t c) { return l(r, c); });
      accuracy += j.accuracy();
      correct += static_cast<double>(j.correct);
      matches += static_cast<double>(j.matches);
    }
    const auto count = static_cast<double>(pairs.size());
    results["methods"][method.name()] = {{"mma3", accuracy / count},
                                         {"num_correct", correct / count},
                                         {"num_matches", matches / count}};
    print_table_row(method.label(), columns, {accuracy / count, correct / count, matches / count});
  }
  write_json_file(o.output_path, results);
  print_results_written(o.output_path, start);
}

}  // namespace

void add_eval_multiview_command(CLI::App& app) {
  auto o = std::make_shared<MultiviewOptions>();
  CLI::App* cmd = app.add_subcommand(
      "eval_multiview",
      "Matching accuracy (MMA@3, correct matches) on real pairs of a scene with known cameras");
  cmd->add_option("--scene_path", o->scene_path,
                  "A scene: images/NAME and gt/NAME.camera (Strecha's format, as in "
                  "../shared/data/multiview-gt)")
      ->required()
      ->check(CLI::ExistingDirectory);
  add_methods_and_results_options(cmd, o->methods, o->output_path);
  cmd->add_option("--scale", o->scale, "Images (and cameras) are resized by this first")
      ->capture_default_str()
      ->check(CLI::Range(0.05, 1.0));
  cmd->add_option("--min_correspondences", o->min_correspondences,
                  "A pair counts when at least this many SIFT keypoints have a correspondence")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  add_extraction_options(cmd, o->extraction);
  cmd->callback([o] { run_multiview(*o); });
}
