#include "featurebooster/eval/evaluation.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <sstream>

#include "featurebooster/core/error.hpp"

namespace featurebooster {

std::vector<double> mma_thresholds() { return {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}; }

Eigen::Matrix3d read_homography(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read homography '" + path + "'");
  Eigen::Matrix3d H;
  for (int i = 0; i < 9; ++i) {
    if (!(in >> H(i / 3, i % 3))) throw Error(path + ": expected 9 numbers");
  }
  if (!H.allFinite() || std::abs(H.determinant()) < 1e-12) {
    throw Error(path + ": not an invertible homography");
  }
  return H;
}

namespace {

namespace fs = std::filesystem;

std::string find_image(const fs::path& dir, int k) {
  for (const char* ext : {".ppm", ".png", ".jpg", ".jpeg"}) {
    if (fs::exists(dir / (std::to_string(k) + ext))) return std::to_string(k) + ext;
  }
  return "";
}

}  // namespace

std::vector<std::string> default_eval_sift_args() {
  return {"--SiftExtraction.first_octave", "0", "--SiftExtraction.peak_threshold", "0.01"};
}

std::vector<HpatchesSequence> read_hpatches_sequences(const std::string& root) {
  namespace fs = std::filesystem;
  std::vector<HpatchesSequence> out;
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(root)) {
    const std::string n = e.path().filename().string();
    if (e.is_directory() && (n.rfind("i_", 0) == 0 || n.rfind("v_", 0) == 0))
      dirs.push_back(e.path());
  }
  std::sort(dirs.begin(), dirs.end());
  for (const auto& d : dirs) {
    HpatchesSequence s;
    s.path = d.string();
    s.illumination = d.filename().string()[0] == 'i';
    s.images.push_back(find_image(d, 1));
    if (s.images[0].empty()) throw Error(s.path + ": no reference image 1.ppm/.png/.jpg");
    for (int k = 2;; ++k) {
      const std::string image = find_image(d, k);
      if (image.empty()) break;
      s.images.push_back(image);
      s.homographies.push_back(read_homography((d / ("H_1_" + std::to_string(k))).string()));
    }
    if (s.images.size() < 2) throw Error(s.path + ": needs at least images 1 and 2");
    out.push_back(std::move(s));
  }
  if (out.empty()) throw Error("'" + root + "' holds no HPatches sequences (folders i_* or v_*)");
  return out;
}

std::vector<double> homography_errors(const RowMatrixXf& keypoints1, const RowMatrixXf& keypoints2,
                                      const MatchList& matches, const Eigen::Matrix3d& H) {
  std::vector<double> errors;
  errors.reserve(matches.size());
  for (const auto& m : matches) {
    if (m[0] >= keypoints1.rows() || m[1] >= keypoints2.rows()) {
      throw Error("match index out of range");
    }
    const Eigen::Vector3d p = H * Eigen::Vector3d(keypoints1(m[0], 0), keypoints1(m[0], 1), 1.0);
    const Eigen::Vector2d q(keypoints2(m[1], 0), keypoints2(m[1], 1));
    errors.push_back((p.hnormalized() - q).norm());
  }
  return errors;
}

std::vector<double> match_accuracy(const RowMatrixXf& keypoints1, const RowMatrixXf& keypoints2,
                                   const MatchList& matches, const Eigen::Matrix3d& H,
                                   const std::vector<double>& thresholds) {
  const std::vector<double> errors = homography_errors(keypoints1, keypoints2, matches, H);
  std::vector<double> accuracy;
  for (double t : thresholds) {
    const auto correct =
        std::count_if(errors.begin(), errors.end(), [t](double e) { return e <= t; });
    accuracy.push_back(
        errors.empty() ? 0.0 : static_cast<double>(correct) / static_cast<double>(errors.size()));
  }
  return accuracy;
}

HpatchesPairAccuracy hpatches_pair_accuracy(const RowMatrixXf& keypoints1,
                                            const MatchableDescriptors& descriptors1,
                                            const RowMatrixXf& keypoints2,
                                            const MatchableDescriptors& descriptors2,
                                            const Eigen::Matrix3d& homography,
                                            const std::vector<double>& thresholds) {
  MatchOptions mutual;
  mutual.cross_check = true;
  const MatchList matches = match_descriptors(descriptors1, descriptors2, mutual);
  return {match_accuracy(keypoints1, keypoints2, matches, homography, thresholds), matches.size()};
}

std::vector<PosePair> read_pose_pairs(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read pairs file '" + path + "'");
  std::vector<PosePair> pairs;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    std::istringstream fields(line);
    PosePair p;
    if (!(fields >> p.name0)) continue;
    std::vector<double> values;
    double v = 0;
    if (!(fields >> p.name1 >> p.rotation0 >> p.rotation1)) {
      throw Error(path + ":" + std::to_string(number) + ": expected name0 name1 rot0 rot1 ...");
    }
    while (fields >> v) values.push_back(v);
    if (values.size() != 34) {
      throw Error(path + ":" + std::to_string(number) +
                  ": expected 34 numbers after the names "
                  "(K0, K1, T_0to1), got " +
                  std::to_string(values.size()));
    }
    // Row-major blocks: K0 = values[0..8], K1 = values[9..17], T_0to1 = values[18..33].
    p.K0 = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(values.data());
    p.K1 = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(values.data() + 9);
    p.T_0to1 = Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(values.data() + 18);
    pairs.push_back(p);
  }
  return pairs;
}

