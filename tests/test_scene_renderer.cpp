// The trainer's rendered scenes: the views agree with their cameras and depth maps (a point one
// view sees lands, in another, on a surface at its depth or behind one), surfaces carry their
// texture between views, a seed gives one scene, and a written scene reads back exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/multiview.hpp>
#include <featurebooster_train/scene_renderer.hpp>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "test_support.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// Blurred noise: structure at several scales, like a photograph.
std::vector<cv::Mat> textures() {
  std::vector<cv::Mat> out;
  cv::RNG rng(7);
  for (int k = 0; k < 3; ++k) {
    cv::Mat t(256, 320, CV_8UC1);
    rng.fill(t, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(t, t, cv::Size(0, 0), 1.5 + k);
    cv::normalize(t, t, 0, 255, cv::NORM_MINMAX);
    out.push_back(t);
  }
  return out;
}

fb::train::RenderOptions small_views() {
  fb::train::RenderOptions o;
  o.width = 320;
  o.height = 240;
  o.focal_px = 250;
  o.views = 3;
  return o;
}

fb::DepthMap depth_map_of(const fb::train::RenderedView& v) {
  return {v.depth.cols, v.depth.rows,
          std::vector<float>(v.depth.begin<float>(), v.depth.end<float>())};
}

struct Reprojection {
  int checked = 0, visible = 0, impossible = 0;
  double grey_difference = 0.0;  // mean |I_a - I_b| over the visible points
};

// Every 5th pixel of view a with a depth, carried into view b through both cameras.
Reprojection reproject(const fb::train::RenderedView& a, const fb::train::RenderedView& b) {
  const fb::DepthMap da = depth_map_of(a);
  const fb::DepthMap db = depth_map_of(b);
  Reprojection r;
  for (int y = 0; y < a.image.rows; y += 5) {
    for (int x = 0; x < a.image.cols; x += 5) {
      const std::optional<double> d = da.at(x, y);
      if (!d) continue;
      const fb::Projection q = fb::project(b.camera, fb::unproject(a.camera, {x, y}, *d));
      const std::optional<double> there =
          q.depth > 0 ? db.at(q.pixel.x(), q.pixel.y()) : std::optional<double>();
      if (!there) continue;
      ++r.checked;
      const double ratio = q.depth / *there;
      if (ratio < 0.995) ++r.impossible;  // in front of the surface b sees: in empty space
      if (std::abs(ratio - 1.0) > 0.005) continue;
      ++r.visible;
      cv::Mat patch;
      cv::getRectSubPix(
          b.image, cv::Size(1, 1),
          cv::Point2f(static_cast<float>(q.pixel.x()), static_cast<float>(q.pixel.y())), patch,
          CV_32F);
      r.grey_difference += std::abs(a.image.at<unsigned char>(y, x) - patch.at<float>(0, 0));
    }
  }
  if (r.visible > 0) r.grey_difference /= r.visible;
  return r;
}

}  // namespace

TEST(SceneRenderer, ViewsAgreeWithTheirCamerasAndDepth) {
  fb::train::RenderOptions o = small_views();
  o.vary_light = false;  // one light and no noise: a surface point looks the same from anywhere
  o.noise = 0.0;
  const auto views = fb::train::render_scene(textures(), 11, o);
  ASSERT_EQ(views.size(), 3U);
  for (const auto& v : views) {
    EXPECT_EQ(v.image.type(), CV_8UC1);
    EXPECT_EQ(v.depth.type(), CV_32FC1);
    double low = 0.0;
    cv::minMaxLoc(v.depth, &low);
    EXPECT_GT(low, 0.0) << "the room encloses every ray";
    cv::Scalar mean, deviation;
    cv::meanStdDev(v.image, mean, deviation);
    EXPECT_GT(deviation[0], 15.0) << "textured";
  }
  for (std::size_t i = 0; i + 1 < views.size(); ++i) {
    const Reprojection r = reproject(views[i], views[i + 1]);
    ASSERT_GT(r.checked, 500);
    EXPECT_GT(r.visible, r.checked / 5) << "the views overlap";
    EXPECT_LE(r.impossible, r.checked / 200) << "no point lies in front of a visible surface";
    EXPECT_LT(r.grey_difference, 6.0) << "the texture moves with its surface";
  }
  // The same pixels against another scene's view: what unrelated grey levels differ by.
  auto other = fb::train::render_scene(textures(), 12, o);
  other[1].camera = views[1].camera;
  other[1].depth = views[1].depth;
  EXPECT_GT(reproject(views[0], other[1]).grey_difference, 25.0);
}

TEST(SceneRenderer, ASeedGivesOneScene) {
  const auto first = fb::train::render_scene(textures(), 3, small_views());
  const auto again = fb::train::render_scene(textures(), 3, small_views());
  const auto other = fb::train::render_scene(textures(), 4, small_views());
  for (std::size_t k = 0; k < first.size(); ++k) {
    EXPECT_EQ(cv::norm(first[k].image, again[k].image, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(first[k].depth, again[k].depth, cv::NORM_INF), 0.0);
    EXPECT_GT(cv::norm(first[k].image, other[k].image, cv::NORM_L1), 0.0);
  }
  EXPECT_THROW(fb::train::render_scene({}, 3, small_views()), fb::Error);
}

TEST(SceneRenderer, WrittenSceneReadsBackExactly) {
  const auto views = fb::train::render_scene(textures(), 5, small_views());
  const fs::path dir = fs::path(fbtest::temp_dir("scene_renderer")) / "scene";
  fb::train::write_rendered_scene(views, dir.string());
  EXPECT_FALSE(fs::exists(dir.string() + ".part"));
  for (std::size_t k = 0; k < views.size(); ++k) {
    const std::string stem = "000" + std::to_string(k);
    const cv::Mat image =
        cv::imread((dir / "images" / (stem + ".png")).string(), cv::IMREAD_UNCHANGED);
    EXPECT_EQ(cv::norm(image, views[k].image, cv::NORM_INF), 0.0);
    const cv::Mat depth = fb::train::read_depth_map((dir / "depth" / (stem + ".tiff")).string());
    EXPECT_EQ(cv::norm(depth, views[k].depth, cv::NORM_INF), 0.0);
    const fb::PinholeCamera c =
        fb::read_strecha_camera((dir / "gt" / (stem + ".png.camera")).string());
    EXPECT_LT((c.intrinsics - views[k].camera.intrinsics).norm(), 1e-12);
    EXPECT_LT((c.pose.rotation - views[k].camera.pose.rotation).norm(), 1e-12);
    EXPECT_LT((c.pose.centre - views[k].camera.pose.centre).norm(), 1e-12);
    EXPECT_EQ(c.width, 320);
    EXPECT_EQ(c.height, 240);
  }
  EXPECT_THROW(fb::train::read_depth_map((dir / "images" / "0000.png").string()), fb::Error);
}
