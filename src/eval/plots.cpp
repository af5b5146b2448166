#include "featurebooster/eval/plots.hpp"

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "featurebooster/core/error.hpp"
#include "file_io.hpp"

namespace featurebooster {
namespace {

// --- The MMA figure -------------------------------------------------------------------------

// matplotlib's "tab10" (BGR): designed to stay distinguishable, and familiar from the paper.
const std::array<cv::Scalar, 10> kPalette = {cv::Scalar(180, 119, 31),  cv::Scalar(14, 127, 255),
                                             cv::Scalar(44, 160, 44),   cv::Scalar(40, 39, 214),
                                             cv::Scalar(189, 103, 148), cv::Scalar(75, 86, 140),
                                             cv::Scalar(194, 119, 227), cv::Scalar(127, 127, 127),
                                             cv::Scalar(34, 189, 188),  cv::Scalar(207, 190, 23)};

const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kGrid(225, 225, 225);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// Panel geometry (pixels): the plot area is [left, right] x [top, bottom] inside each panel.
constexpr int kPanelWidth = 500;
constexpr int kPanels = 3;
constexpr int kPlotLeft = 66;
constexpr int kPlotRight = kPanelWidth - 16;
constexpr int kPlotTop = 48;
constexpr int kPlotBottom = 408;
constexpr int kInnerPad = 12;  // keeps the end markers off the axes
constexpr int kLegendTop = 478;
constexpr int kLegendRow = 30;
constexpr int kLegendBottomPad = 12;
constexpr int kLegendSwatch = 34;

// Sub-pixel drawing: OpenCV takes fixed-point coordinates with this many fractional bits.
constexpr int kShift = 4;
constexpr double kShiftScale = 1 << kShift;

cv::Point fixed_point(double x, double y) {
  // Clamped so that absurd coordinates cannot overflow the fixed-point int.
  const double limit = 1e6;
  return {static_cast<int>(std::lround(std::clamp(x, -limit, limit) * kShiftScale)),
          static_cast<int>(std::lround(std::clamp(y, -limit, limit) * kShiftScale))};
}

cv::Size text_size(const std::string& text, double scale, int thickness, int* baseline) {
  int base = 0;
  const cv::Size size = cv::getTextSize(text, kFont, scale, thickness, &base);
  if (baseline != nullptr) *baseline = base;
  return size;
}

// `y` is the text's baseline.
void text_centred(cv::Mat& image, const std::string& text, int centre_x, int y, double scale,
                  int thickness) {
  const cv::Size size = text_size(text, scale, thickness, nullptr);
  cv::putText(image, text, {centre_x - size.width / 2, y}, kFont, scale, kBlack, thickness,
              cv::LINE_AA);
}

// putText cannot rotate, so the y label is drawn upright on a patch and the patch is turned.
void text_vertical(cv::Mat& image, const std::string& text, int centre_x, int centre_y,
                   double scale, int thickness) {
  int baseline = 0;
  const cv::Size size = text_size(text, scale, thickness, &baseline);
  cv::Mat patch(size.height + baseline + 4, size.width + 4, CV_8UC3, kWhite);
  cv::putText(patch, text, {2, size.height + 2}, kFont, scale, kBlack, thickness, cv::LINE_AA);
  cv::Mat turned;
  cv::rotate(patch, turned, cv::ROTATE_90_COUNTERCLOCKWISE);
  const cv::Rect where(centre_x - turned.cols / 2, centre_y - turned.rows / 2, turned.cols,
                       turned.rows);
  const cv::Rect clipped = where & cv::Rect(0, 0, image.cols, image.rows);
  turned(cv::Rect(clipped.x - where.x, clipped.y - where.y, clipped.width, clipped.height))
      .copyTo(image(clipped));
}

std::string format_number(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%g", value);
  return buffer;
}

void check_thresholds(const std::vector<double>& thresholds) {
  if (thresholds.empty()) throw Error("plot_mma_curves: no thresholds given");
  for (std::size_t i = 0; i < thresholds.size(); ++i) {
    if (!std::isfinite(thresholds[i])) {
      throw Error("plot_mma_curves: threshold " + std::to_string(i) + " is not finite");
    }
    if (i > 0 && !(thresholds[i] > thresholds[i - 1])) {
      throw Error("plot_mma_curves: thresholds must be strictly increasing (entry " +
                  std::to_string(i) + " is " + format_number(thresholds[i]) + " after " +
                  format_number(thresholds[i - 1]) + ")");
    }
  }
}

void check_curve(const std::vector<double>& curve, std::size_t expected, const std::string& method,
                 const char* category) {
  if (curve.empty()) return;
  const std::string what = "plot_mma_curves: method '" + method + "', " + category + ": ";
  if (curve.size() != expected) {
    throw Error(what + std::to_string(curve.size()) + " values for " + std::to_string(expected) +
                " thresholds");
  }
  // A small tolerance for accumulated rounding in a fraction computed elsewhere.
  const double tolerance = 1e-9;
  for (std::size_t i = 0; i < curve.size(); ++i) {
    if (!std::isfinite(curve[i]) || curve[i] < -tolerance || curve[i] > 1.0 + tolerance) {
      throw Error(what + "value " + std::to_string(i) + " (" + format_number(curve[i]) +
                  ") is not an accuracy in [0, 1]");
    }
  }
}

struct PanelAxes {
  int origin_x = 0;  // the panel's left edge in the figure
  double t_first = 0.0;
  double t_last = 0.0;

