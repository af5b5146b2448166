#pragma once
// A scene of photographs with known cameras (Strecha's layout: images/NAME, gt/NAME.camera),
// resized into a working folder: what the trainer's real pairs and eval_multiview read.
#include <featurebooster/eval/multiview.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

struct MultiviewScene {
  std::string name;                  // the scene folder's name
  std::vector<std::string> images;   // the original image names, sorted
  std::vector<std::string> resized;  // the resized greyscale PNGs' names in `folder`
  std::string folder;
  std::vector<featurebooster::PinholeCamera> cameras;  // for the resized images
};

// Writes each image resized by `scale` into `folder` (kept where already there with the right
// size; each PNG appears whole or not at all) and scales its ground-truth camera.
MultiviewScene resize_multiview_scene(const std::string& scene_path, double scale,
                                      const std::string& folder);
