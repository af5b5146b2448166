// The MMA figure, match drawings and PNG writing, checked through the pixels they produce.
#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <tuple>

#include "featurebooster/core/error.hpp"
#include "featurebooster/eval/plots.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

const std::vector<double> kThresholds = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};

// Grid, axes and text are grey or black; only curves, markers and legend swatches are coloured.
bool coloured(const cv::Vec3b& px) {
  const int hi = std::max({px[0], px[1], px[2]});
  const int lo = std::min({px[0], px[1], px[2]});
  return hi - lo > 60;
}

// Panel k of the figure, above the legend band (the legend sits in the bottom rows).
cv::Rect panel(const cv::Mat& figure, int k) {
  const int w = figure.cols / 3;
  return {k * w, 0, w, figure.rows * 9 / 10};
}

int count_coloured(const cv::Mat& image, const cv::Rect& region) {
  int n = 0;
  for (int y = region.y; y < region.y + region.height; ++y) {
    for (int x = region.x; x < region.x + region.width; ++x)
      n += coloured(image.at<cv::Vec3b>(y, x));
  }
  return n;
}

// The most frequent coloured pixel value in `region` (the pure curve colour; anti-aliased edges
// are blends and each is rarer).
cv::Vec3b dominant_colour(const cv::Mat& image, const cv::Rect& region) {
  std::map<std::tuple<int, int, int>, int> counts;
  for (int y = region.y; y < region.y + region.height; ++y) {
    for (int x = region.x; x < region.x + region.width; ++x) {
      const cv::Vec3b px = image.at<cv::Vec3b>(y, x);
      if (coloured(px)) ++counts[{px[0], px[1], px[2]}];
    }
  }
  EXPECT_FALSE(counts.empty()) << "no coloured pixels in the region";
  if (counts.empty()) return {};
  const auto best =
      std::max_element(counts.begin(), counts.end(),
                       [](const auto& a, const auto& b) { return a.second < b.second; });
  return {static_cast<uchar>(std::get<0>(best->first)),
          static_cast<uchar>(std::get<1>(best->first)),
          static_cast<uchar>(std::get<2>(best->first))};
}

int count_colour(const cv::Mat& image, const cv::Rect& region, const cv::Vec3b& colour) {
  int n = 0;
  for (int y = region.y; y < region.y + region.height; ++y) {
    for (int x = region.x; x < region.x + region.width; ++x) {
      n += image.at<cv::Vec3b>(y, x) == colour;
    }
  }
  return n;
}

// Mean row of the coloured pixels of a region.
double mean_coloured_row(const cv::Mat& image, const cv::Rect& region) {
  double sum = 0.0;
  int n = 0;
  for (int y = region.y; y < region.y + region.height; ++y) {
    for (int x = region.x; x < region.x + region.width; ++x) {
      if (coloured(image.at<cv::Vec3b>(y, x))) {
        sum += y;
        ++n;
      }
    }
  }
  EXPECT_GT(n, 0);
  return n > 0 ? sum / n : 0.0;
}

std::vector<double> constant(double value) {
  return std::vector<double>(kThresholds.size(), value);
}

std::vector<std::string> list_dir(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace

TEST(MmaPlot, SizeTypeAndWhiteBackground) {
  const std::vector<fb::MmaCurves> methods = {
      {"SIFT", constant(0.3), constant(0.4), constant(0.2)},
      {"SIFT+Boost-F", constant(0.5), constant(0.6), constant(0.4)},
      {"ORB", constant(0.2), constant(0.3), constant(0.1)}};
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, methods);
  EXPECT_EQ(figure.type(), CV_8UC3);
  EXPECT_NEAR(figure.cols, 1500, 100);
  EXPECT_NEAR(figure.rows, 520, 40);
  EXPECT_EQ(figure.at<cv::Vec3b>(0, 0), cv::Vec3b(255, 255, 255));
  EXPECT_EQ(figure.at<cv::Vec3b>(figure.rows - 1, figure.cols - 1), cv::Vec3b(255, 255, 255));
}

TEST(MmaPlot, CurveAppearsNearTheTopOfItsPanelOnly) {
  const std::vector<fb::MmaCurves> methods = {{"perfect", constant(1.0), {}, {}}};
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, methods);
  const cv::Rect first = panel(figure, 0);
  const cv::Rect top(first.x, 0, first.width, figure.rows / 5);
  const cv::Rect below(first.x, top.height, first.width, first.height - top.height);
  EXPECT_GT(count_coloured(figure, top), 200);  // a line across the panel, plus markers
  EXPECT_EQ(count_coloured(figure, below), 0);
  EXPECT_EQ(count_coloured(figure, panel(figure, 1)), 0);
  EXPECT_EQ(count_coloured(figure, panel(figure, 2)), 0);
}

