// Real correspondences from known cameras: projection conventions, triangulated depth,
// labels with parallax and occlusion, on synthetic scenes whose every answer is known.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>

#include "featurebooster/core/error.hpp"
#include "featurebooster/eval/multiview.hpp"

namespace fb = featurebooster;

namespace {

fb::PinholeCamera camera_at(const Eigen::Vector3d& centre, double yaw_deg) {
  fb::PinholeCamera c;
  c.intrinsics << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
  c.pose.rotation =
      Eigen::AngleAxisd(yaw_deg * 3.14159265358979323846 / 180.0, Eigen::Vector3d::UnitY())
          .toRotationMatrix();
  c.pose.centre = centre;
  c.width = 640;
  c.height = 480;
  return c;
}

// Points on two planes, on jittered grids about 20 px apart in the images: a wall at z = 10
// and a nearer panel at z = 6 (x in [-1, 0]) that hides part of the wall from the second camera.
std::vector<Eigen::Vector3d> scene_points(std::mt19937& rng) {
  std::uniform_real_distribution<double> jitter(-0.04, 0.04);
  std::vector<Eigen::Vector3d> points;
  for (double x = -5.0; x <= 5.0; x += 0.4) {
    for (double y = -3.5; y <= 3.5; y += 0.4)
      points.emplace_back(x + jitter(rng), y + jitter(rng), 10.0);
  }
  for (double x = -1.0; x <= 0.0; x += 0.25) {
    for (double y = -1.5; y <= 1.5; y += 0.25)
      points.emplace_back(x + jitter(rng) / 2, y + jitter(rng) / 2, 6.0);
  }
  return points;
}

struct View {
  fb::RowMatrixXf keypoints, descriptors;
  std::vector<int> point;  // the scene point of each keypoint
};

// The visible points (nearest along each pixel's ray, 2 px apart) as keypoints, with the point's
// own random descriptor plus noise.
View observe(const fb::PinholeCamera& c, const std::vector<Eigen::Vector3d>& points,
             const fb::RowMatrixXf& point_descriptors, std::mt19937& rng) {
  std::normal_distribution<float> noise(0.0F, 0.02F);
  std::vector<std::pair<double, int>> by_depth;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const fb::Projection p = fb::project(c, points[i]);
    if (p.depth > 0 && p.pixel.x() >= 0 && p.pixel.y() >= 0 && p.pixel.x() < c.width &&
        p.pixel.y() < c.height) {
      by_depth.emplace_back(p.depth, static_cast<int>(i));
    }
  }
  std::sort(by_depth.begin(), by_depth.end());
  std::vector<Eigen::Vector2d> taken;
  View v;
  for (const auto& [depth, i] : by_depth) {
    const Eigen::Vector2d px = fb::project(c, points[static_cast<std::size_t>(i)]).pixel;
    bool hidden = false;
    for (const auto& t : taken) hidden = hidden || (t - px).norm() < 12.0;
    // A nearer point within 12 px stands in front of it: the panel hides the wall behind it.
    if (hidden) continue;
    taken.push_back(px);
    v.point.push_back(i);
  }
  v.keypoints.resize(static_cast<Eigen::Index>(v.point.size()), 2);
  v.descriptors.resize(static_cast<Eigen::Index>(v.point.size()), point_descriptors.cols());
  for (std::size_t k = 0; k < v.point.size(); ++k) {
    const auto r = static_cast<Eigen::Index>(k);
    v.keypoints.row(r) = taken[k].cast<float>().transpose();
    for (Eigen::Index d = 0; d < point_descriptors.cols(); ++d)
      v.descriptors(r, d) = point_descriptors(v.point[k], d) + noise(rng);
  }
  return v;
}

struct Scene {
  fb::PinholeCamera first = camera_at({0, 0, 0}, 0.0), second = camera_at({1.5, 0, 0}, -6.0);
  std::vector<Eigen::Vector3d> points;
  View a, b;
};

Scene make_scene() {
  std::mt19937 rng(3);
  Scene s;
  s.points = scene_points(rng);
  fb::RowMatrixXf d = fb::RowMatrixXf::Random(static_cast<Eigen::Index>(s.points.size()), 32);
  s.a = observe(s.first, s.points, d, rng);
  s.b = observe(s.second, s.points, d, rng);
  return s;
}

}  // namespace

