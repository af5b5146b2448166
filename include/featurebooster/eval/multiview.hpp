#pragma once

#include <Eigen/Core>
#include <functional>
#include <optional>
#include <vector>

#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/types.hpp"
#include "featurebooster/eval/sfm_evaluation.hpp"

namespace featurebooster {

// --- Real correspondences between photographs with known cameras. ---
//
// Homographies cannot show parallax, occlusion or foreshortening that varies across an image;
// photographs of one scene from known cameras can. Raw-descriptor matches that agree with the
// known epipolar geometry are triangulated, each image's depth is densified from those points,
// and every keypoint pair of two views is then labelled by where its 3D point reprojects.

// The camera for the image resized by `factor` (pixel centres stay at integers).
PinholeCamera scaled_camera(const PinholeCamera& camera, double factor);
// Maps a pixel of `first` (homogeneous) to its epipolar line in `second`.
Eigen::Matrix3d fundamental_matrix(const PinholeCamera& first, const PinholeCamera& second);
// The camera-frame depth of X (<= 0: behind the camera) and its pixel.
struct Projection {
  Eigen::Vector2d pixel;
  double depth = 0.0;
};
Projection project(const PinholeCamera& camera, const Eigen::Vector3d& world);
// The world point at camera-frame depth `depth` on the ray through `pixel`.
Eigen::Vector3d unproject(const PinholeCamera& camera, const Eigen::Vector2d& pixel, double depth);

// Sparse depth samples of one image, looked up by neighbourhood.
class DepthSamples {
 public:
  struct Lookup {
    double radius_px = 24.0;   // samples this close to the pixel count
    int min_samples = 3;       // fewer: depth unknown
    double max_spread = 0.08;  // (max - min) / median above this (an edge): unknown
  };
  DepthSamples(int width, int height, Lookup lookup);
  void add(double x, double y, double depth);
  std::optional<double> at(double x, double y) const;
  std::size_t size() const { return count_; }

 private:
  struct Sample {
    float x, y, depth;
  };
  int columns_, rows_;
  Lookup lookup_;
  std::vector<std::vector<Sample>> cells_;  // a grid of radius-sized cells
  std::size_t count_ = 0;
};

// A dense depth map, as a renderer knows it: camera-frame depth per pixel (row-major, pixel
// centres at integers; 0 where there is no surface).
class DepthMap {
 public:
  // max_step: neighbouring pixels whose depths differ by more (relatively) straddle an edge.
  DepthMap(int width, int height, std::vector<float> depth, double max_step = 0.02);
  // Bilinear between the four pixels around (x, y); unknown outside, on an edge, or off-surface.
  std::optional<double> at(double x, double y) const;
  int width() const { return width_; }
  int height() const { return height_; }
  const std::vector<float>& values() const { return depth_; }

 private:
  int width_, height_;
  std::vector<float> depth_;
  double max_step_;
};

// Any per-image depth: a keypoint's camera-frame depth, or nothing where it is unknown.
using DepthLookup = std::function<std::optional<double>(double x, double y)>;

struct TriangulationOptions {
  double max_ratio = 0.8;              // Lowe's test on the raw descriptors, mutual matches
  double max_epipolar_px = 2.0;        // also the largest reprojection error kept
  double min_triangulation_deg = 2.0;  // narrower rays fix depth poorly
  DepthSamples::Lookup lookup;
};
// For every pair of views: mutual ratio-test matches of `descriptors` (float rows) consistent
// with the known cameras, triangulated; each image gets the depths of its triangulated
// keypoints. keypoints: N x >= 2 pixels in the cameras' convention.
std::vector<DepthSamples> triangulate_depths(const std::vector<PinholeCamera>& cameras,
                                             const std::vector<RowMatrixXf>& keypoints,
                                             const std::vector<RowMatrixXf>& descriptors,
                                             const TriangulationOptions& options);

// triangulate_depths on COLMAP SIFT as a database holds it: keypoints N x >= 2 with pixel
// centres at 0.5, descriptors as bytes; the depths are for pixel centres at 0.
std::vector<DepthSamples> triangulate_colmap_sift(const std::vector<PinholeCamera>& cameras,
                                                  const std::vector<RowMatrixXf>& keypoints,
                                                  const std::vector<RowMatrixXu8>& descriptors,
                                                  const TriangulationOptions& options);

struct LabelOptions {
  double positive_px = 3.0;           // the paper's: closer to the reprojection is a correspondence
  double negative_px = 15.0;          // farther is not; between, and wherever unsure, ignored
  double occlusion_tolerance = 0.05;  // relative depth disagreement that means hidden
};
// Labels of every (keypoint of the first view, keypoint of the second) pair, as
// homography_labels gives them: 1, 0, or -1 (ignored). With depth, a keypoint's 3D point
// reprojects into the other view; a positive also needs that view to see the point (its own
// depth there agrees, or the other keypoint's 3D point reprojects back within positive_px).
// Without depth, keypoints beyond negative_px of the epipolar line are negatives, the rest
// ignored. `first_known` (optional): which first keypoints had a usable depth.
Eigen::MatrixXi multiview_labels(const PinholeCamera& first_camera, const RowMatrixXf& first,
                                 const DepthSamples& first_depth,
                                 const PinholeCamera& second_camera, const RowMatrixXf& second,
                                 const DepthSamples& second_depth, const LabelOptions& options,
                                 std::vector<bool>* first_known = nullptr);
// The same with any depth source (a DepthMap of a rendered view, for example).
Eigen::MatrixXi multiview_labels(const PinholeCamera& first_camera, const RowMatrixXf& first,
                                 const DepthLookup& first_depth, const PinholeCamera& second_camera,
                                 const RowMatrixXf& second, const DepthLookup& second_depth,
                                 const LabelOptions& options,
                                 std::vector<bool>* first_known = nullptr);

// How many keypoints of the first view have at least one correspondence (label 1).
std::size_t num_rows_with_positive(const Eigen::MatrixXi& labels);

// Matches judged by labels: a match whose first keypoint has a known depth is correct when
// labelled 1 and wrong otherwise (its reprojection is farther than positive_px, or the other
// view does not see it); other matches cannot be judged.
struct JudgedMatches {
  std::size_t matches = 0, judged = 0, correct = 0;
  double accuracy() const {
    return judged > 0 ? static_cast<double>(correct) / static_cast<double>(judged) : 0.0;
  }
};
JudgedMatches judge_matches(const MatchList& matches, const std::vector<bool>& first_known,
                            const std::function<int(std::uint32_t, std::uint32_t)>& label);

}  // namespace featurebooster