PoseEstimate estimate_relative_pose(const Eigen::MatrixX2d& points0,
                                    const Eigen::MatrixX2d& points1, const Eigen::Matrix3d& K0,
                                    const Eigen::Matrix3d& K1, double threshold_px,
                                    double confidence) {
  PoseEstimate best;
  const auto n = points0.rows();
  if (n < 5 || points1.rows() != n) return best;
  std::vector<cv::Point2d> p0, p1;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d a = K0.inverse() * points0.row(i).transpose().homogeneous();
    const Eigen::Vector3d b = K1.inverse() * points1.row(i).transpose().homogeneous();
    p0.emplace_back(a.x() / a.z(), a.y() / a.z());
    p1.emplace_back(b.x() / b.z(), b.y() / b.z());
  }
  const double mean_focal = (K0(0, 0) + K0(1, 1) + K1(0, 0) + K1(1, 1)) / 4.0;
  cv::Mat mask;
  const cv::Mat E = cv::findEssentialMat(p0, p1, cv::Mat::eye(3, 3, CV_64F), cv::RANSAC, confidence,
                                         threshold_px / mean_focal, mask);
  if (E.empty()) return best;
  // OpenCV may return several 3 x 3 solutions stacked vertically.
  for (int k = 0; k + 3 <= E.rows; k += 3) {
    cv::Mat R, t, candidate_mask = mask.clone();
    const int inliers = cv::recoverPose(E.rowRange(k, k + 3), p0, p1, cv::Mat::eye(3, 3, CV_64F), R,
                                        t, 1e9, candidate_mask);
    if (inliers > best.num_inliers) {
      best.ok = true;
      best.num_inliers = inliers;
      cv::cv2eigen(R, best.R);
      cv::cv2eigen(t, best.t);
    }
  }
  return best;
}

namespace {

double angle_deg(double cosine) {
  return std::acos(std::clamp(cosine, -1.0, 1.0)) * 180.0 / 3.14159265358979323846;
}

}  // namespace

PoseError relative_pose_error(const Eigen::Matrix4d& T, const Eigen::Matrix3d& R,
                              const Eigen::Vector3d& t) {
  PoseError e;
  const Eigen::Matrix3d R_gt = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t_gt = T.topRightCorner<3, 1>();
  e.rotation_deg = angle_deg(((R.transpose() * R_gt).trace() - 1.0) / 2.0);
  const double norms = t.norm() * t_gt.norm();
  const double theta = norms > 0 ? angle_deg(t.dot(t_gt) / norms) : 180.0;
  e.translation_deg = norms > 0 ? std::min(theta, 180.0 - theta) : 180.0;
  return e;
}

std::vector<double> epipolar_errors(const Eigen::MatrixX2d& points0,
                                    const Eigen::MatrixX2d& points1, const Eigen::Matrix4d& T,
                                    const Eigen::Matrix3d& K0, const Eigen::Matrix3d& K1) {
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  Eigen::Matrix3d t_skew;
  t_skew << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
  const Eigen::Matrix3d E = t_skew * T.topLeftCorner<3, 3>();
  std::vector<double> errors;
  for (Eigen::Index i = 0; i < points0.rows(); ++i) {
    const Eigen::Vector3d p0 = K0.inverse() * points0.row(i).transpose().homogeneous();
    const Eigen::Vector3d p1 = K1.inverse() * points1.row(i).transpose().homogeneous();
    const Eigen::Vector3d Ep0 = E * p0;
    const Eigen::Vector3d Etp1 = E.transpose() * p1;
    const double p1Ep0 = p1.dot(Ep0);
    errors.push_back(p1Ep0 * p1Ep0 *
                     (1.0 / Ep0.head<2>().squaredNorm() + 1.0 / Etp1.head<2>().squaredNorm()));
  }
  return errors;
}

std::vector<double> pose_auc(std::vector<double> errors, const std::vector<double>& thresholds) {
  std::sort(errors.begin(), errors.end());
  const auto n = static_cast<double>(errors.size());
  std::vector<double> aucs;
  for (double limit : thresholds) {
    // Recall r(e) is a step function rising by 1/n at each error; integrate it from 0 to limit.
    double area = 0.0;
    double previous_error = 0.0;
    double previous_recall = 0.0;
    for (std::size_t i = 0; i < errors.size() && errors[i] < limit; ++i) {
      const double recall = static_cast<double>(i + 1) / n;
      area += (errors[i] - previous_error) * (previous_recall + recall) / 2.0;  // trapezoid
      previous_error = errors[i];
      previous_recall = recall;
    }
    area += (limit - previous_error) * previous_recall;
    aucs.push_back(errors.empty() ? 0.0 : area / limit);
  }
  return aucs;
}

}  // namespace featurebooster
