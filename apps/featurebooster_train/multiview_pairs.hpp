#pragma once
// The trainer's second data source: real pairs of photographs with known cameras.
#include <filesystem>
#include <string>
#include <vector>

#include "scene_renderer.hpp"
#include "views.hpp"

namespace featurebooster::train {

struct MultiviewSource {
  std::vector<std::string> train_scenes;       // SCENE/images/*.jpg, SCENE/gt/*.camera
  std::vector<std::string> validation_scenes;  // every pair of these validates
  int holdout = 5;         // the last images (by name) of each training scene validate
  double scale = 0.5;      // images (and cameras) resized by this before extraction
  int min_positives = 32;  // a pair with fewer labelled correspondences is dropped
  double positive_px = 3.0, negative_px = 15.0;  // at the resized scale
  int max_features = 2048;
  // Rendered scenes (scene_renderer.hpp), for training only: painted with `textures` (the
  // training photographs, never the held-out ones), made in WORK/rendered.
  int rendered_scenes = 0;
  RenderOptions render;
  std::vector<std::string> textures;
  unsigned seed = 0;
};

struct MultiviewPairs {
  std::vector<Pair> train, validation;
};

// Resized images, COLMAP SIFT, depth triangulated from raw SIFT matches with the known
// cameras, then each overlapping pair labelled (multiview_labels). Cached in
// WORK/multiview-SCENE (refused when made with other settings). Pairs between a training and
// a held-out image are dropped. ORB configurations get ORB views of the same images, labelled
// with the SIFT depths. Rendered scenes' pairs are labelled with their exact depth maps and
// join the training pairs.
MultiviewPairs prepare_multiview(const MultiviewSource& source, const ModelConfig& c,
                                 const std::string& work_path);

// Renders `source.rendered_scenes` scenes into ROOT/NNNN (write_rendered_scene's layout), each
// painted with textures the seed draws from `source.textures`; scenes already there are kept, and
// a ROOT made with other settings is refused. Returns the scenes' folders.
std::vector<std::filesystem::path> render_scenes(const MultiviewSource& source,
                                                 const std::filesystem::path& root);

// Mutual nearest neighbours of one real pair judged by its labels (judge_matches()): the
// accuracy, and the correct and all matches.
struct LabelledAccuracy {
  double mma = 0.0;
  double correct_per_pair = 0.0;
  double matches_per_pair = 0.0;
};
LabelledAccuracy labelled_accuracy(const Pair& p, const RowMatrixXf& first,
                                   const RowMatrixXf& second, bool binary);

}  // namespace featurebooster::train