  double x(double threshold) const {
    const double left = origin_x + kPlotLeft + kInnerPad;
    const double right = origin_x + kPlotRight - kInnerPad;
    if (t_last <= t_first) return (left + right) / 2.0;  // a single threshold
    return left + (threshold - t_first) / (t_last - t_first) * (right - left);
  }
  static double y(double mma) {
    return kPlotBottom - std::clamp(mma, 0.0, 1.0) * (kPlotBottom - kPlotTop);
  }
};

void draw_panel_frame(cv::Mat& figure, const PanelAxes& axes, const std::string& title,
                      const std::vector<double>& thresholds) {
  const int left = axes.origin_x + kPlotLeft;
  const int right = axes.origin_x + kPlotRight;
  text_centred(figure, title, (left + right) / 2, kPlotTop - 16, 0.75, 2);

  const double tick_scale = 0.48;
  for (int i = 0; i <= 5; ++i) {
    const int y = static_cast<int>(std::lround(PanelAxes::y(i / 5.0)));
    cv::line(figure, {left, y}, {right, y}, kGrid, 1);
    cv::line(figure, {left - 5, y}, {left, y}, kBlack, 1);
    const std::string label = format_number(i / 5.0);
    const cv::Size size = text_size(label, tick_scale, 1, nullptr);
    cv::putText(figure, label, {left - 9 - size.width, y + size.height / 2}, kFont, tick_scale,
                kBlack, 1, cv::LINE_AA);
  }

  // Every threshold gets a tick; labels (and their grid lines) are thinned so none overlap.
  int last_label_right = std::numeric_limits<int>::min();
  for (const double t : thresholds) {
    const int x = static_cast<int>(std::lround(axes.x(t)));
    cv::line(figure, {x, kPlotBottom}, {x, kPlotBottom + 5}, kBlack, 1);
    const std::string label = format_number(t);
    const cv::Size size = text_size(label, tick_scale, 1, nullptr);
    const int label_left = x - size.width / 2;
    if (label_left < last_label_right + 8) continue;
    last_label_right = label_left + size.width;
    cv::line(figure, {x, kPlotTop}, {x, kPlotBottom}, kGrid, 1);
    cv::putText(figure, label, {label_left, kPlotBottom + 10 + size.height}, kFont, tick_scale,
                kBlack, 1, cv::LINE_AA);
  }

  cv::rectangle(figure, {left, kPlotTop}, {right, kPlotBottom}, kBlack, 1);
  text_centred(figure, "threshold [px]", (left + right) / 2, kPlotBottom + 54, 0.6, 1);
  text_vertical(figure, "MMA", axes.origin_x + 16, (kPlotTop + kPlotBottom) / 2, 0.6, 1);
}

void draw_curve(cv::Mat& figure, const PanelAxes& axes, const std::vector<double>& thresholds,
                const std::vector<double>& curve, const cv::Scalar& colour) {
  if (curve.empty()) return;
  std::vector<cv::Point> points;
  points.reserve(curve.size());
  for (std::size_t i = 0; i < curve.size(); ++i) {
    points.push_back(fixed_point(axes.x(thresholds[i]), PanelAxes::y(curve[i])));
  }
  for (std::size_t i = 1; i < points.size(); ++i) {
    cv::line(figure, points[i - 1], points[i], colour, 2, cv::LINE_AA, kShift);
  }
  for (const cv::Point& p : points) {
    cv::circle(figure, p, static_cast<int>(4 * kShiftScale), colour, cv::FILLED, cv::LINE_AA,
               kShift);
  }
}

// Legend items laid out left to right, wrapping; each row centred. Returns the rows' items.
struct LegendItem {
  std::size_t method = 0;
  int width = 0;
};

std::vector<std::vector<LegendItem>> layout_legend(const std::vector<MmaCurves>& methods,
                                                   int available_width, double scale) {
  std::vector<std::vector<LegendItem>> rows;
  int row_width = 0;
  for (std::size_t i = 0; i < methods.size(); ++i) {
    const int width =
        kLegendSwatch + 8 + text_size(methods[i].method, scale, 1, nullptr).width + 28;
    if (rows.empty() || (row_width + width > available_width && !rows.back().empty())) {
      rows.emplace_back();
      row_width = 0;
    }
    rows.back().push_back({i, width});
    row_width += width;
  }
  return rows;
}

// --- PNG ----------------------------------------------------------------------------------

void append_u32(std::string& out, std::uint32_t value) {
  for (int shift = 24; shift >= 0; shift -= 8) {
    out.push_back(static_cast<char>((value >> shift) & 0xFFU));
  }
}

void append_chunk(std::string& png, const char* type, const std::string& data) {
  append_u32(png, static_cast<std::uint32_t>(data.size()));
  const std::string body = std::string(type, 4) + data;
  png += body;
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(body.data()),
                          static_cast<uInt>(body.size()));
  append_u32(png, static_cast<std::uint32_t>(crc));
}

// OpenCV's imgcodecs is not a library dependency; zlib already is, and PNG needs nothing more.
std::string encode_png(const cv::Mat& image) {
  const int channels = image.channels();
  std::uint8_t colour_type = 0;
  switch (channels) {
    case 1:
      colour_type = 0;  // grey
      break;
    case 3:
      colour_type = 2;  // RGB
      break;
    case 4:
      colour_type = 6;  // RGBA
      break;
    default:
      throw Error("write_png: unsupported channel count " + std::to_string(channels));
  }
  const std::size_t row_bytes = static_cast<std::size_t>(image.cols) * channels;
  std::string raw;
  raw.reserve((row_bytes + 1) * static_cast<std::size_t>(image.rows));
  for (int r = 0; r < image.rows; ++r) {
    raw.push_back('\0');  // filter type "None"
    const std::uint8_t* row = image.ptr<std::uint8_t>(r);
    for (int c = 0; c < image.cols; ++c) {
      const std::uint8_t* px = row + static_cast<std::size_t>(c) * channels;
      if (channels == 1) {
        raw.push_back(static_cast<char>(px[0]));
      } else {  // OpenCV keeps BGR(A); PNG stores RGB(A)
        raw.push_back(static_cast<char>(px[2]));
        raw.push_back(static_cast<char>(px[1]));
        raw.push_back(static_cast<char>(px[0]));
        if (channels == 4) raw.push_back(static_cast<char>(px[3]));
      }
    }
  }
  if (raw.size() > std::numeric_limits<uInt>::max()) {
    throw Error("write_png: image too large for a single compressed stream");
  }
  uLongf compressed_size = compressBound(static_cast<uLong>(raw.size()));
  std::string compressed(compressed_size, '\0');
  if (compress2(reinterpret_cast<Bytef*>(compressed.data()), &compressed_size,
                reinterpret_cast<const Bytef*>(raw.data()), static_cast<uLong>(raw.size()),
                Z_DEFAULT_COMPRESSION) != Z_OK) {
    throw Error("write_png: zlib compression failed");
  }
  compressed.resize(compressed_size);

  std::string png("\x89PNG\r\n\x1a\n", 8);
  std::string header;
  append_u32(header, static_cast<std::uint32_t>(image.cols));
  append_u32(header, static_cast<std::uint32_t>(image.rows));
  header.push_back(8);  // bits per channel
  header.push_back(static_cast<char>(colour_type));
  header.append(3, '\0');  // deflate, adaptive filtering, no interlace
  append_chunk(png, "IHDR", header);
  append_chunk(png, "IDAT", compressed);
  append_chunk(png, "IEND", "");
  return png;
}

// --- Match drawings -----------------------------------------------------------------------

cv::Mat to_bgr(const cv::Mat& image, const char* name) {
  if (image.empty()) throw Error(std::string("draw_matches: ") + name + " is empty");
  if (image.depth() != CV_8U) {
    throw Error(std::string("draw_matches: ") + name + " must be 8-bit (grey or colour)");
  }
  cv::Mat bgr;
  switch (image.channels()) {
    case 1:
      cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
      break;
    case 3:
      bgr = image;
      break;
    case 4:
      cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR);
      break;
    default:
      throw Error(std::string("draw_matches: ") + name + " has " +
                  std::to_string(image.channels()) + " channels (expected 1, 3 or 4)");
  }
  return bgr;
}

