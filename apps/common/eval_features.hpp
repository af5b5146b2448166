#pragma once

#include <CLI/CLI.hpp>
#include <featurebooster/colmap/steps.hpp>
#include <featurebooster/core/booster.hpp>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "colmap_runner.hpp"

// Features of one image as the evaluations use them.
struct EvalFeatures {
  featurebooster::RowMatrixXf keypoints;  // N x 2 pixels, pixel centre at 0 (homography convention)
  featurebooster::MatchableDescriptors descriptors;
};

// An image's features as the evaluations extract them, before boosting: what a model of
// configuration `c` is given (the trainer validates on exactly these).
struct EvalNetworkInput {
  featurebooster::RowMatrixXf keypoints;    // N x 2 pixels, pixel centre at 0
  featurebooster::RowMatrixXf geometry;     // the network's geometry input
  featurebooster::RowMatrixXf descriptors;  // its descriptor input, by the configuration's recipe
  featurebooster::RowMatrixXu8
      raw_descriptors;  // what the recipe made it from (SIFT bytes, ORB bits)
};

// featurebooster::default_eval_sift_args() as one command-line string.
std::string default_sift_args();

struct ExtractionOptions {
  std::optional<int> max_num_features;
  std::string sift_args = default_sift_args();
  std::string work_dir;  // scratch folder for COLMAP databases and the log
  int num_threads = 0;
};

// The extraction options every evaluation verb offers.
struct ExtractionCli {
  int max_num_features = 0;
  std::string sift_args = ExtractionOptions().sift_args;
  int num_threads = 0;
};
void add_extraction_options(CLI::App* cmd, ExtractionCli& options);
// --method (repeatable, required) and --output_path (the results JSON) of the evaluation verbs.
void add_methods_and_results_options(CLI::App* cmd, std::vector<std::string>& methods,
                                     std::string& output_path);
// With a fresh scratch folder (removed by the SiftCache that uses it).
ExtractionOptions extraction_options(const ExtractionCli& options);

// COLMAP SIFT of images, extracted by the real `colmap feature_extractor` once per image and
// shared by every method that needs SIFT.
class SiftCache {
 public:
  explicit SiftCache(ExtractionOptions options);
  ~SiftCache();
  SiftCache(const SiftCache&) = delete;
  SiftCache& operator=(const SiftCache&) = delete;
  struct Raw {
    featurebooster::RowMatrixXf keypoints;  // as COLMAP stores them
    featurebooster::RowMatrixXu8 descriptors;
    int width = 0, height = 0;
  };
  const Raw& get(const std::string& dir, const std::string& name);
  void extract(const std::string& dir, const std::vector<std::string>& names);
  const ExtractionOptions& options() const { return options_; }

 private:
  ExtractionOptions options_;
  ColmapRun colmap_;
  std::map<std::string, Raw> cache_;
  int batches_ = 0;
};

// COLMAP SIFT (from `sift`) or OpenCV ORB (read from DIR/NAME) of one image, as the
// configuration's feature and recipe ask.
EvalNetworkInput eval_network_input(const std::string& dir, const std::string& name,
                                    const featurebooster::ModelConfig& c, SiftCache& sift);

// How tables and stats.json name a model given as `spec`: a .safetensors file by its stem
// (several files may hold one configuration), an authors' .pth as "NAME (authors')", a registry
// name or JSON configuration by the configuration's name.
std::string model_label(const std::string& spec, const std::string& config_name);

// A method as named on the command line: sift, rootsift, orb, or a model (registry name,
// .safetensors, .pth, JSON) applied to the features its configuration names.
class EvalMethod {
 public:
  explicit EvalMethod(std::string spec);
  const std::string& name() const { return spec_; }  // as given: the results' key
  std::string label() const;  // for tables and pictures: the model's name, (authors') for a .pth
  const std::string& feature() const { return feature_; }
  // The method's own ratio / distance test (registry), mutual check on.
  featurebooster::MatchOptions default_match_options() const;
  EvalFeatures features(const std::string& dir, const std::string& name, SiftCache& sift) const;

 private:
  std::string spec_;
  std::string feature_;  // "sift", "rootsift" or "orb"
  std::optional<featurebooster::Booster> booster_;
};