TEST(MmaPlot, CurveHeightFollowsTheValues) {
  const auto row_of = [](double value) {
    const cv::Mat figure = fb::plot_mma_curves(kThresholds, {{"m", constant(value), {}, {}}});
    return mean_coloured_row(figure, panel(figure, 0));
  };
  const double top = row_of(1.0);
  const double middle = row_of(0.5);
  const double bottom = row_of(0.0);
  EXPECT_GT(bottom - top, 200.0);  // the y axis spans most of the figure's height
  EXPECT_NEAR(middle, (top + bottom) / 2.0, 3.0);

  // A rising curve: low on the left (late rows), high on the right.
  std::vector<double> rising;
  for (std::size_t i = 0; i < kThresholds.size(); ++i)
    rising.push_back(static_cast<double>(i) / 9.0);
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, {{"m", rising, {}, {}}});
  const cv::Rect p = panel(figure, 0);
  const double left = mean_coloured_row(figure, {p.x, p.y, p.width / 3, p.height});
  const double right =
      mean_coloured_row(figure, {p.x + 2 * p.width / 3, p.y, p.width / 3, p.height});
  EXPECT_GT(left - right, 100.0);
}

TEST(MmaPlot, TwoMethodsGetDifferentColoursAndBothAreInTheLegend) {
  const std::vector<fb::MmaCurves> methods = {{"A", {}, constant(0.5), {}},
                                              {"B", {}, {}, constant(0.5)}};
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, methods);
  EXPECT_EQ(count_coloured(figure, panel(figure, 0)), 0);
  const cv::Vec3b a = dominant_colour(figure, panel(figure, 1));
  const cv::Vec3b b = dominant_colour(figure, panel(figure, 2));
  EXPECT_NE(a, b);
  const cv::Rect legend(0, figure.rows * 9 / 10, figure.cols, figure.rows - figure.rows * 9 / 10);
  EXPECT_GT(count_colour(figure, legend, a), 10);
  EXPECT_GT(count_colour(figure, legend, b), 10);
}

TEST(MmaPlot, EmptyCategoryDrawsNothingInThatPanel) {
  const std::vector<fb::MmaCurves> methods = {{"m", constant(0.7), {}, constant(0.4)}};
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, methods);
  EXPECT_GT(count_coloured(figure, panel(figure, 0)), 0);
  EXPECT_EQ(count_coloured(figure, panel(figure, 1)), 0);
  EXPECT_GT(count_coloured(figure, panel(figure, 2)), 0);
}

TEST(MmaPlot, PaletteCyclesAndLegendWraps) {
  std::vector<fb::MmaCurves> methods;
  for (int i = 0; i < 12; ++i) methods.push_back({"Method " + std::to_string(i), {}, {}, {}});
  methods[0].illumination = constant(0.5);
  methods[10].viewpoint = constant(0.5);
  const cv::Mat figure = fb::plot_mma_curves(kThresholds, methods);
  EXPECT_EQ(dominant_colour(figure, panel(figure, 1)), dominant_colour(figure, panel(figure, 2)));
  const cv::Mat few = fb::plot_mma_curves(kThresholds, {methods[0]});
  EXPECT_GT(figure.rows, few.rows);  // twelve legend entries need a second row
}

TEST(MmaPlot, RejectsInconsistentInput) {
  EXPECT_THROW(fb::plot_mma_curves({}, {}), fb::Error);
  EXPECT_THROW(fb::plot_mma_curves({1, 3, 2}, {}), fb::Error);
  EXPECT_THROW(fb::plot_mma_curves(kThresholds, {{"short", {0.5, 0.6}, {}, {}}}), fb::Error);
  EXPECT_THROW(fb::plot_mma_curves(kThresholds, {{"big", constant(1.5), {}, {}}}), fb::Error);
  EXPECT_NO_THROW(fb::plot_mma_curves({5}, {{"one", {0.5}, {0.2}, {}}}));
}

