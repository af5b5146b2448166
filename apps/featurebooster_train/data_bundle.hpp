#pragma once
// A data bundle: everything a training run learns and validates from (its homography pairs,
// real and rendered pairs, validation pairs) in one compact file, so that a machine without
// COLMAP, the images or the scenes (a GPU host) can run the same schedule. A run from a bundle
// equals the run that wrote it, step for step.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "multiview_pairs.hpp"
#include "views.hpp"

namespace featurebooster::train {

struct TrainingData {
  std::vector<Pair> train, validation;  // homography pairs (validation: sequences or crops)
  MultiviewPairs real;                  // real and rendered pairs
  nlohmann::json made_with;             // the settings that made them (a bundle keeps its own)
};

// Per keypoint: geometry and pixel position (float32) and the extractor's bytes (SIFT's 128,
// ORB's 32), each view once; a real pair's labels (int8) and depth flags. Deflated; written
// atomically. Returns the file's size in bytes.
std::uintmax_t write_data_bundle(const std::string& path, const TrainingData& data,
                                 const ModelConfig& c);
// Refuses a file that is not a bundle, is truncated or corrupt, or holds another feature than
// `c` boosts; the configuration's input recipe remakes the descriptors from the bytes.
TrainingData read_data_bundle(const std::string& path, const ModelConfig& c);

}  // namespace featurebooster::train
