#include "eval_features.hpp"

#include <unistd.h>

#include <featurebooster/colmap/database.hpp>
#include <featurebooster/core/error.hpp>
#include <featurebooster/core/recipes.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <filesystem>
#include <fstream>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_options.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

std::string default_sift_args() {
  std::string joined;
  for (const std::string& arg : fb::default_eval_sift_args())
    joined += (joined.empty() ? "" : " ") + arg;
  return joined;
}

void add_extraction_options(CLI::App* cmd, ExtractionCli& o) {
  cmd->add_option("--max_num_features", o.max_num_features,
                  "Features per image (0: extractor default)")
      ->capture_default_str();
  cmd->add_option("--sift_args", o.sift_args, "Options passed to colmap feature_extractor")
      ->capture_default_str();
  add_num_threads_option(cmd, o.num_threads);
}

void add_methods_and_results_options(CLI::App* cmd, std::vector<std::string>& methods,
                                     std::string& output_path) {
  cmd->add_option("--method", methods,
                  "sift, rootsift, orb or a model, MODEL@int8 | @bf16 | @reference for another "
                  "engine (repeatable)")
      ->required();
  cmd->add_option("--output_path", output_path, "Results JSON")->required();
}

ExtractionOptions extraction_options(const ExtractionCli& o) {
  ExtractionOptions x;
  if (o.max_num_features > 0) x.max_num_features = o.max_num_features;
  x.sift_args = o.sift_args;
  x.num_threads = o.num_threads;
  x.work_dir =
      (fs::temp_directory_path() / ("colmap_boost_eval_" + std::to_string(::getpid()))).string();
  return x;
}

SiftCache::~SiftCache() {
  std::error_code ec;
  fs::remove_all(options_.work_dir, ec);
}

SiftCache::SiftCache(ExtractionOptions options) : options_(std::move(options)) {
  fs::create_directories(options_.work_dir);
  colmap_ = colmap_run_logging_to((fs::path(options_.work_dir) / "colmap.log").string());
}

void SiftCache::extract(const std::string& dir, const std::vector<std::string>& names) {
  std::vector<std::string> missing;
  for (const auto& n : names) {
    if (cache_.count((fs::path(dir) / n).string()) == 0) missing.push_back(n);
  }
  if (missing.empty()) return;
  const fs::path batch = fs::path(options_.work_dir) / ("sift" + std::to_string(batches_++));
  fs::remove_all(batch);
  fs::create_directories(batch);
  const std::string db = (batch / "database.db").string();
  const std::string list = (batch / "images.txt").string();
  {
    std::ofstream out(list);
    for (const auto& n : missing) out << n << '\n';
  }
  std::vector<std::string> args = {
      "--database_path",
      db,
      "--image_path",
      dir,
      "--image_list_path",
      list,
      "--SiftExtraction.use_gpu",
      "0",
      "--SiftExtraction.num_threads",
      std::to_string(options_.num_threads > 0 ? options_.num_threads : -1)};
  if (options_.max_num_features) {
    args.insert(args.end(),
                {"--SiftExtraction.max_num_features", std::to_string(*options_.max_num_features)});
  }
  for (const auto& a : split_args(options_.sift_args)) args.push_back(a);
  run_colmap(colmap_, "feature_extractor", args);
  const fb::ColmapDatabase database(db, fb::ColmapDatabase::Mode::kReadOnly);
  for (const auto& image : database.images()) {
    const fb::DescriptorBlob blob = database.descriptors(image.image_id);
    Raw raw;
    raw.keypoints = database.keypoints(image.image_id);
    raw.descriptors = Eigen::Map<const fb::RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols);
    raw.width = image.width;
    raw.height = image.height;
    cache_[(fs::path(dir) / image.name).string()] = std::move(raw);
  }
  fs::remove_all(batch);
}

const SiftCache::Raw& SiftCache::get(const std::string& dir, const std::string& name) {
  extract(dir, {name});
  const auto it = cache_.find((fs::path(dir) / name).string());
  if (it == cache_.end()) throw fb::Error("colmap extracted no features from '" + name + "'");
  return it->second;
}

EvalMethod::EvalMethod(std::string spec) : spec_(std::move(spec)) {
  if (spec_ == "sift" || spec_ == "rootsift" || spec_ == "orb") {
    feature_ = spec_;
    return;
  }
  // MODEL@BACKEND evaluates one engine, e.g. SIFT+Boost-F@int8 (default: fast).
  const std::size_t at = spec_.rfind('@');
  // Forced: the evaluations are where a reduced precision's cost is measured before it is offered.
  fb::EngineOptions engine;
  engine.force_precision = true;
  if (at != std::string::npos) engine.backend = fb::parse_backend(spec_.substr(at + 1));
  booster_ = fb::Booster::load(spec_.substr(0, at), "", engine);
  feature_ = booster_->config().feature;
  if (feature_ != "sift" && feature_ != "orb") {
    throw fb::Error("method '" + spec_ + "' boosts " + feature_ +
                    " features; the evaluations extract sift and orb");
  }
}

