#include "colmap_fixture.hpp"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/error.hpp"

namespace fbtest {

namespace fs = std::filesystem;
namespace fb = featurebooster;

// Builds `name` under the test folder once, even when ctest runs test processes in parallel:
// each builder works in its own folder and renames it into place; the first rename wins.
std::string shared_fixture_dir(const std::string& name,
                               const std::function<void(const std::string&)>& build) {
  const fs::path final_dir = fs::path(FEATUREBOOSTER_TEST_TMP) / name;
  if (fs::exists(final_dir / "complete")) return final_dir.string();
  const std::string work = temp_dir(name + "-" + std::to_string(::getpid()));
  build(work);
  std::ofstream(work + "/complete") << "ok\n";
  std::error_code ec;
  fs::rename(work, final_dir, ec);  // fails harmlessly when another process got there first
  if (ec) fs::remove_all(work);
  return final_dir.string();
}

bool colmap_available() { return colmap_runs("colmap"); }

std::vector<ColmapBinary> colmap_binaries() {
  return {{"colmap_on_path", "colmap"},
          {"colmap_4_1_1", shared_dir() + "/colmap-4.1.1/bin/colmap"}};
}

void PrintTo(const ColmapBinary& binary, std::ostream* out) {
  *out << binary.label << " (" << binary.path << ")";
}

std::string colmap_binary_label(const ::testing::TestParamInfo<ColmapBinary>& info) {
  return info.param.label;
}

namespace {

std::string help_of(const std::string& binary) {
  static std::mutex mutex;
  static std::map<std::string, std::string> known;
  const std::lock_guard<std::mutex> lock(mutex);
  if (known.count(binary) == 0) {
    const CommandResult r = run_command("QT_QPA_PLATFORM=offscreen " + binary + " help");
    known[binary] = r.status == 0 ? r.output : "";
  }
  return known[binary];
}

}  // namespace

bool colmap_runs(const std::string& binary) { return !help_of(binary).empty(); }

ColmapDialect colmap_dialect_of(const std::string& binary) {
  return ColmapDialect::from_help(help_of(binary));
}

CommandResult run_colmap_binary(const std::string& binary, const std::string& verb,
                                const std::vector<std::string>& args) {
  std::string command = "QT_QPA_PLATFORM=offscreen " + binary + " " + verb;
  for (const std::string& a : colmap_dialect_of(binary).translate(args)) command += " " + a;
  return run_command(command);
}

std::string synthetic_image_dir() {
  static const std::string dir = shared_fixture_dir("synthetic_images", [](const std::string& d) {
    const cv::Mat base =
        cv::imread(FEATUREBOOSTER_SOURCE_DIR "/examples/shapes.png", cv::IMREAD_GRAYSCALE);
    if (base.empty()) throw fb::Error("examples/shapes.png is missing");
    const double warps[4][9] = {{1, 0, 0, 0, 1, 0, 0, 0, 1},
                                {0.95, 0.05, 12, -0.04, 0.97, 8, 1e-5, 2e-5, 1},
                                {1.05, -0.06, -20, 0.05, 1.02, -6, -2e-5, 1e-5, 1},
                                {0.9, 0.1, 30, -0.08, 0.92, 25, 3e-5, -1e-5, 1}};
    for (int i = 0; i < 4; ++i) {
      cv::Mat warped;
      cv::warpPerspective(base, warped, cv::Mat(3, 3, CV_64F, const_cast<double*>(warps[i])),
                          base.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
      cv::imwrite(d + "/view" + std::to_string(i + 1) + ".png", warped);
    }
  });
  return dir;
}

namespace {

// One database per image folder and COLMAP binary, made once and copied to `path`.
std::string fresh_database(const std::string& name, const std::string& image_dir,
                           const std::string& path, const std::string& binary) {
  const ColmapDialect dialect = colmap_dialect_of(binary);
  const std::string version = dialect.version() ? to_string(*dialect.version()) : "unknown";
  const std::string master =
      shared_fixture_dir(
          name + "-colmap-" + version,
          [&](const std::string& d) {
            const auto r = run_colmap_binary(
                binary, "feature_extractor",
                {"--database_path", d + "/database.db", "--image_path", image_dir,
                 "--SiftExtraction.use_gpu", "0", "--SiftExtraction.num_threads", "2"});
            if (r.status != 0) {
              throw fb::Error("colmap feature_extractor failed: " + r.output);
            }
          }) +
      "/database.db";
  fs::copy_file(master, path, fs::copy_options::overwrite_existing);
  return path;
}

}  // namespace

std::string fresh_sift_database(const std::string& path, const std::string& binary) {
  return fresh_database("sift_master", synthetic_image_dir(), path, binary);
}

std::string fresh_scene_database(const std::string& path, const std::string& binary) {
  return fresh_database("scene_master", FEATUREBOOSTER_SOURCE_DIR "/examples/scene", path, binary);
}

std::string self_made_sift_model(const std::string& dir, const std::string& base) {
  fb::ModelConfig c = fb::registry_model(base);
  c.attentional_layers = 2;
  std::string path = dir + "/" + base + "-test.safetensors";
  fb::save_model(path, c, fb::random_weights(c, 11));
  return path;
}

void exec_sql(const std::string& db_path, const std::string& sql) { Sql(db_path).exec(sql); }

std::map<fb::image_t, fb::DescriptorBlob> all_descriptors(const std::string& db_path) {
  const fb::ColmapDatabase db(db_path, fb::ColmapDatabase::Mode::kReadOnly);
  std::map<fb::image_t, fb::DescriptorBlob> out;
  for (const auto& im : db.images()) out[im.image_id] = db.descriptors(im.image_id);
  return out;
}

}  // namespace fbtest
