#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "featurebooster/colmap/database.hpp"
#include "featurebooster/core/matcher.hpp"

namespace featurebooster {

// Called with (done, total) as work proceeds.
using Progress = std::function<void(std::size_t, std::size_t)>;

struct BoostDatabaseOptions {
  std::string database_path;
  std::string output_database_path;  // empty: boost in place
  std::string model;                 // see Booster::load
  std::string model_config;
  int num_threads = 0;           // 0: one per core; images run in parallel, one thread each
  std::string backend = "fast";  // see parse_backend(): reference, fast, bf16, int8
  // Called with (images done, images) after each batch, inside the transaction: an exception
  // it throws cancels the boost and leaves the database as it was.
  Progress progress;
};

struct BoostDatabaseSummary {
  std::size_t num_images = 0;
  std::size_t num_keypoints = 0;
  std::size_t num_featureless_images = 0;  // boosted to an empty blob of the boosted width
  double seconds = 0.0;
  DescriptorState state;
};

// Boosts every image's SIFT descriptors (all keypoints of an image together) in one
// transaction: on any failure the database is left exactly as it was. The original
// descriptors are kept in the database for restore_database(). Featureless images get an empty
// blob of the boosted width. A second boost of one database waits for the first and is then
// refused as already boosted; two boosts to one output database: one wins, the other fails.
BoostDatabaseSummary boost_database(const BoostDatabaseOptions& options);

// Puts the original SIFT descriptors back; returns the number of images restored.
std::size_t restore_database(const std::string& database_path);

// `raw_feature` ("sift" or "rootsift") says how raw COLMAP SIFT is turned into floats ("sift":
// the bytes with row_scale 1 / norm, i.e. L2-normalised SIFT).
// `image` names the image in errors. A featureless image (0 rows) decodes to 0 rows.
MatchableDescriptors decode_descriptors(const DescriptorBlob& blob, const DescriptorState& state,
                                        const std::string& raw_feature,
                                        const std::string& image = "");
// The default ratio / distance test for what the database holds: the booster's own, stored
// by `boost`; for raw SIFT and older databases, the registry's.
MatchOptions default_match_options(const DescriptorState& state, const std::string& raw_feature);

// What to match and how: the options `match` and its sharded form share.
struct MatchPairsOptions {
  std::string database_path;
  std::string match_type = "exhaustive";  // or "pairs"
  std::string match_list_path;            // "pairs": lines "NAME1 NAME2"
  std::optional<double> max_ratio;        // unset: the booster's default; >= 1: no ratio test
  std::optional<double> max_distance;     // unset: the booster's default; < 0: no distance test
  bool cross_check = true;
  MatchOptions::Product float_product = MatchOptions::Product::kExact;  // see MatchOptions
  std::string raw_feature = "sift";  // for databases that hold COLMAP's own SIFT
  int num_threads = 0;
  Progress progress;
};

// Geometric verification, run on a staging copy of the database holding the new matches
// (path, pairs); only when it succeeds are the pairs' matches and two-view geometries copied
// into the database, in one transaction. Unset: the matches are written directly.
using VerifyMatches =
    std::function<void(const std::string&, const std::vector<std::pair<image_t, image_t>>&)>;

struct MatchDatabaseOptions : MatchPairsOptions {
  VerifyMatches verify;
};

struct MatchDatabaseSummary {
  std::vector<std::pair<image_t, image_t>> pairs;  // matched and written
  std::size_t num_featureless_pairs = 0;           // skipped: an image without keypoints
  std::size_t num_duplicate_pairs = 0;             // in the match list more than once
  std::size_t num_matches = 0;
  double seconds = 0.0;  // matching only, without database IO
  MatchOptions options;
  bool binary = false;
};

// Matches image pairs and writes COLMAP's matches table (replacing those pairs' matches and
// two-view geometries) in one transaction. All reads come from one snapshot; when another
// process commits to the database between that snapshot and the write, nothing is written and
// an error says so. On any failure, verification included, the database is left as it was.
MatchDatabaseSummary match_database(const MatchDatabaseOptions& options);

// One share of a database's pairs, for matching on many machines (docs/colmap.md "Sharded
// matching"): the pairs are dealt to `num_shards` shards by feature counts (deal_pairs() in
// match_shards.hpp) and shard `shard_index` is matched from the database opened read-only.
struct MatchShardOptions : MatchPairsOptions {
  int num_shards = 1;
  int shard_index = 0;
  std::string output_path;  // the shard file, written atomically (replacing an older one)
};

struct MatchShardSummary : MatchDatabaseSummary {
  std::size_t num_dealt_pairs = 0;  // the pairs of all shards together
  std::uint64_t cost = 0;           // this shard's work: the sum of n1 * n2 over its pairs
};

// Matches shard `shard_index` of the pairs and writes them to `output_path`, not the database.
MatchShardSummary match_database_shard(const MatchShardOptions& options);

struct ImportMatchesOptions {
  std::string database_path;
  std::string input_path;  // a folder of shard files: every *.bin file in it is read
  VerifyMatches verify;    // as MatchDatabaseOptions::verify
};

struct ImportMatchesSummary {
  int num_shards = 0;
  std::vector<std::pair<image_t, image_t>> pairs;  // written, in the order they were dealt from
  std::size_t num_matches = 0;
};

// Merges the shard files of one sharded match into the database in one transaction, replacing
// those pairs' matches and two-view geometries. Refused, with the database left as it was: a
// missing or duplicated shard index, files of differing shard counts, options or pair lists, a
// file made from another database (its image list digest), a pair in two files.
ImportMatchesSummary import_matches(const ImportMatchesOptions& options);

}  // namespace featurebooster
