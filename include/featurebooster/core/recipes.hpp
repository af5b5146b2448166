#pragma once

#include <cstdint>
#include <vector>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/types.hpp"

namespace cv {
class KeyPoint;
}

namespace featurebooster {

// The published input recipes: they turn stored features into what the network was trained on.

// (x - w/2) / (0.7 max(w, h)), likewise for y.
void normalize_xy(RowMatrixXf& geometry, int image_width, int image_height);

// COLMAP keypoint rows of 2, 4 or 6 columns -> N x 4 (x, y, scale, orientation), in pixels.
RowMatrixXf colmap_keypoints_to_four_columns(const RowMatrixXf& keypoints);

// COLMAP keypoint rows of 2 (x, y), 4 (x, y, scale, orientation) or 6 (x, y, a11, a12, a21,
// a22) columns -> N x 4 (normalised x, y, scale, orientation). Two columns give scale 1, angle 0.
RowMatrixXf geometry_from_colmap(const RowMatrixXf& keypoints, int image_width, int image_height);

// cv::KeyPoint -> N x 4 [x', y', size / size_divisor, angle in radians].
RowMatrixXf geometry_from_opencv(const std::vector<cv::KeyPoint>& keypoints, float size_divisor,
                                 int image_width, int image_height);

// uint8 SIFT rows / 512, then L2-normalised per row.
RowMatrixXf sift_from_uint8(const RowMatrixXu8& descriptors);
// Rows scaled to unit L2 norm (zero rows stay zero).
void l2_normalize_rows(RowMatrixXf& m);
// RootSIFT: L1-normalise, square root (rows then have unit L2 norm).
RowMatrixXf rootsift_from_uint8(const RowMatrixXu8& descriptors);
// L2 SIFT recovered from `colmap feature_extractor`'s RootSIFT bytes: (u / 512)^2, then
// L2-normalised per row.
RowMatrixXf l2_sift_from_rootsift_uint8(const RowMatrixXu8& descriptors);
// A SIFT model's network input from COLMAP's uint8 descriptors, by its recipe:
// kL2FromRootSiftBytes as above, otherwise sift_from_uint8.
RowMatrixXf sift_input_from_uint8(DescriptorInput recipe, const RowMatrixXu8& descriptors);

// Binary descriptors: byte j bit k (LSB first) is column 8j + k; set bits -> +1, clear -> -1.
RowMatrixXf unpack_bits_pm1(const RowMatrixXu8& packed);
// Column c becomes bit (c % 8) of byte c / 8, set where value >= 0.
RowMatrixXu8 pack_signs(const RowMatrixXf& values);

}  // namespace featurebooster
