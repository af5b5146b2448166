#include <chrono>
#include <featurebooster/featurebooster.hpp>
#include <filesystem>
#include <iostream>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_options.hpp"
#include "commands.hpp"

namespace {

namespace fb = featurebooster;
namespace fs = std::filesystem;

struct BoostImageOptions {
  std::string image_path;
  std::string model;
  std::string model_config;
  std::string output_path;
  int max_num_features = 2048;
};

cv::Ptr<cv::Feature2D> extractor_for(const fb::ModelConfig& c, int max_features) {
  if (c.feature == "sift") return cv::SIFT::create(max_features);
  if (c.feature == "orb") return cv::ORB::create(max_features, 1.2F, 8);
  throw fb::Error("boost_image extracts SIFT or ORB; model '" + c.name + "' boosts " + c.feature);
}

// Keypoints in the ETH/COLMAP layout: x, y (pixel centre at 0.5), scale, orientation (rad).
fb::RowMatrixXf keypoint_rows(const std::vector<cv::KeyPoint>& kps, float size_divisor) {
  fb::RowMatrixXf k(static_cast<Eigen::Index>(kps.size()), 4);
  for (std::size_t i = 0; i < kps.size(); ++i) {
    const auto r = static_cast<Eigen::Index>(i);
    k.row(r) << kps[i].pt.x + 0.5F, kps[i].pt.y + 0.5F, kps[i].size / size_divisor,
        kps[i].angle * static_cast<float>(CV_PI / 180.0);
  }
  return k;
}

void run_boost_image(const BoostImageOptions& o) {
  const fb::Booster booster = fb::Booster::load(o.model, o.model_config);
  const fb::ModelConfig& c = booster.config();
  const cv::Mat image = cv::imread(o.image_path, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw fb::Error("cannot read image '" + o.image_path + "'");

  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  extractor_for(c, o.max_num_features)
      ->detectAndCompute(image, cv::noArray(), keypoints, descriptors);

  const auto start = std::chrono::steady_clock::now();
  const cv::Mat boosted = booster.boost(keypoints, descriptors, image.size());
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();

  fb::RowMatrixXf out;
  if (c.binary) {
    fb::RowMatrixXu8 bits(boosted.rows, boosted.cols);
    for (int i = 0; i < boosted.rows; ++i) {
      std::copy(boosted.ptr<unsigned char>(i), boosted.ptr<unsigned char>(i) + boosted.cols,
                bits.row(i).data());
    }
    out = fb::bits_to_float_columns(bits);
  } else {
    out = Eigen::Map<const fb::RowMatrixXf>(boosted.ptr<float>(), boosted.rows, boosted.cols);
  }
  const std::string name = fs::path(o.image_path).filename().string() + ".bin";
  fs::create_directories(fs::path(o.output_path) / "keypoints");
  fs::create_directories(fs::path(o.output_path) / "descriptors");
  const std::string kp_path = (fs::path(o.output_path) / "keypoints" / name).string();
  const std::string desc_path = (fs::path(o.output_path) / "descriptors" / name).string();
  fb::write_feature_matrix(kp_path, keypoint_rows(keypoints, c.opencv_size_divisor));
  fb::write_feature_matrix(desc_path, out);
  std::cout << o.image_path << ": " << keypoints.size() << " " << c.feature
            << " features boosted by " << c.name << " in " << ms << " ms -> " << out.cols()
            << (c.binary ? " bits" : " floats") << " each\n  " << kp_path << "\n  " << desc_path
            << '\n';
}

}  // namespace

void add_boost_image_command(CLI::App& app) {
  auto opts = std::make_shared<BoostImageOptions>();
  CLI::App* cmd = app.add_subcommand(
      "boost_image",
      "Extract OpenCV SIFT or ORB from one image, boost it, write ETH-layout feature files");
  cmd->add_option("--image_path", opts->image_path, "Image to read")
      ->required()
      ->check(CLI::ExistingFile);
  add_model_options(cmd, opts->model, opts->model_config);
  cmd->add_option("--output_path", opts->output_path,
                  "Folder receiving keypoints/NAME.bin and descriptors/NAME.bin")
      ->required();
  cmd->add_option("--max_num_features", opts->max_num_features, "Features to extract")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->callback([opts] { run_boost_image(*opts); });
}
