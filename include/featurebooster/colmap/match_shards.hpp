#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "featurebooster/colmap/database.hpp"
#include "featurebooster/core/matcher.hpp"

namespace featurebooster {

// Sharded matching's pieces (docs/colmap.md "Sharded matching"): which shard matches which
// pair, and the file a shard writes. match_database_shard() and import_matches() (steps.hpp)
// use them.

// What ties a shard file to its database: FNV-1a (64 bits) over the images sorted by id, each
// as its image_id, the byte length of its name, the name's bytes and its keypoint count (the
// integers as 8 little-endian bytes). Renaming, adding, removing or re-extracting an image
// changes it.
struct ImageListEntry {
  image_t image_id = 0;
  std::string name;
  std::int64_t num_keypoints = 0;
};
std::uint64_t image_list_digest(std::vector<ImageListEntry> images);
// What `db` holds now: its images and their keypoint counts.
std::vector<ImageListEntry> image_list(const ColmapDatabase& db);

// FNV-1a (64 bits) over the pairs in order, each as its two image ids (8 little-endian bytes
// each): every shard records the digest of the whole dealt list, so shards of different pair
// lists are refused together.
std::uint64_t pair_list_digest(const std::vector<std::pair<image_t, image_t>>& pairs);

// The shard of each pair, for pairs that cost `costs` (n1 * n2 keypoints): longest processing
// time first. Pairs in order of cost, largest first (ties: the earlier pair), each to the shard
// with the least work so far (ties: the lowest index). Deterministic, and no shard ends with
// more than the least loaded one plus the largest single cost.
std::vector<int> deal_pairs(const std::vector<std::uint64_t>& costs, int num_shards);

// A shard file. Little-endian binary:
//   "FBSHARD\0", uint32 version (2)
//   uint64 image list digest, uint64 pair list digest, uint64 number of dealt pairs (all shards)
//   uint32 num_shards, uint32 shard_index
//   the options: uint8 has max_ratio, float64 max_ratio, uint8 has max_distance, float64
//   max_distance, uint8 cross_check, uint8 float product (0 exact, 1 bf16); strings (uint32
//   length, bytes): raw_feature, descriptor kind,
//   model; uint32 descriptor width
//   uint64 number of pairs, then per pair, in dealt order: uint64 its position in the dealt list,
//   uint32 image_id1, uint32 image_id2, uint32 count, count x 2 uint32 (the keypoint indices of
//   image 1 and image 2)
// and nothing after the last pair.
struct MatchShardFile {
  std::uint64_t image_list_digest = 0;
  std::uint64_t pair_list_digest = 0;
  std::uint64_t num_dealt_pairs = 0;
  int num_shards = 1;
  int shard_index = 0;
  MatchOptions options;
  std::string raw_feature = "sift";
  DescriptorState state;  // what was matched
  std::vector<std::pair<image_t, image_t>> pairs;
  // Each pair's position in the dealt list (increasing): import_matches puts the pairs of all
  // shards back in that order, the order one unsharded match verifies them in.
  std::vector<std::uint64_t> positions;
  std::vector<MatchList> matches;  // one list per pair
};

// Written to a temporary file beside `path`, then moved over it.
void write_match_shard(const std::string& path, const MatchShardFile& shard);
// Refuses, naming the file, anything that is not a complete shard file of this version.
MatchShardFile read_match_shard(const std::string& path);

// Empty when two shards come from one sharded match (digests, shard count, options, what was
// matched), else which of these differs.
std::string shard_settings_difference(const MatchShardFile& a, const MatchShardFile& b);

}  // namespace featurebooster
