#pragma once

#include <string>

namespace featurebooster {

// The ETH local-feature benchmark layout: DIR/keypoints/NAME.bin (x, y, scale, orientation)
// and DIR/descriptors/NAME.bin, each <int32 N><int32 D> then N x D float32 row-major. Raw SIFT
// is written as its uint8 values, boosted floats as they are, binary descriptors as one
// 0.0 / 1.0 column per bit (bit k of byte j in column 8j + k).
struct EthTransferSummary {
  std::size_t num_images = 0;
  std::size_t num_keypoints = 0;
  std::string descriptor_kind;
};
EthTransferSummary export_eth_features(const std::string& database_path, const std::string& dir);

// Reads those files for every image of the database (all of them must be present) and writes
// keypoints (4 columns) and descriptors in one transaction; existing matches and two-view
// geometries are removed, since they refer to the old keypoints. `descriptor_type`: "auto"
// (integers 0..255 in 128 columns: SIFT uint8; only 0 and 1: binary; else float32),
// "sift_uint8", "float32" or "binary".
EthTransferSummary import_eth_features(const std::string& database_path, const std::string& dir,
                                       const std::string& descriptor_type = "auto");

}  // namespace featurebooster
