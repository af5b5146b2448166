#pragma once

#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "featurebooster/colmap_database.hpp"
#include "featurebooster/matcher.hpp"

namespace featurebooster {

// Called with (done, total) as work proceeds.
using Progress = std::function<void(std::size_t, std::size_t)>;

struct BoostDatabaseOptions {
  std::string database_path;
  std::string output_database_path;  // empty: boost in place
  std::string model;                 // see Booster::load
  std::string model_config;
  int num_threads = 0;           // 0: one per core; images run in parallel, one thread each
  std::string backend = "fast";  // see parse_backend(): reference, fast, bf16, int8
  Progress progress;
  std::size_t fail_after_images = 0;  // testing aid: throw after this many images (0: never)
};

struct BoostDatabaseSummary {
  std::size_t num_images = 0;
  std::size_t num_keypoints = 0;
  double seconds = 0.0;
  DescriptorState state;
};

// Boosts every image's SIFT descriptors (all keypoints of an image together) in one
// transaction: on any failure the database is left exactly as it was. The original
// descriptors are kept in the database for restore_database().
BoostDatabaseSummary boost_database(const BoostDatabaseOptions& options);

// Puts the original SIFT descriptors back; returns the number of images restored.
std::size_t restore_database(const std::string& database_path);

// The descriptors of one image in a form the matcher takes.
struct MatchableDescriptors {
  bool binary = false;
  RowMatrixXf floats;
  RowMatrixXu8 bits;
};
// `raw_feature` ("sift" or "rootsift") says how raw COLMAP SIFT is turned into floats.
MatchableDescriptors decode_descriptors(const DescriptorBlob& blob, const DescriptorState& state,
                                        const std::string& raw_feature);
// The default ratio / distance test for what the database holds (registry data).
MatchOptions default_match_options(const DescriptorState& state, const std::string& raw_feature);

struct MatchDatabaseOptions {
  std::string database_path;
  std::string match_type = "exhaustive";  // or "pairs"
  std::string match_list_path;            // "pairs": lines "NAME1 NAME2"
  std::optional<double> max_ratio;        // unset: the registry default; >= 1: no ratio test
  std::optional<double> max_distance;     // unset: the registry default; < 0: no distance test
  bool cross_check = true;
  std::string raw_feature = "sift";  // for databases that hold COLMAP's own SIFT
  int num_threads = 0;
  Progress progress;
};

struct MatchDatabaseSummary {
  std::vector<std::pair<image_t, image_t>> pairs;
  std::size_t num_matches = 0;
  double seconds = 0.0;  // matching only, without database IO
  MatchOptions options;
  bool binary = false;
};

// Matches image pairs and writes COLMAP's matches table (replacing those pairs' matches and
// two-view geometries) in one transaction.
MatchDatabaseSummary match_database(const MatchDatabaseOptions& options);

}  // namespace featurebooster
