#pragma once

#include <string>

#include "featurebooster/colmap_database.hpp"
#include "featurebooster/weights.hpp"
#include "test_support.hpp"

namespace fbtest {

// True when the real `colmap` executable runs here.
bool colmap_available();
#define FB_REQUIRE_COLMAP()                                                          \
  do {                                                                               \
    if (!fbtest::colmap_available()) GTEST_SKIP() << "colmap is not installed here"; \
  } while (0)

// Images made by the test: the bundled example warped by four homographies.
std::string synthetic_image_dir();
// A COLMAP database of those images from the real `colmap feature_extractor` (made once per
// test binary), copied to `path`.
std::string fresh_sift_database(const std::string& path);
// A small self-made model (random weights) for SIFT: "SIFT+Boost-F" or "SIFT+Boost-B" shapes.
std::string self_made_sift_model(const std::string& dir, const std::string& base);

// Every image's descriptors blob, by image id.
std::map<featurebooster::image_t, featurebooster::DescriptorBlob> all_descriptors(
    const std::string& db_path);

}  // namespace fbtest
