#include "multiview_scene.hpp"

#include <algorithm>
#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace fb = featurebooster;
namespace fs = std::filesystem;

MultiviewScene resize_multiview_scene(const std::string& scene_path, double scale,
                                      const std::string& folder) {
  const fs::path scene(scene_path);
  const fs::path images = scene / "images";
  if (!fs::is_directory(images) || !fs::is_directory(scene / "gt")) {
    throw fb::Error("'" + scene_path + "' is not a scene with images/ and gt/NAME.camera (see " +
                    "../shared/data/multiview-gt/README.md)");
  }
  MultiviewScene out;
  out.name = scene.lexically_normal().filename().string();
  if (out.name.empty()) out.name = scene.lexically_normal().parent_path().filename().string();
  out.folder = folder;
  for (const auto& e : fs::directory_iterator(images)) {
    const std::string ext = e.path().extension().string();
    if (ext == ".jpg" || ext == ".JPG" || ext == ".png") out.images.push_back(e.path().filename());
  }
  std::sort(out.images.begin(), out.images.end());
  if (out.images.size() < 2) throw fb::Error("'" + images.string() + "' needs at least two images");
  fs::create_directories(folder);
  for (const std::string& name : out.images) {
    const fb::PinholeCamera camera = fb::scaled_camera(
        fb::read_strecha_camera((scene / "gt" / (name + ".camera")).string()), scale);
    const std::string png = fs::path(name).stem().string() + ".png";
    const fs::path target = fs::path(folder) / png;
    cv::Mat small;
    if (fs::exists(target)) small = cv::imread(target.string(), cv::IMREAD_GRAYSCALE);
    if (small.empty()) {
      const cv::Mat full = cv::imread((images / name).string(), cv::IMREAD_GRAYSCALE);
      if (full.empty()) throw fb::Error("cannot read '" + (images / name).string() + "'");
      cv::resize(full, small, cv::Size(camera.width, camera.height), 0, 0, cv::INTER_AREA);
      const fs::path part = target.string() + ".part.png";
      if (!cv::imwrite(part.string(), small))
        throw fb::Error("cannot write '" + part.string() + "'");
      fs::rename(part, target);
    }
    if (small.cols != camera.width || small.rows != camera.height) {
      throw fb::Error("'" + target.string() + "' does not have its camera's size (" +
                      std::to_string(camera.width) + " x " + std::to_string(camera.height) + ")");
    }
    out.resized.push_back(png);
    out.cameras.push_back(camera);
  }
  return out;
}
