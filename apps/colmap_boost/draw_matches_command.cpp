#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <featurebooster/eval/plots.hpp>
#include <filesystem>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "commands.hpp"
#include "eval_features.hpp"
#include "json_output.hpp"

namespace {

namespace fb = featurebooster;
namespace fs = std::filesystem;

struct DrawOptions {
  std::string image_path1, image_path2, homography_path;
  std::string pairs_path, image_path;
  int pair_index = 0;
  std::string method;
  std::string output_path;
  double threshold = 3.0;
  ExtractionCli extraction;
};

Eigen::MatrixX2d points_of(const EvalFeatures& f, const fb::MatchList& m, std::size_t side) {
  Eigen::MatrixX2d p(static_cast<Eigen::Index>(m.size()), 2);
  for (std::size_t i = 0; i < m.size(); ++i) {
    p.row(static_cast<Eigen::Index>(i)) << f.keypoints(m[i][side], 0), f.keypoints(m[i][side], 1);
  }
  return p;
}

void run_draw(DrawOptions o) {
  std::optional<fb::PosePair> pose;
  if (!o.pairs_path.empty()) {
    const auto pairs = fb::read_pose_pairs(o.pairs_path);
    if (o.pair_index < 0 || o.pair_index >= static_cast<int>(pairs.size())) {
      throw fb::Error("--pair_index " + std::to_string(o.pair_index) + " is outside the " +
                      std::to_string(pairs.size()) + " pairs of '" + o.pairs_path + "'");
    }
    pose = pairs[static_cast<std::size_t>(o.pair_index)];
    o.image_path1 = (fs::path(o.image_path) / pose->name0).string();
    o.image_path2 = (fs::path(o.image_path) / pose->name1).string();
  } else if (o.image_path1.empty() || o.image_path2.empty()) {
    throw fb::Error(
        "give --image_path1 and --image_path2, or --pairs_path, --image_path and --pair_index");
  }
  const EvalMethod method(o.method);
  SiftCache sift(extraction_options(o.extraction));
  const fs::path a(o.image_path1), b(o.image_path2);
  const EvalFeatures f1 = method.features(a.parent_path().string(), a.filename().string(), sift);
  const EvalFeatures f2 = method.features(b.parent_path().string(), b.filename().string(), sift);
  const fb::MatchList m =
      fb::match_descriptors(f1.descriptors, f2.descriptors, method.default_match_options());

  std::vector<int> correct;
  std::vector<double> errors;
  double limit = o.threshold;
  if (!o.homography_path.empty()) {
    errors = fb::homography_errors(f1.keypoints, f2.keypoints, m,
                                   fb::read_homography(o.homography_path));
  } else if (pose) {
    errors = fb::epipolar_errors(points_of(f1, m, 0), points_of(f2, m, 1), pose->T_0to1, pose->K0,
                                 pose->K1);
    limit = 5e-4;
  }
  correct.reserve(errors.size());
  for (double e : errors) correct.push_back(e <= limit ? 1 : 0);
  const auto num_correct = std::count(correct.begin(), correct.end(), 1);
  std::ostringstream caption;
  caption << method.label() << ": " << m.size() << " matches";
  const bool has_ground_truth = !o.homography_path.empty() || pose.has_value();
  if (has_ground_truth) caption << ", " << num_correct << " correct";
  const cv::Mat image1 = cv::imread(o.image_path1, cv::IMREAD_COLOR);
  const cv::Mat image2 = cv::imread(o.image_path2, cv::IMREAD_COLOR);
  fb::write_png(o.output_path, fb::draw_matches(image1, image2, f1.keypoints, f2.keypoints, m,
                                                correct, caption.str()));
  std::cout << caption.str() << " -> " << o.output_path << '\n';
}

}  // namespace

void add_draw_matches_command(CLI::App& app) {
  auto o = std::make_shared<DrawOptions>();
  CLI::App* cmd = app.add_subcommand(
      "draw_matches",
      "Draw a pair's matches side by side: green correct, red wrong (with ground truth)");
  cmd->add_option("--image_path1", o->image_path1, "First image");
  cmd->add_option("--image_path2", o->image_path2, "Second image");
  cmd->add_option("--homography_path", o->homography_path,
                  "H mapping image 1 to image 2 (HPatches H_1_k)");
  cmd->add_option("--pairs_path", o->pairs_path,
                  "Pairs with ground-truth pose (instead of the two images)");
  cmd->add_option("--image_path", o->image_path, "Folder of the pairs file's images");
  cmd->add_option("--pair_index", o->pair_index, "Which pair of --pairs_path (from 0)")
      ->capture_default_str();
  cmd->add_option("--method", o->method, "sift, rootsift, orb or a model")->required();
  cmd->add_option("--output_path", o->output_path, "PNG to write")->required();
  cmd->add_option("--threshold", o->threshold,
                  "Correct below this reprojection error (px, with a homography)")
      ->capture_default_str();
  add_extraction_options(cmd, o->extraction);
  cmd->callback([o] { run_draw(*o); });
}
