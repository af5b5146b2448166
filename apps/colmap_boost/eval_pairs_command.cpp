#include <chrono>
#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <set>

#include "commands.hpp"
#include "eval_features.hpp"
#include "json_output.hpp"
#include "results_table.hpp"

namespace {

namespace fb = featurebooster;

struct PairsOptions {
  std::string pairs_path;
  std::string image_path;
  std::vector<std::string> methods;
  std::string output_path;
  ExtractionCli extraction;
  double ransac_threshold_px = 0.5;
};

Eigen::MatrixX2d matched_points(const EvalFeatures& f, const fb::MatchList& m, int side) {
  Eigen::MatrixX2d p(static_cast<Eigen::Index>(m.size()), 2);
  for (std::size_t i = 0; i < m.size(); ++i) {
    const auto k = static_cast<Eigen::Index>(m[i][static_cast<std::size_t>(side)]);
    p.row(static_cast<Eigen::Index>(i)) << f.keypoints(k, 0), f.keypoints(k, 1);
  }
  return p;
}

void run_pairs(const PairsOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  const std::vector<fb::PosePair> pairs = fb::read_pose_pairs(o.pairs_path);
  if (pairs.empty()) throw fb::Error("'" + o.pairs_path + "' lists no pairs");
  std::set<std::string> names;
  for (const auto& p : pairs) {
    if (p.rotation0 != 0 || p.rotation1 != 0) {
      throw fb::Error(p.name0 + " " + p.name1 +
                      ": rotated pairs (rot0/rot1 != 0) are not supported");
    }
    names.insert(p.name0);
    names.insert(p.name1);
  }
  std::vector<EvalMethod> methods;
  for (const auto& m : o.methods) methods.emplace_back(m);
  SiftCache sift(extraction_options(o.extraction));
  const std::vector<double> thresholds = {5, 10, 20};

  nlohmann::json results = {{"methods", nlohmann::json::object()}};
  const std::vector<TableColumn> columns = {
      {"AUC@5"}, {"AUC@10"}, {"AUC@20"}, {"matches", 10, 1}, {"inliers", 10, 1}};
  print_table_header(columns);
  for (const EvalMethod& method : methods) {
    if (method.feature() != "orb") sift.extract(o.image_path, {names.begin(), names.end()});
    std::map<std::string, EvalFeatures> features;
    for (const auto& n : names) features[n] = method.features(o.image_path, n, sift);
    const fb::MatchOptions options = method.default_match_options();
    std::vector<double> errors;
    double matches = 0, inliers = 0;
    for (const auto& p : pairs) {
      const EvalFeatures& f0 = features.at(p.name0);
      const EvalFeatures& f1 = features.at(p.name1);
      const fb::MatchList m = fb::match_descriptors(f0.descriptors, f1.descriptors, options);
      const fb::PoseEstimate est = fb::estimate_relative_pose(
          matched_points(f0, m, 0), matched_points(f1, m, 1), p.K0, p.K1, o.ransac_threshold_px);
      errors.push_back(est.ok ? fb::relative_pose_error(p.T_0to1, est.R, est.t).max() : 180.0);
      matches += static_cast<double>(m.size());
      inliers += est.num_inliers;
    }
    const std::vector<double> auc = fb::pose_auc(errors, thresholds);
    const double n = static_cast<double>(pairs.size());
    results["methods"][method.name()] = {{"auc", {{"5", auc[0]}, {"10", auc[1]}, {"20", auc[2]}}},
                                         {"num_matches", matches / n},
                                         {"num_inliers", inliers / n}};
    print_table_row(method.label(), columns, {auc[0], auc[1], auc[2], matches / n, inliers / n});
  }
  write_json_file(o.output_path, results);
  print_results_written(o.output_path, start);
}

}  // namespace

void add_eval_pairs_command(CLI::App& app) {
  auto o = std::make_shared<PairsOptions>();
  CLI::App* cmd = app.add_subcommand(
      "eval_pairs",
      "Relative pose AUC at 5/10/20 degrees on pairs with ground truth (SuperGlue format)");
  cmd->add_option("--pairs_path", o->pairs_path,
                  "name0 name1 rot0 rot1 K0(9) K1(9) T_0to1(16) per line")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--image_path", o->image_path, "Folder of the images")
      ->required()
      ->check(CLI::ExistingDirectory);
  add_methods_and_results_options(cmd, o->methods, o->output_path);
  cmd->add_option("--ransac_threshold", o->ransac_threshold_px,
                  "Essential-matrix RANSAC threshold in pixels")
      ->capture_default_str();
  add_extraction_options(cmd, o->extraction);
  cmd->callback([o] { run_pairs(*o); });
}
