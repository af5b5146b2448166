#include "featurebooster/eval/multiview.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <utility>

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/recipes.hpp"

namespace featurebooster {
namespace {

Eigen::Matrix<double, 3, 4> projection_matrix(const PinholeCamera& c) {
  Eigen::Matrix<double, 3, 4> rt;
  rt.leftCols<3>() = c.pose.rotation;
  rt.col(3) = -c.pose.rotation * c.pose.centre;
  return c.intrinsics * rt;
}

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

double line_distance(const Eigen::Vector3d& line, const Eigen::Vector2d& p) {
  const double n = std::hypot(line.x(), line.y());
  return n > 0 ? std::abs(line.dot(p.homogeneous())) / n : 0.0;
}

// Linear (DLT) triangulation of one point seen at a and b.
Eigen::Vector3d triangulate(const Eigen::Matrix<double, 3, 4>& pa, const Eigen::Vector2d& a,
                            const Eigen::Matrix<double, 3, 4>& pb, const Eigen::Vector2d& b) {
  Eigen::Matrix4d m;
  m.row(0) = a.x() * pa.row(2) - pa.row(0);
  m.row(1) = a.y() * pa.row(2) - pa.row(1);
  m.row(2) = b.x() * pb.row(2) - pb.row(0);
  m.row(3) = b.y() * pb.row(2) - pb.row(1);
  const Eigen::JacobiSVD<Eigen::Matrix4d> svd(m, Eigen::ComputeFullV);
  return svd.matrixV().col(3).hnormalized();
}

Eigen::Vector2d pixel_of(const RowMatrixXf& keypoints, Eigen::Index i) {
  return {keypoints(i, 0), keypoints(i, 1)};
}

// Where each keypoint's 3D point lands in the other view.
struct Mapped {
  enum class State { kUnknown, kConfirmed, kUnconfirmed, kHidden } state = State::kUnknown;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  bool known() const { return state != State::kUnknown; }
};

std::vector<Mapped> map_keypoints(const PinholeCamera& from, const RowMatrixXf& keypoints,
                                  const DepthLookup& from_depth, const PinholeCamera& to,
                                  const DepthLookup& to_depth, double tolerance) {
  std::vector<Mapped> out(static_cast<std::size_t>(keypoints.rows()));
  for (Eigen::Index i = 0; i < keypoints.rows(); ++i) {
    Mapped& m = out[static_cast<std::size_t>(i)];
    const Eigen::Vector2d p = pixel_of(keypoints, i);
    const std::optional<double> depth = from_depth(p.x(), p.y());
    if (!depth) continue;
    const Projection q = project(to, unproject(from, p, *depth));
    if (q.depth <= 0) {  // behind the other camera: no correspondence there
      m.state = Mapped::State::kHidden;
      m.pixel.setConstant(1e9);
      continue;
    }
    m.pixel = q.pixel;
    const std::optional<double> there = to_depth(q.pixel.x(), q.pixel.y());
    if (!there) {
      m.state = Mapped::State::kUnconfirmed;
    } else {
      m.state = std::abs(q.depth / *there - 1.0) <= tolerance ? Mapped::State::kConfirmed
                                                              : Mapped::State::kHidden;
    }
  }
  return out;
}

// The label from one side's mapping `m` of keypoint a, at distance e from keypoint b, with
// the other side's mapping `back` of b landing at distance e_back from a (if known).
int label_from(const Mapped& m, double e, const Mapped* back, double e_back,
               const LabelOptions& o) {
  if (e > o.negative_px) return 0;
  if (m.state == Mapped::State::kHidden || e >= o.positive_px) return -1;
  if (back != nullptr && back->known()) {
    return back->state != Mapped::State::kHidden && e_back < o.positive_px ? 1 : -1;
  }
  return m.state == Mapped::State::kConfirmed ? 1 : -1;
}

}  // namespace

PinholeCamera scaled_camera(const PinholeCamera& camera, double factor) {
  if (!(factor > 0.0)) throw Error("a camera's scale factor must be positive");
  Eigen::Matrix3d s;
  // x' + 0.5 = factor (x + 0.5): pixel edges scale, centres stay at integers.
  s << factor, 0, 0.5 * factor - 0.5, 0, factor, 0.5 * factor - 0.5, 0, 0, 1;
  PinholeCamera out = camera;
  out.intrinsics = s * camera.intrinsics;
  out.width = static_cast<int>(std::lround(camera.width * factor));
  out.height = static_cast<int>(std::lround(camera.height * factor));
  return out;
}

Eigen::Matrix3d fundamental_matrix(const PinholeCamera& first, const PinholeCamera& second) {
  const Eigen::Matrix3d r = second.pose.rotation * first.pose.rotation.transpose();
  const Eigen::Vector3d t = second.pose.rotation * (first.pose.centre - second.pose.centre);
  return second.intrinsics.transpose().inverse() * skew(t) * r * first.intrinsics.inverse();
}

Projection project(const PinholeCamera& camera, const Eigen::Vector3d& world) {
  const Eigen::Vector3d x = camera.pose.rotation * (world - camera.pose.centre);
  Projection p;
  p.depth = x.z();
  p.pixel = (camera.intrinsics * x).hnormalized();
  return p;
}

Eigen::Vector3d unproject(const PinholeCamera& camera, const Eigen::Vector2d& pixel, double depth) {
  const Eigen::Vector3d ray = camera.intrinsics.inverse() * pixel.homogeneous();
  return camera.pose.centre + camera.pose.rotation.transpose() * (ray / ray.z() * depth);
}

DepthSamples::DepthSamples(int width, int height, Lookup lookup) : lookup_(lookup) {
  if (width <= 0 || height <= 0 || !(lookup.radius_px > 0.0)) {
    throw Error("depth samples need a positive image size and radius");
  }
  columns_ = static_cast<int>(std::ceil(width / lookup.radius_px));
  rows_ = static_cast<int>(std::ceil(height / lookup.radius_px));
  cells_.resize(static_cast<std::size_t>(columns_) * static_cast<std::size_t>(rows_));
}

void DepthSamples::add(double x, double y, double depth) {
  const int cx = static_cast<int>(std::floor(x / lookup_.radius_px));
  const int cy = static_cast<int>(std::floor(y / lookup_.radius_px));
  if (cx < 0 || cy < 0 || cx >= columns_ || cy >= rows_ || !(depth > 0.0)) return;
  cells_[static_cast<std::size_t>(cy) * static_cast<std::size_t>(columns_) +
         static_cast<std::size_t>(cx)]
      .push_back({static_cast<float>(x), static_cast<float>(y), static_cast<float>(depth)});
  ++count_;
}

std::optional<double> DepthSamples::at(double x, double y) const {
  const double r = lookup_.radius_px;
  const int cx = static_cast<int>(std::floor(x / r));
  const int cy = static_cast<int>(std::floor(y / r));
  thread_local std::vector<double> near;  // reused: labelling looks up every keypoint
  near.clear();
  for (int yy = std::max(0, cy - 1); yy <= std::min(rows_ - 1, cy + 1); ++yy) {
    for (int xx = std::max(0, cx - 1); xx <= std::min(columns_ - 1, cx + 1); ++xx) {
      for (const Sample& s :
           cells_[static_cast<std::size_t>(yy) * static_cast<std::size_t>(columns_) +
                  static_cast<std::size_t>(xx)]) {
        if (std::hypot(s.x - x, s.y - y) <= r) near.push_back(s.depth);
      }
    }
  }
  if (static_cast<int>(near.size()) < lookup_.min_samples || near.empty()) return std::nullopt;
  std::sort(near.begin(), near.end());
  const double median = near[near.size() / 2];
  if ((near.back() - near.front()) > lookup_.max_spread * median) return std::nullopt;
  return median;
}

DepthMap::DepthMap(int width, int height, std::vector<float> depth, double max_step)
    : width_(width), height_(height), depth_(std::move(depth)), max_step_(max_step) {
  if (width <= 0 || height <= 0 ||
      depth_.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height)) {
    throw Error("a depth map needs width x height values");
  }
}