void check_keypoints(const RowMatrixXf& keypoints, const char* name) {
  if (keypoints.rows() > 0 && keypoints.cols() < 2) {
    throw Error(std::string("draw_matches: ") + name +
                " must have at least 2 columns (x, y), got " + std::to_string(keypoints.cols()));
  }
}

cv::Point2d keypoint_xy(const RowMatrixXf& keypoints, std::uint32_t index, std::size_t match,
                        const char* name) {
  const double x = keypoints(index, 0);
  const double y = keypoints(index, 1);
  if (!std::isfinite(x) || !std::isfinite(y)) {
    throw Error("draw_matches: match " + std::to_string(match) + " uses keypoint " +
                std::to_string(index) + " of " + name + ", which is not finite");
  }
  return {x, y};
}

}  // namespace

cv::Mat plot_mma_curves(const std::vector<double>& thresholds,
                        const std::vector<MmaCurves>& methods) {
  check_thresholds(thresholds);
  for (const MmaCurves& m : methods) {
    check_curve(m.all, thresholds.size(), m.method, "all");
    check_curve(m.illumination, thresholds.size(), m.method, "illumination");
    check_curve(m.viewpoint, thresholds.size(), m.method, "viewpoint");
  }

  const int width = kPanelWidth * kPanels;
  const double legend_scale = 0.55;
  const auto legend = layout_legend(methods, width - 40, legend_scale);
  const int legend_rows = std::max<int>(1, static_cast<int>(legend.size()));
  const int height = kLegendTop + legend_rows * kLegendRow + kLegendBottomPad;
  cv::Mat figure(height, width, CV_8UC3, kWhite);

  const std::array<const char*, kPanels> titles = {"Overall", "Illumination", "Viewpoint"};
  const std::array<std::vector<double> MmaCurves::*, kPanels> categories = {
      &MmaCurves::all, &MmaCurves::illumination, &MmaCurves::viewpoint};
  for (int p = 0; p < kPanels; ++p) {
    const PanelAxes axes{p * kPanelWidth, thresholds.front(), thresholds.back()};
    draw_panel_frame(figure, axes, titles[p], thresholds);
    for (std::size_t i = 0; i < methods.size(); ++i) {
      draw_curve(figure, axes, thresholds, methods[i].*categories[p],
                 kPalette[i % kPalette.size()]);
    }
  }

  for (std::size_t r = 0; r < legend.size(); ++r) {
    int row_width = 0;
    for (const LegendItem& item : legend[r]) row_width += item.width;
    int x = (width - row_width) / 2;
    const int centre_y = kLegendTop + static_cast<int>(r) * kLegendRow + kLegendRow / 2;
    for (const LegendItem& item : legend[r]) {
      const cv::Scalar& colour = kPalette[item.method % kPalette.size()];
      cv::line(figure, {x, centre_y}, {x + kLegendSwatch, centre_y}, colour, 2, cv::LINE_AA);
      cv::circle(figure, {x + kLegendSwatch / 2, centre_y}, 4, colour, cv::FILLED, cv::LINE_AA);
      const cv::Size size = text_size(methods[item.method].method, legend_scale, 1, nullptr);
      cv::putText(figure, methods[item.method].method,
                  {x + kLegendSwatch + 8, centre_y + size.height / 2}, kFont, legend_scale, kBlack,
                  1, cv::LINE_AA);
      x += item.width;
    }
  }
  return figure;
}