TEST(Multiview, ScaledCameraKeepsPixelCentresAtIntegers) {
  const fb::PinholeCamera c = camera_at({0.2, -0.1, 0.3}, 10.0);
  const fb::PinholeCamera half = fb::scaled_camera(c, 0.5);
  EXPECT_EQ(half.width, 320);
  EXPECT_EQ(half.height, 240);
  const Eigen::Vector3d x(0.7, -0.4, 9.0);
  const Eigen::Vector2d full = fb::project(c, x).pixel;
  const Eigen::Vector2d expected = ((full.array() + 0.5) * 0.5 - 0.5).matrix();
  EXPECT_TRUE(fb::project(half, x).pixel.isApprox(expected, 1e-12));
  EXPECT_THROW(fb::scaled_camera(c, 0.0), fb::Error);
}

TEST(Multiview, UnprojectInvertsProjectAndFundamentalMatrixHoldsForProjections) {
  const fb::PinholeCamera a = camera_at({0, 0, 0}, 0.0), b = camera_at({1.5, 0.2, -0.3}, -8.0);
  const Eigen::Matrix3d f = fb::fundamental_matrix(a, b);
  for (const Eigen::Vector3d& x : {Eigen::Vector3d(0.3, 0.1, 7.0), Eigen::Vector3d(-2, 1, 12)}) {
    const fb::Projection pa = fb::project(a, x), pb = fb::project(b, x);
    EXPECT_TRUE(fb::unproject(a, pa.pixel, pa.depth).isApprox(x, 1e-9));
    EXPECT_NEAR(pb.pixel.homogeneous().dot(f * pa.pixel.homogeneous()), 0.0, 1e-9);
  }
}

TEST(Multiview, DepthSamplesNeedAgreeingNeighbours) {
  fb::DepthSamples d(100, 100, {10.0, 3, 0.08});
  d.add(50, 50, 4.0);
  d.add(52, 50, 4.1);
  EXPECT_FALSE(d.at(50, 50));  // two samples: too few
  d.add(50, 53, 3.9);
  ASSERT_TRUE(d.at(51, 51));
  EXPECT_DOUBLE_EQ(*d.at(51, 51), 4.0);
  EXPECT_FALSE(d.at(80, 80));  // nothing near
  d.add(48, 49, 8.0);          // an edge: near and far samples disagree
  EXPECT_FALSE(d.at(50, 50));
  d.add(-5, 50, 1.0);  // outside the image: ignored
  EXPECT_EQ(d.size(), 4U);
}

TEST(Multiview, TriangulatedDepthsAreTheScenesDepths) {
  const Scene s = make_scene();
  const auto depths = fb::triangulate_depths({s.first, s.second}, {s.a.keypoints, s.b.keypoints},
                                             {s.a.descriptors, s.b.descriptors}, {});
  ASSERT_GT(depths[0].size(), 200U);
  // Densified depth is borrowed from neighbours: a wall keypoint beside the panel that the
  // second camera cannot see has only panel samples near it. Such keypoints are few, and the
  // labels' back-projection check keeps them from becoming positives (next test).
  int known = 0, right = 0;
  for (Eigen::Index k = 0; k < s.a.keypoints.rows(); ++k) {
    const auto d = depths[0].at(s.a.keypoints(k, 0), s.a.keypoints(k, 1));
    if (!d) continue;
    ++known;
    const double truth =
        fb::project(s.first, s.points[static_cast<std::size_t>(s.a.point[k])]).depth;
    if (std::abs(*d - truth) < 0.02 * truth) ++right;
  }
  EXPECT_GT(known, s.a.keypoints.rows() / 2);
  EXPECT_GE(right, known * 95 / 100);
}

TEST(Multiview, LabelsFollowTheSceneWithParallaxAndOcclusion) {
  const Scene s = make_scene();
  const auto depths = fb::triangulate_depths({s.first, s.second}, {s.a.keypoints, s.b.keypoints},
                                             {s.a.descriptors, s.b.descriptors}, {});
  std::vector<bool> known;
  const Eigen::MatrixXi l = fb::multiview_labels(s.first, s.a.keypoints, depths[0], s.second,
                                                 s.b.keypoints, depths[1], {}, &known);
  ASSERT_EQ(l.rows(), s.a.keypoints.rows());
  ASSERT_EQ(l.cols(), s.b.keypoints.rows());
  int true_positives = 0, wrong_positives = 0, wrong_negatives = 0;
  for (Eigen::Index i = 0; i < l.rows(); ++i) {
    for (Eigen::Index j = 0; j < l.cols(); ++j) {
      const bool same = s.a.point[i] == s.b.point[j];
      if (l(i, j) == 1) (same ? true_positives : wrong_positives)++;
      if (l(i, j) == 0 && same) ++wrong_negatives;
    }
  }
  EXPECT_GT(true_positives, 200);
  EXPECT_EQ(wrong_positives, 0);
  EXPECT_EQ(wrong_negatives, 0);
  // A wall point the panel hides from the second camera is never a positive, even where a
  // panel keypoint lies within 3 px of its reprojection.
  int hidden_rows = 0;
  for (Eigen::Index i = 0; i < l.rows(); ++i) {
    const auto& x = s.points[static_cast<std::size_t>(s.a.point[i])];
    const bool seen_by_second =
        std::find(s.b.point.begin(), s.b.point.end(), s.a.point[i]) != s.b.point.end();
    if (x.z() == 10.0 && !seen_by_second && known[static_cast<std::size_t>(i)]) {
      ++hidden_rows;
      EXPECT_FALSE((l.row(i).array() == 1).any()) << "row " << i;
    }
  }
  EXPECT_GT(hidden_rows, 0);
}

