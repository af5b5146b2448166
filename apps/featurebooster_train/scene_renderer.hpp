#pragma once
// Rendered scenes for training: a room's walls, boxes and cylinders painted with photographs,
// seen by several cameras under changing light, each view with its exact depth. They teach what
// homographies cannot (parallax, occlusion, foreshortening that varies across the image) with
// every correspondence and its visibility known.
#include <cstdint>
#include <featurebooster/eval/sfm_evaluation.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace featurebooster::train {

struct RenderOptions {
  int width = 1024, height = 768;
  double focal_px = 800.0;
  int views = 6;
  bool vary_light = true;  // a new sun, ambient, exposure and gamma per view (false: one for all)
  double noise = 1.5;      // sensor noise, grey levels (standard deviation)
};

struct RenderedView {
  PinholeCamera camera;  // pixel centres at integers
  cv::Mat image;         // CV_8UC1
  cv::Mat depth;         // CV_32FC1: the camera-frame depth at each pixel centre
};

// One scene of `o.views` views painted with `textures` (greyscale photographs, CV_8UC1). The
// same textures, seed and options give the same images.
std::vector<RenderedView> render_scene(const std::vector<cv::Mat>& textures, std::uint64_t seed,
                                       const RenderOptions& o);

// A scene in Strecha's layout plus depth: DIR/images/NNNN.png, DIR/gt/NNNN.png.camera,
// DIR/depth/NNNN.tiff (float). Written into DIR.part, then renamed: whole or not at all.
void write_rendered_scene(const std::vector<RenderedView>& views, const std::string& dir);
// One depth map written by write_rendered_scene.
cv::Mat read_depth_map(const std::string& file);

}  // namespace featurebooster::train
