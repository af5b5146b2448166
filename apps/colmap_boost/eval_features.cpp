#include "eval_features.hpp"

#include <unistd.h>

#include <featurebooster/colmap_database.hpp>
#include <featurebooster/error.hpp>
#include <featurebooster/evaluation.hpp>
#include <featurebooster/geometry.hpp>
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
  const fs::path file(spec_.substr(0, spec_.rfind('@')));
  // A .safetensors file is named by its stem: several files may hold one configuration.
  const std::string name = file.extension() == ".safetensors" ? file.stem().string()
                           : file.extension() == ".pth" ? booster_->config().name + " (authors')"
                                                        : booster_->config().name;
  return name + (b == fb::Backend::kFast ? "" : " " + fb::backend_name(b));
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

EvalFeatures orb_features(const std::string& path, const std::optional<fb::Booster>& booster,
                          const ExtractionOptions& options) {
  const cv::Mat image = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw fb::Error("cannot read image '" + path + "'");
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  cv::ORB::create(options.max_num_features.value_or(fb::kDefaultEvalOrbFeatures), 1.2F, 8)
      ->detectAndCompute(image, cv::noArray(), kps, desc);
  if (booster) desc = booster->boost(kps, desc, image.size());
  EvalFeatures f;
  f.keypoints.resize(static_cast<Eigen::Index>(kps.size()), 2);
  for (std::size_t i = 0; i < kps.size(); ++i) {
    f.keypoints.row(static_cast<Eigen::Index>(i)) << kps[i].pt.x, kps[i].pt.y;
  }
  f.descriptors.binary = true;
  f.descriptors.bits.resize(desc.rows, desc.cols);
  for (int i = 0; i < desc.rows; ++i) {
    std::copy(desc.ptr<unsigned char>(i), desc.ptr<unsigned char>(i) + desc.cols,
              f.descriptors.bits.row(i).data());
  }
  return f;
}

}  // namespace

EvalFeatures EvalMethod::features(const std::string& dir, const std::string& name,
                                  SiftCache& sift) const {
  if (feature_ == "orb")
    return orb_features((fs::path(dir) / name).string(), booster_, sift.options());
  const SiftCache::Raw& raw = sift.get(dir, name);
  EvalFeatures f;
  // COLMAP puts the pixel centre at 0.5; homographies and intrinsics put it at 0.
  f.keypoints = raw.keypoints.leftCols(2).array() - 0.5F;
  if (!booster_) {
    f.descriptors.floats = feature_ == "rootsift" ? fb::rootsift_from_uint8(raw.descriptors)
                                                  : fb::sift_from_uint8(raw.descriptors);
    return f;
  }
  const fb::RowMatrixXf g = fb::geometry_from_colmap(raw.keypoints, raw.width, raw.height);
  const fb::RowMatrixXf d =
      fb::sift_input_from_uint8(booster_->config().descriptor_input, raw.descriptors);
  if (booster_->config().binary) {
    f.descriptors.binary = true;
    f.descriptors.bits = booster_->boost_binary(g, d);
  } else {
    f.descriptors.floats = booster_->boost(g, d);
  }
  return f;
}

fb::MatchList match_features(const EvalFeatures& a, const EvalFeatures& b,
                             const fb::MatchOptions& options) {
  return a.descriptors.binary
             ? fb::match_binary(a.descriptors.bits, b.descriptors.bits, options)
             : fb::match_float(a.descriptors.floats, b.descriptors.floats, options);
}