TEST(Multiview, WithoutDepthOnlyFarFromTheEpipolarLineIsNegative) {
  const Scene s = make_scene();
  const fb::DepthSamples none_a(640, 480, {}), none_b(640, 480, {});
  std::vector<bool> known;
  const Eigen::MatrixXi l = fb::multiview_labels(s.first, s.a.keypoints, none_a, s.second,
                                                 s.b.keypoints, none_b, {}, &known);
  EXPECT_EQ(std::count(known.begin(), known.end(), true), 0);
  EXPECT_FALSE((l.array() == 1).any());
  const Eigen::Matrix3d f = fb::fundamental_matrix(s.first, s.second);
  for (Eigen::Index i = 0; i < l.rows(); i += 37) {
    const Eigen::Vector3d line =
        f * Eigen::Vector2d(s.a.keypoints(i, 0), s.a.keypoints(i, 1)).homogeneous();
    for (Eigen::Index j = 0; j < l.cols(); ++j) {
      const double e =
          std::abs(
              line.dot(Eigen::Vector2d(s.b.keypoints(j, 0), s.b.keypoints(j, 1)).homogeneous())) /
          line.head<2>().norm();
      EXPECT_EQ(l(i, j), e > 15.0 ? 0 : -1);
    }
  }
}

TEST(Multiview, StrechaCameraFilesReadWithIntrinsicsAndRefuseDistortion) {
  const auto dir = std::filesystem::temp_directory_path() / "fb_test_multiview_camera";
  std::filesystem::create_directories(dir);
  const auto write = [&](const std::string& name, const std::string& distortion) {
    std::ofstream((dir / name).string())
        << "2759.48 0 1520.69\n0 2764.16 1006.81\n0 0 1\n"
        << distortion << "\n1 0 0\n0 0 -1\n0 1 0\n15.4 12.7 10.1\n3072 2048\n";
    return (dir / name).string();
  };
  const fb::PinholeCamera c = fb::read_strecha_camera(write("0000.jpg.camera", "0 0 0"));
  EXPECT_EQ(c.pose.name, "0000.jpg");
  EXPECT_DOUBLE_EQ(c.intrinsics(0, 2), 1520.69);
  EXPECT_EQ(c.width, 3072);
  EXPECT_TRUE(c.pose.centre.isApprox(Eigen::Vector3d(15.4, 12.7, 10.1)));
  // R in the file is camera to world; the pose holds world to camera.
  EXPECT_DOUBLE_EQ(c.pose.rotation(1, 2), 1.0);
  EXPECT_THROW(fb::read_strecha_camera(write("bad.jpg.camera", "0.1 0 0")), fb::Error);
  std::filesystem::remove_all(dir);
}

// A dense depth map interpolates within a surface and knows nothing across an edge, outside
// the image or where there is no surface.
TEST(DepthMap, InterpolatesWithinSurfacesOnly) {
  // 4 x 3 pixels: depth 2 + x / 10 on the left three columns, a nearer surface (1.0) in the last.
  std::vector<float> d = {2.0F, 2.1F, 2.2F, 1.0F, 2.0F, 2.1F, 2.2F, 1.0F, 2.0F, 2.1F, 0.0F, 1.0F};
  const fb::DepthMap map(4, 3, d, 0.1);
  ASSERT_TRUE(map.at(0.5, 0.25).has_value());
  EXPECT_NEAR(*map.at(0.5, 0.25), 2.05, 1e-6);
  EXPECT_NEAR(*map.at(1.0, 0.0), 2.1, 1e-6);
  EXPECT_FALSE(map.at(2.5, 0.5).has_value());   // straddles the edge to the nearer surface
  EXPECT_FALSE(map.at(1.5, 1.5).has_value());   // touches a pixel without a surface
  EXPECT_FALSE(map.at(-0.1, 0.5).has_value());  // outside
  EXPECT_FALSE(map.at(0.5, 2.0).has_value());   // the last row has no row below it
  EXPECT_THROW(fb::DepthMap(4, 2, d), fb::Error);
}

