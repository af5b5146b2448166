#pragma once

#include <string>
#include <vector>

#include "colmap_version.hpp"
#include "featurebooster/colmap/database.hpp"
#include "featurebooster/core/weights.hpp"
#include "sql_connection.hpp"
#include "test_support.hpp"

namespace fbtest {

// True when the real `colmap` executable runs here.
bool colmap_available();
#define FB_REQUIRE_COLMAP()                                                          \
  do {                                                                               \
    if (!fbtest::colmap_available()) GTEST_SKIP() << "colmap is not installed here"; \
  } while (0)

// The COLMAP binaries the COLMAP-facing tests run against: `colmap` on PATH (Debian's 3.8 in
// CI) and COLMAP 4.1.1 in ../shared/colmap-4.1.1 (skipped, with a message, where absent).
struct ColmapBinary {
  std::string label;  // the test name's suffix
  std::string path;
};
std::vector<ColmapBinary> colmap_binaries();
void PrintTo(const ColmapBinary& binary, std::ostream* out);  // gtest prints the label
std::string colmap_binary_label(const ::testing::TestParamInfo<ColmapBinary>& info);
// True when `binary` runs here (`binary help` succeeds); asked once per binary.
bool colmap_runs(const std::string& binary);
#define FB_REQUIRE_COLMAP_BINARY(binary)                                                   \
  do {                                                                                     \
    if (!fbtest::colmap_runs((binary).path)) {                                             \
      GTEST_SKIP() << "COLMAP '" << (binary).path                                          \
                   << "' does not run here (absent, or its runtime packages are missing: " \
                      "scripts/install_debian_packages.sh): test skipped";                 \
    }                                                                                      \
  } while (0)
// What `binary help` says of it (version, commands, option spelling).
ColmapDialect colmap_dialect_of(const std::string& binary);
// Runs `binary verb args` headless, the options spelled for its version.
CommandResult run_colmap_binary(const std::string& binary, const std::string& verb,
                                const std::vector<std::string>& args);

// Images made by the test: the bundled example warped by four homographies.
std::string synthetic_image_dir();
// A COLMAP database of those images from the real `colmap feature_extractor` of `binary`
// (made once per test binary and COLMAP binary), copied to `path`.
std::string fresh_sift_database(const std::string& path, const std::string& binary = "colmap");
// The same for the bundled scene, examples/scene.
std::string fresh_scene_database(const std::string& path, const std::string& binary);
// A small self-made model (random weights) for SIFT: "SIFT+Boost-F" or "SIFT+Boost-B" shapes.
std::string self_made_sift_model(const std::string& dir, const std::string& base);

// Runs SQL on a database; a failure fails the calling test.
void exec_sql(const std::string& db_path, const std::string& sql);

// Every image's descriptors blob, by image id.
std::map<featurebooster::image_t, featurebooster::DescriptorBlob> all_descriptors(
    const std::string& db_path);

}  // namespace fbtest
