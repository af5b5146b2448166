#pragma once
// The trainer's pairs: two images' network inputs and how their keypoints correspond.
#include <torch/torch.h>

#include <Eigen/Core>
#include <featurebooster/colmap/database.hpp>
#include <featurebooster/core/config.hpp>
#include <opencv2/core.hpp>
#include <vector>

namespace featurebooster::train {

// One image of a pair, ready for the network.
struct View {
  torch::Tensor geometry, descriptors;  // network inputs
  RowMatrixXf keypoints;                // pixels, centre at 0
  // The extractor's bytes the descriptors were made from (SIFT's 128, ORB's 32 packed bits):
  // what a data bundle keeps, since the input recipe remakes the descriptors from them exactly.
  torch::Tensor raw_descriptors;  // uint8, rows x bytes
};

// Homography pairs label their keypoints from `homography`; real pairs (photographs with
// known cameras) carry precomputed labels, see multiview_labels().
struct Pair {
  View first, second;
  Eigen::Matrix3d homography = Eigen::Matrix3d::Identity();
  torch::Tensor labels;           // int8, first x second; undefined for homography pairs
  std::vector<bool> first_known;  // real pairs: first keypoints whose depth is known
  bool real() const { return labels.defined(); }
};

// A view of an extractor's output: the configuration's input recipe makes its descriptors
// from `raw_descriptors` (SIFT bytes, or ORB's packed bits for a +-1 input).
View feature_view(const RowMatrixXf& geometry, const RowMatrixXf& keypoints,
                  const RowMatrixXu8& raw_descriptors, const ModelConfig& c);
// OpenCV ORB (the evaluations' settings), up to `max_features`.
View orb_view(const cv::Mat& image, const ModelConfig& c, int max_features);
// COLMAP SIFT of one database image, with the configuration's input recipe.
View sift_view(const ColmapDatabase& db, const ColmapImage& im, const ModelConfig& c);

}  // namespace featurebooster::train

namespace featurebooster::train {

// `colmap feature_extractor` on every image of `image_dir` (the evaluations' SIFT settings, at
// most `max_features` per image; 0: no cap) into a database published at `db_path` only when
// complete. Its output goes to `log_path`.
void extract_colmap_sift(const std::string& image_dir, const std::string& db_path, int max_features,
                         const std::string& log_path);

}  // namespace featurebooster::train