TEST(WritePng, RoundTripKeepsEveryPixel) {
  const std::string dir = fbtest::temp_dir("plots_png_round_trip");
  cv::Mat colour(23, 37, CV_8UC3);
  cv::randu(colour, 0, 256);
  const std::string colour_path = dir + "/colour.png";
  fb::write_png(colour_path, colour);
  const cv::Mat colour_back = cv::imread(colour_path, cv::IMREAD_UNCHANGED);
  ASSERT_EQ(colour_back.type(), CV_8UC3);
  ASSERT_EQ(colour_back.size(), colour.size());
  EXPECT_EQ(cv::norm(colour, colour_back, cv::NORM_INF), 0.0);

  cv::Mat grey(19, 11, CV_8UC1);
  cv::randu(grey, 0, 256);
  const std::string grey_path = dir + "/grey.png";
  fb::write_png(grey_path, grey);
  const cv::Mat grey_back = cv::imread(grey_path, cv::IMREAD_UNCHANGED);
  ASSERT_EQ(grey_back.type(), CV_8UC1);
  EXPECT_EQ(cv::norm(grey, grey_back, cv::NORM_INF), 0.0);

  // A region of a larger image (rows not contiguous) is written as that region.
  const cv::Mat roi = colour(cv::Rect(3, 4, 10, 9));
  fb::write_png(colour_path, roi);  // replaces the earlier file
  EXPECT_EQ(cv::norm(roi, cv::imread(colour_path, cv::IMREAD_UNCHANGED), cv::NORM_INF), 0.0);
  EXPECT_EQ(list_dir(dir), (std::vector<std::string>{"colour.png", "grey.png"}));
}