// Labels from exact depth maps: the wall and panel of the tests above as each camera's depth
// map, keypoints at the points each camera sees (by that map). Every point and only it
// corresponds to itself; a point hidden from the other view is never a positive.
TEST(MultiviewLabels, DepthMapsLabelParallaxAndOcclusionExactly) {
  std::mt19937 rng(5);
  const auto points = scene_points(rng);
  const fb::PinholeCamera a = camera_at({0, 0, 0}, 0.0);
  const fb::PinholeCamera b = camera_at({1.5, 0, 0}, -6.0);
  // The nearer of the two planes along each pixel's ray (scaled to camera depth 1).
  const auto depth_map = [](const fb::PinholeCamera& c) {
    std::vector<float> d(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height));
    for (int y = 0; y < c.height; ++y) {
      for (int x = 0; x < c.width; ++x) {
        const Eigen::Vector3d ray =
            c.pose.rotation.transpose() * c.intrinsics.inverse() * Eigen::Vector3d(x, y, 1);
        const double panel = (6.0 - c.pose.centre.z()) / ray.z();
        const Eigen::Vector3d p = c.pose.centre + panel * ray;
        const bool on_panel = p.x() >= -1.02 && p.x() <= 0.02 && std::abs(p.y()) <= 1.52;
        const double world_depth = on_panel ? panel : (10.0 - c.pose.centre.z()) / ray.z();
        const Eigen::Vector3d hit = c.pose.centre + world_depth * ray;
        d[static_cast<std::size_t>(y) * static_cast<std::size_t>(c.width) +
          static_cast<std::size_t>(x)] = static_cast<float>(fb::project(c, hit).depth);
      }
    }
    return fb::DepthMap(c.width, c.height, d);
  };
  const fb::DepthMap da = depth_map(a);
  const fb::DepthMap db = depth_map(b);
  // The points a camera sees: its depth map there is the point's own depth.
  const auto seen = [&](const fb::PinholeCamera& c, const fb::DepthMap& m, std::vector<int>& ids) {
    std::vector<Eigen::Vector2f> pixels;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const fb::Projection p = fb::project(c, points[i]);
      const std::optional<double> d = m.at(p.pixel.x(), p.pixel.y());
      if (d && std::abs(*d / p.depth - 1.0) < 1e-3) {
        ids.push_back(static_cast<int>(i));
        pixels.emplace_back(p.pixel.cast<float>());
      }
    }
    fb::RowMatrixXf k(static_cast<Eigen::Index>(pixels.size()), 2);
    for (std::size_t i = 0; i < pixels.size(); ++i)
      k.row(static_cast<Eigen::Index>(i)) = pixels[i].transpose();
    return k;
  };
  std::vector<int> ia, ib;
  const fb::RowMatrixXf ka = seen(a, da, ia);
  const fb::RowMatrixXf kb = seen(b, db, ib);
  std::vector<bool> known;
  const Eigen::MatrixXi l = fb::multiview_labels(
      a, ka, [&](double x, double y) { return da.at(x, y); }, b, kb,
      [&](double x, double y) { return db.at(x, y); }, fb::LabelOptions{}, &known);
  int true_positives = 0, wrong_positives = 0, wrong_negatives = 0, hidden_rows = 0;
  for (Eigen::Index i = 0; i < l.rows(); ++i) {
    EXPECT_TRUE(known[static_cast<std::size_t>(i)]) << "every keypoint lies on a surface";
    const bool in_b = std::find(ib.begin(), ib.end(), ia[i]) != ib.end();
    if (!in_b) ++hidden_rows;
    for (Eigen::Index j = 0; j < l.cols(); ++j) {
      const bool same = ia[i] == ib[j];
      if (l(i, j) == 1) {
        (same ? true_positives : wrong_positives)++;
        EXPECT_TRUE(in_b);
      }
      if (l(i, j) == 0 && same) ++wrong_negatives;
    }
  }
  int in_both = 0;
  for (const int id : ia) in_both += std::count(ib.begin(), ib.end(), id) > 0 ? 1 : 0;
  EXPECT_GT(in_both, 300);
  EXPECT_EQ(true_positives, in_both) << "every point both views see is a correspondence";
  EXPECT_EQ(wrong_positives, 0);
  EXPECT_EQ(wrong_negatives, 0);
  EXPECT_GT(hidden_rows, 10);
}
