#include "featurebooster/core/recipes.hpp"

#include <cmath>
#include <opencv2/core/types.hpp>

#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

void check_image_size(int width, int height) {
  if (width <= 0 || height <= 0) {
    throw Error("image size must be positive, got " + std::to_string(width) + "x" +
                std::to_string(height));
  }
}

constexpr float kDegreesToRadians = 3.14159265358979323846F / 180.0F;

}  // namespace

void normalize_xy(RowMatrixXf& geometry, int image_width, int image_height) {
  check_image_size(image_width, image_height);
  const float w = static_cast<float>(image_width);
  const float h = static_cast<float>(image_height);
  const float scale = 0.7F * std::max(w, h);
  geometry.col(0) = (geometry.col(0).array() - w / 2.0F) / scale;
  geometry.col(1) = (geometry.col(1).array() - h / 2.0F) / scale;
}

RowMatrixXf colmap_keypoints_to_four_columns(const RowMatrixXf& keypoints) {
  const Eigen::Index n = keypoints.rows();
  RowMatrixXf g(n, 4);
  switch (keypoints.cols()) {
    case 2:
      g.leftCols(2) = keypoints;
      g.col(2).setOnes();
      g.col(3).setZero();
      break;
    case 4:
      g = keypoints;
      break;
    case 6:
      g.leftCols(2) = keypoints.leftCols(2);
      for (Eigen::Index i = 0; i < n; ++i) {
        const float a11 = keypoints(i, 2);
        const float a12 = keypoints(i, 3);
        const float a21 = keypoints(i, 4);
        const float a22 = keypoints(i, 5);
        g(i, 2) = (std::hypot(a11, a21) + std::hypot(a12, a22)) / 2.0F;
        g(i, 3) = std::atan2(a21, a11);
      }
      break;
    default:
      throw Error("COLMAP keypoints must have 2, 4 or 6 columns, got " +
                  std::to_string(keypoints.cols()));
  }
  return g;
}

RowMatrixXf geometry_from_colmap(const RowMatrixXf& keypoints, int image_width, int image_height) {
  RowMatrixXf g = colmap_keypoints_to_four_columns(keypoints);
  normalize_xy(g, image_width, image_height);
  return g;
}

RowMatrixXf geometry_from_opencv(const std::vector<cv::KeyPoint>& keypoints, float size_divisor,
                                 int image_width, int image_height) {
  RowMatrixXf g(static_cast<Eigen::Index>(keypoints.size()), 4);
  for (std::size_t i = 0; i < keypoints.size(); ++i) {
    const cv::KeyPoint& k = keypoints[i];
    const auto r = static_cast<Eigen::Index>(i);
    g(r, 0) = k.pt.x;
    g(r, 1) = k.pt.y;
    g(r, 2) = k.size / size_divisor;
    g(r, 3) = k.angle * kDegreesToRadians;
  }
  normalize_xy(g, image_width, image_height);
  return g;
}

void l2_normalize_rows(RowMatrixXf& m) {
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    const float norm = m.row(i).norm();
    if (norm > 0.0F) m.row(i) /= norm;
  }
}

RowMatrixXf sift_from_uint8(const RowMatrixXu8& descriptors) {
  RowMatrixXf d = descriptors.cast<float>() / 512.0F;
  l2_normalize_rows(d);
  return d;
}

RowMatrixXf l2_sift_from_rootsift_uint8(const RowMatrixXu8& descriptors) {
  RowMatrixXf d = (descriptors.cast<float>() / 512.0F).array().square().matrix();
  l2_normalize_rows(d);
  return d;
}

RowMatrixXf sift_input_from_uint8(DescriptorInput recipe, const RowMatrixXu8& descriptors) {
  return recipe == DescriptorInput::kL2FromRootSiftBytes ? l2_sift_from_rootsift_uint8(descriptors)
                                                         : sift_from_uint8(descriptors);
}

RowMatrixXf rootsift_from_uint8(const RowMatrixXu8& descriptors) {
  RowMatrixXf d = descriptors.cast<float>();
  for (Eigen::Index i = 0; i < d.rows(); ++i) {
    const float l1 = d.row(i).sum();
    if (l1 > 0.0F) d.row(i) = (d.row(i) / l1).array().sqrt().matrix();
  }
  return d;
}

RowMatrixXf unpack_bits_pm1(const RowMatrixXu8& packed) {
  RowMatrixXf out(packed.rows(), packed.cols() * 8);
  for (Eigen::Index i = 0; i < packed.rows(); ++i) {
    for (Eigen::Index j = 0; j < packed.cols(); ++j) {
      const unsigned byte = packed(i, j);
      for (int k = 0; k < 8; ++k) out(i, 8 * j + k) = ((byte >> k) & 1U) != 0 ? 1.0F : -1.0F;
    }
  }
  return out;
}

RowMatrixXu8 pack_signs(const RowMatrixXf& values) {
  if (values.cols() % 8 != 0) {
    throw Error("cannot pack " + std::to_string(values.cols()) + " columns into bytes");
  }
  RowMatrixXu8 out = RowMatrixXu8::Zero(values.rows(), values.cols() / 8);
  for (Eigen::Index i = 0; i < values.rows(); ++i) {
    for (Eigen::Index c = 0; c < values.cols(); ++c) {
      if (values(i, c) >= 0.0F) out(i, c / 8) |= static_cast<unsigned char>(1U << (c % 8));
    }
  }
  return out;
}

}  // namespace featurebooster