TEST(WritePng, UnwritablePathThrowsNamingItAndLeavesNoTemporaryFile) {
  const std::string dir = fbtest::temp_dir("plots_png_unwritable");
  const std::string missing = dir + "/no_such_dir/plot.png";
  const cv::Mat image(5, 5, CV_8UC3, cv::Scalar(1, 2, 3));
  try {
    fb::write_png(missing, image);
    FAIL() << "expected featurebooster::Error";
  } catch (const fb::Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
  EXPECT_TRUE(list_dir(dir).empty());

  // The rename step failing (a directory in the way) must clean up the temporary file too.
  std::filesystem::create_directory(dir + "/taken");
  EXPECT_THROW(fb::write_png(dir + "/taken", image), fb::Error);
  EXPECT_EQ(list_dir(dir), std::vector<std::string>{"taken"});
  EXPECT_THROW(fb::write_png(dir + "/empty.png", cv::Mat()), fb::Error);
}

namespace {

// The most saturated pixel within one pixel of `p` (anti-aliasing spreads a thin line).
cv::Vec3b strongest_near(const cv::Mat& image, cv::Point p) {
  cv::Vec3b best(128, 128, 128);
  int best_spread = -1;
  for (int dy = -1; dy <= 1; ++dy) {
    for (int dx = -1; dx <= 1; ++dx) {
      const cv::Vec3b px = image.at<cv::Vec3b>(p.y + dy, p.x + dx);
      const int spread = std::max({px[0], px[1], px[2]}) - std::min({px[0], px[1], px[2]});
      if (spread > best_spread) {
        best_spread = spread;
        best = px;
      }
    }
  }
  return best;
}

// BGR channels expected full (255) must be high, those expected 0 low.
void expect_hue(const cv::Vec3b& px, const cv::Vec3b& expected, const char* what) {
  for (int c = 0; c < 3; ++c) {
    if (expected[c] == 255) {
      EXPECT_GT(px[c], 160) << what << ": channel " << c << " of " << px;
    } else {
      EXPECT_LT(px[c], 100) << what << ": channel " << c << " of " << px;
    }
  }
}

struct MatchScene {
  cv::Mat image1 = cv::Mat(80, 100, CV_8UC1, cv::Scalar(128));            // grey, 100 x 80
  cv::Mat image2 = cv::Mat(120, 60, CV_8UC3, cv::Scalar(128, 128, 128));  // colour, 60 x 120
  fb::RowMatrixXf keypoints1 = fb::RowMatrixXf(3, 4);
  fb::RowMatrixXf keypoints2 = fb::RowMatrixXf(3, 2);
  fb::MatchList matches = {{0, 0}, {1, 1}, {2, 2}};
  MatchScene() {
    keypoints1 << 20, 20, 1, 0, 20, 40, 1, 0, 20, 60, 1, 0;
    keypoints2 << 30, 20, 30, 50, 30, 90;
  }
};

}  // namespace

TEST(DrawMatches, SizeIsSideBySidePlusCaptionBand) {
  const MatchScene s;
  const cv::Mat out =
      fb::draw_matches(s.image1, s.image2, s.keypoints1, s.keypoints2, s.matches, {}, "caption");
  EXPECT_EQ(out.type(), CV_8UC3);
  EXPECT_EQ(out.cols, 160);
  const int band = out.rows - 120;
  EXPECT_GT(band, 10);
  EXPECT_LE(band, 60);
  // The images are copied below the band, the grey one converted to colour.
  EXPECT_EQ(out.at<cv::Vec3b>(band + 75, 90), cv::Vec3b(128, 128, 128));
  EXPECT_EQ(out.at<cv::Vec3b>(band + 110, 150), cv::Vec3b(128, 128, 128));
  EXPECT_NE(out.at<cv::Vec3b>(band + 100, 50), cv::Vec3b(128, 128, 128));  // padding, not image
}

TEST(DrawMatches, LineColourTellsCorrectWrongAndUnknown) {
  const MatchScene s;
  const cv::Mat out = fb::draw_matches(s.image1, s.image2, s.keypoints1, s.keypoints2, s.matches,
                                       {1, 0, -1}, "three matches");
  const int band = out.rows - 120;
  const auto midpoint = [&](int i) {
    const double x1 = s.keypoints1(s.matches[i][0], 0);
    const double y1 = s.keypoints1(s.matches[i][0], 1);
    const double x2 = s.keypoints2(s.matches[i][1], 0) + 100;
    const double y2 = s.keypoints2(s.matches[i][1], 1);
    return cv::Point(static_cast<int>(std::lround((x1 + x2) / 2)),
                     static_cast<int>(std::lround((y1 + y2) / 2)) + band);
  };
  expect_hue(strongest_near(out, midpoint(0)), {0, 255, 0}, "correct (green)");
  expect_hue(strongest_near(out, midpoint(1)), {0, 0, 255}, "wrong (red)");
  expect_hue(strongest_near(out, midpoint(2)), {0, 255, 255}, "unknown (yellow)");

  // A circle around the keypoint in the second image: coloured pixels near it, not at its centre.
  const cv::Point centre(130, 20 + band);
  int ring = 0;
  for (int dy = -6; dy <= 6; ++dy) {
    for (int dx = -6; dx <= 6; ++dx) {
      const cv::Vec3b px = out.at<cv::Vec3b>(centre.y + dy, centre.x + dx);
      ring += std::abs(dy) > 2 && std::abs(px[1] - px[2]) > 60;  // green, off the line's row
    }
  }
  EXPECT_GT(ring, 4);

  const cv::Mat unknown =
      fb::draw_matches(s.image1, s.image2, s.keypoints1, s.keypoints2, s.matches, {}, "");
  expect_hue(strongest_near(unknown, midpoint(0)), {0, 255, 255}, "no verdicts (yellow)");
}

TEST(DrawMatches, CaptionIsDrawnInTheBand) {
  const MatchScene s;
  const auto dark_in_band = [&](const std::string& caption) {
    const cv::Mat out =
        fb::draw_matches(s.image1, s.image2, s.keypoints1, s.keypoints2, {}, {}, caption);
    cv::Mat grey;
    cv::extractChannel(out(cv::Rect(0, 0, out.cols, out.rows - 120)), grey, 1);
    return cv::countNonZero(grey < 100);
  };
  EXPECT_EQ(dark_in_band(""), 0);
  EXPECT_GT(dark_in_band("SIFT: 3 matches, 1 correct"), 20);
}

TEST(DrawMatches, RejectsBadInput) {
  const MatchScene s;
  const auto draw = [&](const fb::MatchList& m, const std::vector<int>& correct) {
    return fb::draw_matches(s.image1, s.image2, s.keypoints1, s.keypoints2, m, correct, "");
  };
  EXPECT_THROW(draw({{0, 3}}, {}), fb::Error);  // image 2 has 3 keypoints
  EXPECT_THROW(draw({{3, 0}}, {}), fb::Error);
  EXPECT_THROW(draw(s.matches, {1, 0}), fb::Error);
  EXPECT_THROW(draw(s.matches, {1, 0, 2}), fb::Error);
  EXPECT_NO_THROW(draw(s.matches, {1, 0, -1}));
  EXPECT_THROW(fb::draw_matches(cv::Mat(), s.image2, s.keypoints1, s.keypoints2, {}, {}, ""),
               fb::Error);
  EXPECT_THROW(fb::draw_matches(s.image1, cv::Mat(), s.keypoints1, s.keypoints2, {}, {}, ""),
               fb::Error);
  EXPECT_THROW(
      fb::draw_matches(s.image1, s.image2, fb::RowMatrixXf(3, 1), s.keypoints2, {}, {}, ""),
      fb::Error);
  const cv::Mat floats(10, 10, CV_32FC1, cv::Scalar(0.5));
  EXPECT_THROW(fb::draw_matches(floats, s.image2, s.keypoints1, s.keypoints2, {}, {}, ""),
               fb::Error);
}