void write_png(const std::string& path, const cv::Mat& image) {
  if (image.empty()) throw Error("write_png: the image for '" + path + "' is empty");
  if (image.dims != 2 || image.depth() != CV_8U) {
    throw Error("write_png: the image for '" + path + "' must be a 2-D 8-bit image");
  }
  const std::string png = encode_png(image);
  try {
    detail::write_file_atomically(path, png);
  } catch (const Error& e) {
    throw Error("write_png: cannot write '" + path + "': " + e.what());
  }
}

cv::Mat draw_matches(const cv::Mat& image1, const cv::Mat& image2, const RowMatrixXf& keypoints1,
                     const RowMatrixXf& keypoints2, const MatchList& matches,
                     const std::vector<int>& correct, const std::string& caption) {
  const cv::Mat left = to_bgr(image1, "image1");
  const cv::Mat right = to_bgr(image2, "image2");
  check_keypoints(keypoints1, "keypoints1");
  check_keypoints(keypoints2, "keypoints2");
  if (!correct.empty() && correct.size() != matches.size()) {
    throw Error("draw_matches: 'correct' has " + std::to_string(correct.size()) + " entries for " +
                std::to_string(matches.size()) + " matches (expected one per match, or none)");
  }
  for (std::size_t i = 0; i < correct.size(); ++i) {
    if (correct[i] < -1 || correct[i] > 1) {
      throw Error("draw_matches: correct[" + std::to_string(i) + "] is " +
                  std::to_string(correct[i]) + " (expected 1, 0 or -1)");
    }
  }
  for (std::size_t i = 0; i < matches.size(); ++i) {
    const auto check = [&](std::uint32_t index, Eigen::Index count, const char* name) {
      if (index >= count) {
        throw Error("draw_matches: match " + std::to_string(i) + " refers to keypoint " +
                    std::to_string(index) + " of " + name + ", which has " + std::to_string(count) +
                    " keypoints");
      }
    };
    check(matches[i][0], keypoints1.rows(), "image1");
    check(matches[i][1], keypoints2.rows(), "image2");
  }

  // The caption font shrinks (down to a floor) so a long caption still fits a narrow pair.
  const int band = 32;
  const int width = left.cols + right.cols;
  double caption_scale = 0.6;
  const int caption_width = text_size(caption, caption_scale, 1, nullptr).width;
  if (caption_width > width - 16 && caption_width > 0) {
    caption_scale = std::max(0.3, caption_scale * (width - 16) / caption_width);
  }

  cv::Mat canvas(band + std::max(left.rows, right.rows), width, CV_8UC3, kBlack);
  canvas(cv::Rect(0, 0, width, band)).setTo(kWhite);
  left.copyTo(canvas(cv::Rect(0, band, left.cols, left.rows)));
  right.copyTo(canvas(cv::Rect(left.cols, band, right.cols, right.rows)));
  const cv::Size size = text_size(caption, caption_scale, 1, nullptr);
  cv::putText(canvas, caption, {8, (band + size.height) / 2}, kFont, caption_scale, kBlack, 1,
              cv::LINE_AA);

  const cv::Scalar green(0, 255, 0);
  const cv::Scalar red(0, 0, 255);
  const cv::Scalar yellow(0, 255, 255);
  for (std::size_t i = 0; i < matches.size(); ++i) {
    const int verdict = correct.empty() ? -1 : correct[i];
    const cv::Scalar& colour = verdict == 1 ? green : (verdict == 0 ? red : yellow);
    const cv::Point2d a = keypoint_xy(keypoints1, matches[i][0], i, "image1");
    const cv::Point2d b = keypoint_xy(keypoints2, matches[i][1], i, "image2");
    const cv::Point pa = fixed_point(a.x, a.y + band);
    const cv::Point pb = fixed_point(b.x + left.cols, b.y + band);
    cv::line(canvas, pa, pb, colour, 1, cv::LINE_AA, kShift);
    cv::circle(canvas, pa, static_cast<int>(4 * kShiftScale), colour, 1, cv::LINE_AA, kShift);
    cv::circle(canvas, pb, static_cast<int>(4 * kShiftScale), colour, 1, cv::LINE_AA, kShift);
  }
  return canvas;
}

}  // namespace featurebooster