std::optional<double> DepthMap::at(double x, double y) const {
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  if (!(fx >= 0.0 && fy >= 0.0 && fx + 1 < width_ && fy + 1 < height_)) return std::nullopt;
  const auto i = static_cast<std::size_t>(fy) * static_cast<std::size_t>(width_) +
                 static_cast<std::size_t>(fx);
  const std::size_t w = static_cast<std::size_t>(width_);
  const double d00 = depth_[i];
  const double d01 = depth_[i + 1];
  const double d10 = depth_[i + w];
  const double d11 = depth_[i + w + 1];
  const double low = std::min({d00, d01, d10, d11});
  const double high = std::max({d00, d01, d10, d11});
  if (!(low > 0.0) || high - low > max_step_ * low) return std::nullopt;
  const double ax = x - fx;
  const double ay = y - fy;
  return (1 - ay) * ((1 - ax) * d00 + ax * d01) + ay * ((1 - ax) * d10 + ax * d11);
}

std::vector<DepthSamples> triangulate_depths(const std::vector<PinholeCamera>& cameras,
                                             const std::vector<RowMatrixXf>& keypoints,
                                             const std::vector<RowMatrixXf>& descriptors,
                                             const TriangulationOptions& o) {
  if (cameras.size() != keypoints.size() || cameras.size() != descriptors.size()) {
    throw Error("triangulate_depths: one camera, keypoint and descriptor set per view");
  }
  std::vector<DepthSamples> depths;
  depths.reserve(cameras.size());
  for (const auto& c : cameras) depths.emplace_back(c.width, c.height, o.lookup);
  MatchOptions mutual;
  mutual.max_ratio = o.max_ratio;
  mutual.cross_check = true;
  const double min_angle = o.min_triangulation_deg * 3.14159265358979323846 / 180.0;
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    for (std::size_t j = i + 1; j < cameras.size(); ++j) {
      const Eigen::Matrix3d f = fundamental_matrix(cameras[i], cameras[j]);
      const auto pi = projection_matrix(cameras[i]);
      const auto pj = projection_matrix(cameras[j]);
      for (const auto& [a, b] : match_float(descriptors[i], descriptors[j], mutual)) {
        const Eigen::Vector2d xa = pixel_of(keypoints[i], a);
        const Eigen::Vector2d xb = pixel_of(keypoints[j], b);
        if (line_distance(f * xa.homogeneous(), xb) > o.max_epipolar_px ||
            line_distance(f.transpose() * xb.homogeneous(), xa) > o.max_epipolar_px) {
          continue;
        }
        const Eigen::Vector3d x = triangulate(pi, xa, pj, xb);
        const Projection qa = project(cameras[i], x);
        const Projection qb = project(cameras[j], x);
        if (qa.depth <= 0 || qb.depth <= 0 || (qa.pixel - xa).norm() > o.max_epipolar_px ||
            (qb.pixel - xb).norm() > o.max_epipolar_px) {
          continue;
        }
        const Eigen::Vector3d ra = (x - cameras[i].pose.centre).normalized();
        const Eigen::Vector3d rb = (x - cameras[j].pose.centre).normalized();
        if (std::acos(std::clamp(ra.dot(rb), -1.0, 1.0)) < min_angle) continue;
        depths[i].add(xa.x(), xa.y(), qa.depth);
        depths[j].add(xb.x(), xb.y(), qb.depth);
      }
    }
  }
  return depths;
}

