#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/types.hpp"

namespace featurebooster {

// One method's mean matching accuracy per threshold, per category (a category may be empty: not
// drawn).
struct MmaCurves {
  std::string method;
  std::vector<double> all, illumination, viewpoint;  // same length as thresholds, or empty
};

// The paper's figure: three panels side by side ("Overall", "Illumination", "Viewpoint"), x axis
// "threshold [px]" with the thresholds as ticks, y axis "MMA" from 0 to 1 with ticks 0, 0.2, ... 1,
// grid lines, one colour per method (a fixed, distinguishable palette, cycling), a legend naming
// each method with its colour (a band below the panels, wrapping onto more rows when needed), a
// line with small circle markers per curve. White background. Returns the image (CV_8UC3), about
// 1500 x 520 pixels. Thresholds must be finite and strictly increasing, curves of their length
// or empty, values in [0, 1]; otherwise throws featurebooster::Error.
cv::Mat plot_mma_curves(const std::vector<double>& thresholds,
                        const std::vector<MmaCurves>& methods);

// Writes an 8-bit image (1, 3 or 4 channels, BGR order as OpenCV keeps it) as PNG atomically
// (temporary file in the same folder, then rename); throws featurebooster::Error naming the path
// if it cannot be written.
void write_png(const std::string& path, const cv::Mat& image);

// Side-by-side drawing of two 8-bit images (grey or colour, any sizes; the shorter is padded at
// the bottom), a circle at each matched keypoint and a line per match: green for correct (1), red
// for wrong (0), yellow when unknown (-1). `correct` is empty (all unknown) or one entry per
// match. keypoints are N x >=2 (x, y in pixels, pixel centre at 0). A caption line at the top:
// `caption` (e.g. "SIFT+Boost-F: 812 matches, 640 correct"). Returns a CV_8UC3 image of width
// image1.cols + image2.cols and height max(rows) + the caption band.
cv::Mat draw_matches(const cv::Mat& image1, const cv::Mat& image2, const RowMatrixXf& keypoints1,
                     const RowMatrixXf& keypoints2, const MatchList& matches,
                     const std::vector<int>& correct, const std::string& caption);

}  // namespace featurebooster