std::string EvalMethod::label() const {
  // What COLMAP stores is RootSIFT; an authors' checkpoint is told apart from our model of the
  // same name.
  if (!booster_) return spec_ == "sift" ? "COLMAP SIFT (RootSIFT)" : spec_;
  const fb::Backend b = booster_->engine().backend;
  return model_label(spec_.substr(0, spec_.rfind('@')), booster_->config().name) +
         (b == fb::Backend::kFast ? "" : " " + fb::backend_name(b));
}

std::string model_label(const std::string& spec, const std::string& config_name) {
  const fs::path file(spec);
  if (file.extension() == ".safetensors") return file.stem().string();
  if (file.extension() == ".pth") return config_name + " (authors')";
  return config_name;
}

fb::MatchOptions EvalMethod::default_match_options() const {
  const fb::MatchDefaults d =
      booster_ ? booster_->config().match : fb::registry_feature_match(feature_);
  fb::MatchOptions o;
  o.max_ratio = d.max_ratio;
  o.max_distance = d.max_distance;
  o.cross_check = true;
  return o;
}

namespace {

struct OrbFeatures {
  std::vector<cv::KeyPoint> keypoints;
  fb::RowMatrixXu8 bits;
  int width = 0, height = 0;
};

OrbFeatures orb_features(const std::string& path, const ExtractionOptions& options) {
  const cv::Mat image = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw fb::Error("cannot read image '" + path + "'");
  OrbFeatures f;
  cv::Mat desc;
  cv::ORB::create(options.max_num_features.value_or(fb::kDefaultEvalOrbFeatures), 1.2F, 8)
      ->detectAndCompute(image, cv::noArray(), f.keypoints, desc);
  f.bits.resize(desc.rows, desc.cols);
  for (int i = 0; i < desc.rows; ++i) {
    std::copy(desc.ptr<unsigned char>(i), desc.ptr<unsigned char>(i) + desc.cols,
              f.bits.row(i).data());
  }
  f.width = image.cols;
  f.height = image.rows;
  return f;
}

fb::RowMatrixXf pixel_keypoints(const std::vector<cv::KeyPoint>& keypoints) {
  fb::RowMatrixXf k(static_cast<Eigen::Index>(keypoints.size()), 2);
  for (std::size_t i = 0; i < keypoints.size(); ++i) {
    k.row(static_cast<Eigen::Index>(i)) << keypoints[i].pt.x, keypoints[i].pt.y;
  }
  return k;
}

}  // namespace

EvalNetworkInput eval_network_input(const std::string& dir, const std::string& name,
                                    const fb::ModelConfig& c, SiftCache& sift) {
  EvalNetworkInput in;
  if (c.feature == "orb") {
    if (c.descriptor_input != fb::DescriptorInput::kBitsPlusMinusOne) {
      throw fb::Error("model '" + c.name + "' boosts orb but does not take its bits");
    }
    const OrbFeatures orb = orb_features((fs::path(dir) / name).string(), sift.options());
    in.keypoints = pixel_keypoints(orb.keypoints);
    in.geometry =
        fb::geometry_from_opencv(orb.keypoints, c.opencv_size_divisor, orb.width, orb.height);
    in.descriptors = fb::unpack_bits_pm1(orb.bits);
    in.raw_descriptors = orb.bits;
    return in;
  }
  const SiftCache::Raw& raw = sift.get(dir, name);
  // COLMAP puts the pixel centre at 0.5; homographies and intrinsics put it at 0.
  in.keypoints = raw.keypoints.leftCols(2).array() - 0.5F;
  in.geometry = fb::geometry_from_colmap(raw.keypoints, raw.width, raw.height);
  in.descriptors = fb::sift_input_from_uint8(c.descriptor_input, raw.descriptors);
  in.raw_descriptors = raw.descriptors;
  return in;
}

EvalFeatures EvalMethod::features(const std::string& dir, const std::string& name,
                                  SiftCache& sift) const {
  EvalFeatures f;
  if (booster_) {
    const EvalNetworkInput in = eval_network_input(dir, name, booster_->config(), sift);
    f.keypoints = in.keypoints;
    f.descriptors.binary = booster_->config().binary;
    if (f.descriptors.binary) {
      f.descriptors.bits = booster_->boost_binary(in.geometry, in.descriptors);
    } else {
      f.descriptors.floats = booster_->boost(in.geometry, in.descriptors);
    }
    return f;
  }
  if (feature_ == "orb") {
    OrbFeatures orb = orb_features((fs::path(dir) / name).string(), sift.options());
    f.keypoints = pixel_keypoints(orb.keypoints);
    f.descriptors.binary = true;
    f.descriptors.bits = std::move(orb.bits);
    return f;
  }
  const SiftCache::Raw& raw = sift.get(dir, name);
  f.keypoints = raw.keypoints.leftCols(2).array() - 0.5F;
  f.descriptors.floats = feature_ == "rootsift" ? fb::rootsift_from_uint8(raw.descriptors)
                                                : fb::sift_from_uint8(raw.descriptors);
  return f;
}