std::vector<DepthSamples> triangulate_colmap_sift(const std::vector<PinholeCamera>& cameras,
                                                  const std::vector<RowMatrixXf>& keypoints,
                                                  const std::vector<RowMatrixXu8>& descriptors,
                                                  const TriangulationOptions& options) {
  std::vector<RowMatrixXf> pixels, floats;
  for (const RowMatrixXf& k : keypoints) pixels.emplace_back(k.leftCols(2).array() - 0.5F);
  for (const RowMatrixXu8& d : descriptors) floats.push_back(sift_from_uint8(d));
  return triangulate_depths(cameras, pixels, floats, options);
}

Eigen::MatrixXi multiview_labels(const PinholeCamera& first_camera, const RowMatrixXf& first,
                                 const DepthSamples& first_depth,
                                 const PinholeCamera& second_camera, const RowMatrixXf& second,
                                 const DepthSamples& second_depth, const LabelOptions& o,
                                 std::vector<bool>* first_known) {
  return multiview_labels(
      first_camera, first, [&](double x, double y) { return first_depth.at(x, y); }, second_camera,
      second, [&](double x, double y) { return second_depth.at(x, y); }, o, first_known);
}

Eigen::MatrixXi multiview_labels(const PinholeCamera& first_camera, const RowMatrixXf& first,
                                 const DepthLookup& first_depth, const PinholeCamera& second_camera,
                                 const RowMatrixXf& second, const DepthLookup& second_depth,
                                 const LabelOptions& o, std::vector<bool>* first_known) {
  if (!(o.positive_px > 0.0) || o.negative_px < o.positive_px) {
    throw Error("labels need 0 < positive_px <= negative_px");
  }
  const std::vector<Mapped> forward = map_keypoints(first_camera, first, first_depth, second_camera,
                                                    second_depth, o.occlusion_tolerance);
  const std::vector<Mapped> backward = map_keypoints(
      second_camera, second, second_depth, first_camera, first_depth, o.occlusion_tolerance);
  const Eigen::Matrix3d f = fundamental_matrix(first_camera, second_camera);
  Eigen::MatrixXi labels(first.rows(), second.rows());
  for (Eigen::Index i = 0; i < first.rows(); ++i) {
    const Mapped& fi = forward[static_cast<std::size_t>(i)];
    const Eigen::Vector2d a = pixel_of(first, i);
    const Eigen::Vector3d line = f * a.homogeneous();
    for (Eigen::Index j = 0; j < second.rows(); ++j) {
      const Mapped& bj = backward[static_cast<std::size_t>(j)];
      const Eigen::Vector2d b = pixel_of(second, j);
      int& l = labels(i, j);
      if (fi.known()) {
        l = label_from(fi, (fi.pixel - b).norm(), &bj, (bj.pixel - a).norm(), o);
      } else if (bj.known()) {
        l = label_from(bj, (bj.pixel - a).norm(), nullptr, 0.0, o);
      } else {
        l = line_distance(line, b) > o.negative_px ? 0 : -1;
      }
    }
  }
  if (first_known != nullptr) {
    first_known->clear();
    for (const Mapped& m : forward) first_known->push_back(m.known());
  }
  return labels;
}

std::size_t num_rows_with_positive(const Eigen::MatrixXi& labels) {
  return static_cast<std::size_t>((labels.array() == 1).rowwise().any().count());
}

JudgedMatches judge_matches(const MatchList& matches, const std::vector<bool>& first_known,
                            const std::function<int(std::uint32_t, std::uint32_t)>& label) {
  JudgedMatches j;
  j.matches = matches.size();
  for (const auto& [a, b] : matches) {
    if (a >= first_known.size()) throw Error("judge_matches: a match beyond the keypoints");
    if (!first_known[a]) continue;
    ++j.judged;
    if (label(a, b) == 1) ++j.correct;
  }
  return j;
}

}  // namespace featurebooster
