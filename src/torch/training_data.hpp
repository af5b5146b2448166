#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <random>
#include <vector>

#include "featurebooster/core/types.hpp"

namespace featurebooster {

// A training pair made from one photograph, as in the paper: a 512 x 512 crop and a warped
// copy under a random homography (perspective, rotation, scale) with photometric changes.
struct WarpedPair {
  cv::Mat first, second;       // CV_8U greyscale crops
  Eigen::Matrix3d homography;  // first -> second, pixels (centre at 0)
};
struct PairSampling {
  int crop = 512;
  double max_rotation_deg = 30.0;
  double scale_range = 0.3;     // scale in [1 - r, 1 + r]
  double perspective = 0.0008;  // magnitude of the projective row
  double photometric = 1.0;     // 0: no brightness, contrast, gamma, noise, blur changes
  double shading = 0.0;         // > 0: light that varies across the image, see shading_field()
};
WarpedPair make_warped_pair(const cv::Mat& image, const PairSampling& sampling, std::mt19937& rng);

// An HPatches-style sequence from one photograph: a reference crop and `targets` warps of it.
struct WarpedSequence {
  cv::Mat reference;
  std::vector<cv::Mat> targets;
  std::vector<Eigen::Matrix3d> homographies;  // reference -> target k
};
WarpedSequence make_warped_sequence(const cv::Mat& image, int targets, const PairSampling& sampling,
                                    std::mt19937& rng);

// Labels of every (keypoint of the first image, keypoint of the second) pair from the known
// homography: 1 when the reprojection error is below `positive_px`, 0 above `negative_px`,
// -1 (ignored) between. keypoints: N x >=2 pixels.
Eigen::MatrixXi homography_labels(const RowMatrixXf& first, const RowMatrixXf& second,
                                  const Eigen::Matrix3d& homography, double positive_px = 3.0,
                                  double negative_px = 15.0);

}  // namespace featurebooster
