#pragma once
// The trainer's data: the split of the training images, homography pairs made from them
// (cached in WORK/data-TAG), and validation sequences with the evaluations' own features.
#include <featurebooster/core/config.hpp>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <utility>
#include <vector>

#include "train_options.hpp"
#include "views.hpp"

namespace featurebooster::train {

// A cache folder made with settings `had` is refused (naming both) unless they are `want`.
void refuse_cache_made_otherwise(const std::filesystem::path& dir, const nlohmann::json& had,
                                 const nlohmann::json& want);
// The training warps' settings, as caches and bundles record them.
nlohmann::json warp_settings(const PairSampling& s);
// The images of a folder (.jpg, .jpeg, .png), sorted by name.
std::vector<std::filesystem::path> image_files(const std::string& dir);
// The training images and the held-out tenth (by seed), recorded in WORK/split.json.
std::pair<std::vector<std::filesystem::path>, std::vector<std::filesystem::path>> split_images(
    const TrainOptions& o);
// HPatches layout (v_NAME/1.png .. 6.png, H_1_k) of the held-out images, for eval_hpatches.
void write_sequences(const TrainOptions& o);
// Renders --rendered_scenes scenes painted with every image of --image_path (render_scenes())
// into --write_rendered_scenes_path: scenes with known cameras for SfM, e.g. a validation set
// painted with photographs never trained on.
void write_rendered_scenes(const TrainOptions& o);
// Makes (or reuses) `pairs_per_image` warped pairs of each image and their features.
std::vector<Pair> prepare_homography_pairs(const std::vector<std::filesystem::path>& images,
                                           int pairs_per_image, const std::string& tag,
                                           const TrainOptions& o, const ModelConfig& c);
// The pairs (1, k) of --validation_sequences, with eval_hpatches's features.
std::vector<Pair> sequence_pairs(const TrainOptions& o, const ModelConfig& c);
// Descriptors of the first views, up to 20000 rows: what --init raw studies to place its carrier.
RowMatrixXf descriptor_sample(const std::vector<Pair>& pairs);

}  // namespace featurebooster::train
