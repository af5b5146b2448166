#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/types.hpp"

namespace featurebooster {

// --- Image matching, HPatches protocol (D2-Net, the paper): MMA at 1..10 px. ---

std::vector<double> mma_thresholds();  // 1, 2, ..., 10
// An HPatches H_1_k file: 3 x 3 numbers, whitespace separated.
Eigen::Matrix3d read_homography(const std::string& path);
// One HPatches-layout sequence: a folder i_* (illumination) or v_* (viewpoint) holding images
// 1..N (.ppm, .png, .jpg or .jpeg) and H_1_k mapping image 1 to image k.
struct HpatchesSequence {
  std::string path;
  bool illumination = false;
  std::vector<std::string> images;            // file names; images[0] is the reference "1.*"
  std::vector<Eigen::Matrix3d> homographies;  // H_1_k for images[1..]
};
// The sequences under root, sorted by folder name; throws when there are none or one lacks
// images 1 and 2.
std::vector<HpatchesSequence> read_hpatches_sequences(const std::string& root);
// The features the image-matching evaluations extract unless told otherwise, shared by
// `colmap_boost eval_hpatches` and the trainer's --validation_sequences so that both measure
// the same thing: `colmap feature_extractor` with these options, OpenCV ORB with this many.
std::vector<std::string> default_eval_sift_args();
constexpr int kDefaultEvalOrbFeatures = 3000;
// The fraction of matches whose first keypoint, mapped by H, lies within each threshold of its
// second keypoint (0 for every threshold when there are no matches). keypoints: N x >=2 pixels.
std::vector<double> match_accuracy(const RowMatrixXf& keypoints1, const RowMatrixXf& keypoints2,
                                   const MatchList& matches, const Eigen::Matrix3d& homography,
                                   const std::vector<double>& thresholds);
// One pair of the HPatches protocol, as eval_hpatches and the trainer's validation score it:
// mutual nearest neighbours of the descriptors (no ratio test), then match_accuracy() against H.
struct HpatchesPairAccuracy {
  std::vector<double> accuracy;  // per threshold
  std::size_t num_matches = 0;
};
HpatchesPairAccuracy hpatches_pair_accuracy(const RowMatrixXf& keypoints1,
                                            const MatchableDescriptors& descriptors1,
                                            const RowMatrixXf& keypoints2,
                                            const MatchableDescriptors& descriptors2,
                                            const Eigen::Matrix3d& homography,
                                            const std::vector<double>& thresholds);
// Per-match reprojection error in pixels (||H x1 - x2||).
std::vector<double> homography_errors(const RowMatrixXf& keypoints1, const RowMatrixXf& keypoints2,
                                      const MatchList& matches, const Eigen::Matrix3d& homography);

// --- Relative pose (the pairs-with-ground-truth format: ScanNet / YFCC in SuperGlue's form). ---

struct PosePair {
  std::string name0, name1;
  int rotation0 = 0, rotation1 = 0;  // EXIF-style quarter turns
  Eigen::Matrix3d K0, K1;
  Eigen::Matrix4d T_0to1;  // x_1 = R x_0 + t
};
// One pair per non-empty line: name0 name1 rot0 rot1 K0(9) K1(9) T_0to1(16, row-major).
std::vector<PosePair> read_pose_pairs(const std::string& path);

struct PoseEstimate {
  bool ok = false;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  int num_inliers = 0;
};
// Essential matrix by RANSAC on normalised coordinates (threshold in pixels over the mean focal
// length), then the cheirality check; the candidate with most inliers wins. points: N x 2 px.
PoseEstimate estimate_relative_pose(const Eigen::MatrixX2d& points0,
                                    const Eigen::MatrixX2d& points1, const Eigen::Matrix3d& K0,
                                    const Eigen::Matrix3d& K1, double threshold_px = 0.5,
                                    double confidence = 0.99999);

struct PoseError {
  double rotation_deg = 180.0;
  double translation_deg = 180.0;  // angle between directions, sign-agnostic (t has no scale)
  double max() const { return std::max(rotation_deg, translation_deg); }
};
PoseError relative_pose_error(const Eigen::Matrix4d& T_0to1, const Eigen::Matrix3d& R,
                              const Eigen::Vector3d& t);
// Symmetric squared epipolar distance of each correspondence in normalised coordinates
// (SuperGlue's measure; a match is usually called correct below 5e-4).
std::vector<double> epipolar_errors(const Eigen::MatrixX2d& points0,
                                    const Eigen::MatrixX2d& points1, const Eigen::Matrix4d& T_0to1,
                                    const Eigen::Matrix3d& K0, const Eigen::Matrix3d& K1);
// Area under the recall curve of pose errors up to each threshold, normalised to [0, 1].
std::vector<double> pose_auc(std::vector<double> errors, const std::vector<double>& thresholds);

}  // namespace featurebooster
