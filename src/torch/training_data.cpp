#include "training_data.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

// Light that changes across the image (clouds, another time of day): a smooth gain of 4 x 4
// random log-gains within +-strength, and half the time a soft-edged shadow on one side of a
// random line, darker by up to `strength` (at most 0.8).
cv::Mat shading_field(cv::Size size, double strength, std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  cv::Mat coarse(4, 4, CV_32F);
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 4; ++x) coarse.at<float>(y, x) = static_cast<float>(strength * unit(rng));
  }
  cv::Mat gain;
  cv::resize(coarse, gain, size, 0, 0, cv::INTER_CUBIC);
  cv::exp(gain, gain);
  if (unit(rng) > 0.0) {
    const double angle = 3.14159265358979323846 * unit(rng);
    const double offset = 0.3 * unit(rng) * std::min(size.width, size.height);
    const double softness = 4.0 + 20.0 * (unit(rng) + 1.0);
    const double depth = std::min(0.8, strength * (0.5 + 0.25 * (unit(rng) + 1.0)));
    const double nx = std::cos(angle), ny = std::sin(angle);
    for (int y = 0; y < size.height; ++y) {
      auto* row = gain.ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        const double d = nx * (x - size.width / 2.0) + ny * (y - size.height / 2.0) - offset;
        const double inside = 1.0 / (1.0 + std::exp(d / softness));
        row[x] *= static_cast<float>(1.0 - depth * inside);
      }
    }
  }
  return gain;
}

cv::Mat photometric_change(const cv::Mat& image, double strength, double shading,
                           std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  cv::Mat f;
  image.convertTo(f, CV_32F, 1.0 / 255.0);
  const double contrast = 1.0 + 0.3 * strength * unit(rng);
  const double brightness = 0.15 * strength * unit(rng);
  const double gamma = std::exp(0.3 * strength * unit(rng));
  f = f * contrast + brightness;
  cv::max(f, 0.0, f);
  cv::min(f, 1.0, f);
  cv::pow(f, gamma, f);
  if (shading > 0.0) {
    f = f.mul(shading_field(f.size(), shading, rng));
    cv::min(f, 1.0, f);
  }
  if (strength > 0 && unit(rng) > 0.0)
    cv::GaussianBlur(f, f, cv::Size(0, 0), 0.5 + 0.7 * (unit(rng) + 1.0));
  cv::Mat noise(f.size(), CV_32F);
  cv::randn(noise, 0.0, 0.02 * strength * (unit(rng) + 1.0) / 2.0);
  f += noise;
  cv::Mat out;
  f.convertTo(out, CV_8U, 255.0);
  return out;
}

cv::Mat random_crop(const cv::Mat& image, int crop, std::mt19937& rng) {
  if (image.empty() || image.type() != CV_8U)
    throw Error("training images must be 8-bit greyscale");
  cv::Mat base = image;
  const double shortest = std::min(image.cols, image.rows);
  if (shortest < crop)
    cv::resize(image, base, cv::Size(), crop / shortest, crop / shortest, cv::INTER_AREA);
  std::uniform_int_distribution<int> x0(0, base.cols - crop), y0(0, base.rows - crop);
  return base(cv::Rect(x0(rng), y0(rng), crop, crop)).clone();
}

// Rotation and scale about the crop centre, then a small projective part.
Eigen::Matrix3d random_homography(const PairSampling& s, std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const double c = s.crop / 2.0;
  const double angle = s.max_rotation_deg * unit(rng) * 3.14159265358979323846 / 180.0;
  const double scale = 1.0 + s.scale_range * unit(rng);
  Eigen::Matrix3d to_centre, rotate, back, project;
  to_centre << 1, 0, -c, 0, 1, -c, 0, 0, 1;
  rotate << scale * std::cos(angle), -scale * std::sin(angle), 0, scale * std::sin(angle),
      scale * std::cos(angle), 0, 0, 0, 1;
  back << 1, 0, c, 0, 1, c, 0, 0, 1;
  project << 1, 0, 0, 0, 1, 0, s.perspective * unit(rng), s.perspective * unit(rng), 1;
  return back * project * rotate * to_centre;
}

cv::Mat warp(const cv::Mat& crop, const Eigen::Matrix3d& homography) {
  cv::Mat H, warped;
  cv::eigen2cv(homography, H);
  cv::warpPerspective(crop, warped, H, crop.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return warped;
}

}  // namespace

WarpedPair make_warped_pair(const cv::Mat& image, const PairSampling& s, std::mt19937& rng) {
  WarpedPair p;
  p.first = random_crop(image, s.crop, rng);
  p.homography = random_homography(s, rng);
  p.second = photometric_change(warp(p.first, p.homography), s.photometric, s.shading, rng);
  p.first = photometric_change(p.first, s.photometric, s.shading, rng);
  return p;
}

WarpedSequence make_warped_sequence(const cv::Mat& image, int targets, const PairSampling& s,
                                    std::mt19937& rng) {
  WarpedSequence q;
  const cv::Mat crop = random_crop(image, s.crop, rng);
  q.reference = photometric_change(crop, s.photometric, s.shading, rng);
  for (int k = 0; k < targets; ++k) {
    q.homographies.push_back(random_homography(s, rng));
    q.targets.push_back(
        photometric_change(warp(crop, q.homographies.back()), s.photometric, s.shading, rng));
  }
  return q;
}

Eigen::MatrixXi homography_labels(const RowMatrixXf& first, const RowMatrixXf& second,
                                  const Eigen::Matrix3d& H, double positive_px,
                                  double negative_px) {
  Eigen::MatrixXi labels(first.rows(), second.rows());
  for (Eigen::Index i = 0; i < first.rows(); ++i) {
    const Eigen::Vector2d p = (H * Eigen::Vector3d(first(i, 0), first(i, 1), 1.0)).hnormalized();
    for (Eigen::Index j = 0; j < second.rows(); ++j) {
      const double e = (p - Eigen::Vector2d(second(j, 0), second(j, 1))).norm();
      labels(i, j) = e < positive_px ? 1 : e > negative_px ? 0 : -1;
    }
  }
  return labels;
}

}  // namespace featurebooster
