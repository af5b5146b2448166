#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace featurebooster {

// --- Structure from motion against ground-truth cameras. ---

// One camera's pose: x_camera = rotation * (X - centre).
struct CameraPose {
  std::string name;  // the image name, as COLMAP's database and model hold it
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // world to camera
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
};

// A calibrated pinhole camera (no distortion): a world point X is seen at pixel
// intrinsics * pose.rotation * (X - pose.centre), dehomogenised; pixel centres at integers.
struct PinholeCamera {
  CameraPose pose;
  Eigen::Matrix3d intrinsics = Eigen::Matrix3d::Identity();
  int width = 0, height = 0;
};
// One of Strecha's NAME.camera files; refuses non-zero distortion.
PinholeCamera read_strecha_camera(const std::string& file);
// Writes `camera` in that format (no distortion), whole or not at all.
void write_strecha_camera(const std::string& file, const PinholeCamera& camera);

// The registered images of a COLMAP sparse model folder (images.bin, or images.txt).
std::vector<CameraPose> read_colmap_poses(const std::string& model_path);
// Strecha et al.'s ground truth: a folder of NAME.camera files (K, distortion, R camera to world,
// centre C, image size; see ../shared/data/multiview-gt/README.md). NAME is the image name.
std::vector<CameraPose> read_strecha_cameras(const std::string& gt_path);
// A ground-truth folder in either form: a COLMAP model (images.bin / images.txt) or Strecha's.
std::vector<CameraPose> read_ground_truth_poses(const std::string& gt_path);

// The similarity (Umeyama) that maps `from` onto `to` best in the least-squares sense:
// to ~ scale * rotation * from + translation.
struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Vector3d apply(const Eigen::Vector3d& x) const {
    return scale * rotation * x + translation;
  }
};
Similarity align_similarity(const std::vector<Eigen::Vector3d>& from,
                            const std::vector<Eigen::Vector3d>& to);

struct SfmAccuracy {
  std::size_t num_gt_images = 0;
  std::size_t num_registered = 0;  // registered images that the ground truth has
  // Camera centres after the similarity alignment of the registered centres to the ground
  // truth, in the ground truth's units.
  double centre_rmse = 0.0;
  double centre_max = 0.0;
  // Rotation errors between every pair of registered cameras (no alignment needed, so the
  // alignment's poorly fixed roll about a camera path cannot leak in), degrees.
  double rotation_median_deg = 0.0;
  double rotation_max_deg = 0.0;
  Similarity alignment;
};
// Needs at least three registered images the ground truth knows, whose centres are not on one
// line; registered images the ground truth lacks are an error (a different scene?).
SfmAccuracy evaluate_sfm(const std::vector<CameraPose>& estimate,
                         const std::vector<CameraPose>& ground_truth);

}  // namespace featurebooster
