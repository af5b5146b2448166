#pragma once

#include <cstddef>
#include <string>

namespace featurebooster {

// hloc's (cvg/Hierarchical-Localization) HDF5 files; docs/colmap.md "hloc files" has the layout.
//
// features.h5: one group per image name ('/' in a name makes nested groups) holding
//   keypoints    N x 2 float32, hloc's origin (a pixel centre at integers: COLMAP's x, y - 0.5)
//   descriptors  D x N (transposed): raw SIFT as uint8, boosted floats as float32, binary
//                descriptors as float32 0.0 / 1.0, one row per bit (bit k of byte j in row 8j + k)
//   scales, oris N float32 (COLMAP's scale; orientation in degrees), where the keypoints have them
//   image_size   2 int64, width and height
// matches.h5: one group "NAME0/NAME1" per pair (hloc's names_to_pair: '/' in a name becomes
// '-'; NAME0 is the image of smaller id) holding matches0 (N0 int32, the keypoint of image 1,
// or -1) and matching_scores0 (N0 float32: 1 where matched, 0 elsewhere; COLMAP keeps no score).
struct HlocTransferSummary {
  std::size_t num_images = 0;
  std::size_t num_keypoints = 0;
  std::string descriptor_kind;  // "sift_uint8", "float32" or "binary"
  std::size_t num_pairs = 0;    // pairs written to / read from the matches file
  std::size_t num_matches = 0;
  std::size_t num_skipped_pairs = 0;  // import: pairs naming an image the database lacks
};

// Writes every image of the database (opened read-only, one snapshot) to `features_path` and,
// when `matches_path` is given, every row of its matches table to that file. Each file is
// written under a temporary name and replaces its target only once both are complete.
HlocTransferSummary export_hloc_features(const std::string& database_path,
                                         const std::string& features_path,
                                         const std::string& matches_path = "");

// Reads features from any hloc extractor into the database's images (every image must be in
// the file; other groups are ignored) in one transaction, removing the old matches and two-view
// geometries: keypoints + 0.5 (kept as they were where the file holds the same positions, else
// 4 columns where the file has scales and oris, 2 otherwise), descriptors of any float type as
// float32 (as binary when all are 0 / 1 in a multiple of 8 rows), uint8 as COLMAP SIFT (128
// rows). With `matches_path`, its pairs become the matches table (hloc's older "NAME0_NAME1"
// names too); pairs of images the database lacks are skipped and counted.
HlocTransferSummary import_hloc_features(const std::string& database_path,
                                         const std::string& features_path,
                                         const std::string& matches_path = "");

}  // namespace featurebooster
