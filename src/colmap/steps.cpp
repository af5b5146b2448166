#include "featurebooster/colmap/steps.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include "featurebooster/colmap/match_shards.hpp"
#include "featurebooster/core/booster.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/recipes.hpp"
#include "file_io.hpp"
#include "output_files.hpp"
#include "parallel.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

RowMatrixXu8 blob_to_u8(const DescriptorBlob& b) {
  RowMatrixXu8 m(b.rows, b.cols);
  if (!b.data.empty()) std::memcpy(m.data(), b.data.data(), b.data.size());
  return m;
}

DescriptorBlob boosted_blob(const RowMatrixXf& out, bool binary) {
  DescriptorBlob b;
  b.rows = out.rows();
  if (binary) {
    const RowMatrixXu8 bits = pack_signs(out);
    b.cols = bits.cols();
    b.data.assign(bits.data(), bits.data() + bits.size());
  } else {
    b.cols = out.cols() * 4;  // float32 bytes: COLMAP's blob stays rows x cols bytes
    b.data.resize(static_cast<std::size_t>(out.size()) * 4);
    std::memcpy(b.data.data(), out.data(), b.data.size());
  }
  return b;
}

// The boosted blob of an image without keypoints: 0 rows of the boosted width.
DescriptorBlob featureless_blob(const ModelConfig& c) {
  DescriptorBlob b;
  b.cols = c.binary ? c.output_dim / 8 : static_cast<std::int64_t>(c.output_dim) * 4;
  return b;
}

// COLMAP 4 databases may hold its learned features (ALIKED, float32) or another tool's
// (UNDEFINED): refused by name rather than misread as SIFT bytes.
void check_colmap_sift(const DescriptorBlob& blob, const std::string& where) {
  if (!blob.type || *blob.type == kColmapSiftDescriptors) return;
  throw Error(where + ": descriptors of type " + colmap_descriptor_type_name(*blob.type) +
              " (COLMAP's descriptors.type " + std::to_string(*blob.type) +
              "), not COLMAP SIFT (0); colmap_boost boosts and matches SIFT only (extract with "
              "--FeatureExtraction.type SIFT)");
}

struct ImageJob {
  ColmapImage image;
  RowMatrixXf keypoints;
  DescriptorBlob original;
  DescriptorBlob boosted;
};

void boost_in_place(const std::string& path, const BoostDatabaseOptions& o, const Booster& booster,
                    BoostDatabaseSummary& summary) {
  ColmapDatabase db(path, ColmapDatabase::Mode::kReadWrite);
  // The check runs under the write lock: a second boost waits here, then sees the first's work.
  ColmapDatabase::Transaction transaction(db);
  if (db.is_boosted()) {
    const DescriptorState s = db.descriptor_state();
    throw Error("'" + o.database_path + "' is already boosted (" + s.model + ", " + s.kind +
                "); run `colmap_boost restore` first");
  }
  const ModelConfig& c = booster.config();
  const std::vector<ColmapImage> images = db.images();
  const int threads = detail::resolve_threads(o.num_threads);
  const std::size_t batch = static_cast<std::size_t>(threads) * 2;
  for (std::size_t start = 0; start < images.size(); start += batch) {
    std::vector<ImageJob> jobs;
    for (std::size_t i = start; i < std::min(images.size(), start + batch); ++i) {
      ImageJob job{
          images[i], db.keypoints(images[i].image_id), db.descriptors(images[i].image_id), {}};
      const bool featureless = job.original.rows == 0 && job.keypoints.rows() == 0;
      if (featureless && job.original.cols == 0) continue;  // no descriptors row at all
      check_colmap_sift(job.original, "image '" + job.image.name + "'");
      if (!featureless &&
          (job.original.cols != c.descriptor_dim || job.original.rows != job.keypoints.rows())) {
        throw Error("image '" + job.image.name + "': " + std::to_string(job.keypoints.rows()) +
                    " keypoints and " + std::to_string(job.original.rows) + " x " +
                    std::to_string(job.original.cols) + " descriptors; model '" + c.name +
                    "' needs " + std::to_string(c.descriptor_dim) + "-byte SIFT descriptors");
      }
      if (featureless) job.boosted = featureless_blob(c);
      jobs.push_back(std::move(job));
    }
    detail::parallel_for(jobs.size(), threads, [&](std::size_t j) {
      ImageJob& job = jobs[j];
      if (job.keypoints.rows() == 0) return;
      const RowMatrixXf geometry =
          geometry_from_colmap(job.keypoints, job.image.width, job.image.height);
      job.boosted = boosted_blob(
          booster.boost(geometry,
                        sift_input_from_uint8(c.descriptor_input, blob_to_u8(job.original))),
          c.binary);
    });
    for (const ImageJob& job : jobs) {
      db.save_original_descriptors(job.image.image_id, job.original);
      db.write_descriptors(job.image.image_id, job.boosted);
      summary.num_keypoints += static_cast<std::size_t>(job.keypoints.rows());
      summary.num_featureless_images += job.keypoints.rows() == 0 ? 1 : 0;
      ++summary.num_images;
    }
    if (o.progress) o.progress(std::min(images.size(), start + batch), images.size());
  }
  summary.state = {c.binary ? "binary" : "float32", c.name, c.output_dim, c.match};
  db.set_descriptor_state(summary.state);
  transaction.commit();
}

}  // namespace

BoostDatabaseSummary boost_database(const BoostDatabaseOptions& o) {
  const auto start = Clock::now();
  const Booster booster = Booster::load(o.model, o.model_config, {parse_backend(o.backend), 1});
  const ModelConfig& c = booster.config();
  const bool sift_recipe = c.descriptor_input == DescriptorInput::kL2Normalized ||
                           c.descriptor_input == DescriptorInput::kL2FromRootSiftBytes;
  if (!sift_recipe || c.descriptor_dim != 128 || c.geometry != GeometryInput::kXYScaleOrientation) {
    throw Error("model '" + c.name + "' boosts " + c.feature +
                " features; a COLMAP database holds SIFT (use a SIFT+Boost model)");
  }
  BoostDatabaseSummary summary;
  if (o.output_database_path.empty()) {
    boost_in_place(o.database_path, o, booster, summary);
  } else {
    if (fs::exists(o.output_database_path)) {
      throw Error("output database '" + o.output_database_path + "' exists; remove it first");
    }
    // Work on a temporary copy of our own, published only when complete and never over a file
    // that appeared meanwhile: no half-written output, and of two runs one wins.
    detail::TemporaryFile tmp(o.output_database_path);
    ColmapDatabase(o.database_path, ColmapDatabase::Mode::kReadOnly).copy_to(tmp.path());
    boost_in_place(tmp.path(), o, booster, summary);
    tmp.publish_no_replace();
  }
  summary.seconds = seconds_since(start);
  return summary;
}

std::size_t restore_database(const std::string& database_path) {
  ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadWrite);
  ColmapDatabase::Transaction transaction(db);
  const std::size_t n = db.restore_original_descriptors();
  transaction.commit();
  return n;
}

MatchableDescriptors decode_descriptors(const DescriptorBlob& blob, const DescriptorState& state,
                                        const std::string& raw_feature, const std::string& image) {
  MatchableDescriptors d;
  const std::string where = image.empty() ? std::string("descriptors") : "image '" + image + "'";
  const auto unexpected = [&](const std::string& want) {
    return Error(where + ": " + std::to_string(blob.cols) + "-byte descriptors, but the database " +
                 "says it holds " + want + " (" + state.kind +
                 (state.model.empty() ? "" : ", " + state.model) + ")");
  };
  if (state.kind == "sift_uint8") check_colmap_sift(blob, where);
  if (state.kind == "binary") {
    d.binary = true;
    if (blob.rows == 0) {  // featureless (also as earlier versions left them: 0 x 128)
      d.bits.resize(0, state.width / 8);
      return d;
    }
    if (blob.cols * 8 != state.width) throw unexpected(std::to_string(state.width / 8) + " bytes");
    d.bits = blob_to_u8(blob);
  } else if (state.kind == "float32") {
    if (blob.rows == 0) {
      d.floats.resize(0, state.width);
      return d;
    }
    if (blob.cols != static_cast<std::int64_t>(state.width) * 4) {
      throw unexpected(std::to_string(state.width * 4) + " bytes");
    }
    d.floats.resize(blob.rows, state.width);
    if (!blob.data.empty()) std::memcpy(d.floats.data(), blob.data.data(), blob.data.size());
  } else if (raw_feature != "sift" && raw_feature != "rootsift") {
    throw Error("unknown raw feature '" + raw_feature + "' (sift or rootsift)");
  } else if (blob.rows == 0) {
    d.floats.resize(0, 128);
  } else if (blob.cols != 128) {
    // Not COLMAP's SIFT: boosted by something else, or our state table was lost.
    throw unexpected("128-byte COLMAP SIFT");
  } else if (raw_feature == "rootsift") {
    d.floats = rootsift_from_uint8(blob_to_u8(blob));
  } else {
    // sift_from_uint8() as the bytes times 1 / their norm: the matcher multiplies the integers
    // exactly (at the bf16 rate where the CPU has it) and applies the scales after.
    d.floats = blob_to_u8(blob).cast<float>();
    d.row_scale = d.floats.rowwise().norm().cwiseInverse();
    d.row_scale = d.row_scale.unaryExpr([](float v) { return std::isfinite(v) ? v : 0.0F; });
  }
  return d;
}

MatchOptions default_match_options(const DescriptorState& state, const std::string& raw_feature) {
  // Databases boosted before the state kept `match` fall back to the registry by name.
  const MatchDefaults defaults = state.match           ? *state.match
                                 : state.model.empty() ? registry_feature_match(raw_feature)
                                 : is_registry_model(state.model)
                                     ? registry_model(state.model).match
                                     : MatchDefaults{};
  MatchOptions o;
  o.max_ratio = defaults.max_ratio;
  o.max_distance = defaults.max_distance;
  return o;
}

namespace {

using ImagePairs = std::vector<std::pair<image_t, image_t>>;

// A pairs file's lines "NAME1 NAME2"; a pair listed twice (either order) is matched once.
ImagePairs read_pairs(const std::string& path, const std::vector<ColmapImage>& images,
                      std::size_t& num_duplicates) {
  std::map<std::string, image_t> ids;
  for (const auto& im : images) ids[im.name] = im.image_id;
  std::ifstream in(path);
  if (!in) throw Error("cannot read match list '" + path + "'");
  ImagePairs pairs;
  std::set<std::int64_t> seen;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    std::istringstream fields(line);
    std::string a, b;
    if (!(fields >> a)) continue;
    if (!(fields >> b)) throw Error(path + ":" + std::to_string(number) + ": expected two names");
    for (const std::string& name : {a, b}) {
      if (ids.count(name) == 0) {
        throw Error(path + ":" + std::to_string(number) + ": no image named '" + name + "'");
      }
    }
    if (a == b) {
      throw Error(path + ":" + std::to_string(number) + ": image '" + a + "' paired with itself");
    }
    if (!seen.insert(pair_id(ids[a], ids[b])).second) {
      ++num_duplicates;
      continue;
    }
    pairs.emplace_back(ids[a], ids[b]);
  }
  return pairs;
}

}  // namespace

namespace {

// What matching reads, all from one snapshot of the database.
struct MatchInput {
  DescriptorState state;
  ImagePairs pairs;
  std::map<image_t, MatchableDescriptors> descriptors;
  std::int64_t data_version = 0;
};

ImagePairs candidate_pairs(const MatchPairsOptions& o, const std::vector<ColmapImage>& images,
                           MatchDatabaseSummary& summary) {
  ImagePairs candidates;
  if (o.match_type == "exhaustive") {
    for (std::size_t i = 0; i < images.size(); ++i) {
      for (std::size_t j = i + 1; j < images.size(); ++j) {
        candidates.emplace_back(images[i].image_id, images[j].image_id);
      }
    }
  } else if (o.match_type == "pairs") {
    candidates = read_pairs(o.match_list_path, images, summary.num_duplicate_pairs);
  } else {
    throw Error("unknown match type '" + o.match_type + "' (exhaustive or pairs)");
  }
  return candidates;
}

// The caller holds a ReadTransaction: the reads and whatever it reads besides are one snapshot.
MatchInput read_match_input(const ColmapDatabase& db, const MatchPairsOptions& o,
                            MatchDatabaseSummary& summary) {
  MatchInput in;
  in.data_version = db.data_version();
  in.state = db.descriptor_state();
  const std::vector<ColmapImage> images = db.images();
  const ImagePairs candidates = candidate_pairs(o, images, summary);
  std::map<image_t, std::string> names;
  for (const auto& im : images) names[im.image_id] = im.name;
  for (const auto& [a, b] : candidates) {
    for (image_t id : {a, b}) {
      if (in.descriptors.count(id) == 0) {
        in.descriptors[id] =
            decode_descriptors(db.descriptors(id), in.state, o.raw_feature, names[id]);
      }
    }
  }
  for (const auto& [a, b] : candidates) {
    const auto size = [&](image_t id) {
      const MatchableDescriptors& d = in.descriptors.at(id);
      return d.binary ? d.bits.rows() : d.floats.rows();
    };
    if (size(a) == 0 || size(b) == 0) {
      ++summary.num_featureless_pairs;
    } else {
      in.pairs.emplace_back(a, b);
    }
  }
  return in;
}

// The registry's defaults for what the database holds, with the user's choices over them.
MatchOptions resolve_match_options(const MatchPairsOptions& o, const DescriptorState& state) {
  MatchOptions options = default_match_options(state, o.raw_feature);
  // A ratio of 1 or more, or a negative distance, switches that test off.
  if (o.max_ratio) options.max_ratio = *o.max_ratio >= 1.0 ? std::nullopt : o.max_ratio;
  if (o.max_distance) {
    options.max_distance = *o.max_distance < 0.0 ? std::nullopt : o.max_distance;
  }
  options.cross_check = o.cross_check;
  options.product = o.float_product;
  return options;
}

// Matches `pairs` in parallel; fills the summary (pairs, options, counts, time).
std::vector<MatchList> match_pairs(const MatchInput& in, const ImagePairs& pairs,
                                   const MatchPairsOptions& o, MatchDatabaseSummary& summary) {
  summary.pairs = pairs;
  summary.options = resolve_match_options(o, in.state);
  summary.binary = in.state.kind == "binary";
  std::vector<MatchList> results(pairs.size());
  std::atomic<std::size_t> done{0};
  std::mutex progress_mutex;
  const auto start = Clock::now();
  detail::parallel_for(pairs.size(), o.num_threads, [&](std::size_t p) {
    const MatchableDescriptors& d1 = in.descriptors.at(pairs[p].first);
    const MatchableDescriptors& d2 = in.descriptors.at(pairs[p].second);
    results[p] = match_descriptors(d1, d2, summary.options);
    const std::size_t finished = ++done;
    if (o.progress && (finished % 64 == 0 || finished == pairs.size())) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      o.progress(finished, pairs.size());
    }
  });
  summary.seconds = seconds_since(start);
  for (const MatchList& m : results) summary.num_matches += m.size();
  return results;
}

void check_unchanged(const ColmapDatabase& db, std::int64_t data_version) {
  if (db.data_version() != data_version) {
    throw Error("'" + db.path() +
                "' was changed by another process while matching; nothing was written (run "
                "again)");
  }
}

void write_matches(ColmapDatabase& db, const ImagePairs& pairs,
                   const std::vector<MatchList>& results) {
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    db.delete_matches_and_geometries(pairs[p].first, pairs[p].second);
    db.write_matches(pairs[p].first, pairs[p].second, results[p]);
  }
}

// Writes the pairs' matches (replacing their matches and two-view geometries) in one
// transaction, refused when the database changed since `data_version`. With `verify`, first on
// `staging` (a copy of the database at that version), so a failed verification changes nothing.
void commit_matches(ColmapDatabase& db, const ImagePairs& pairs,
                    const std::vector<MatchList>& results, const VerifyMatches& verify,
                    detail::TemporaryFile* staging, std::int64_t data_version) {
  if (verify) {
    {
      ColmapDatabase copy(staging->path(), ColmapDatabase::Mode::kReadWrite);
      ColmapDatabase::Transaction transaction(copy);
      write_matches(copy, pairs, results);
      transaction.commit();
    }
    verify(staging->path(), pairs);
    db.replace_pairs_from(staging->path(), pairs, [&] { check_unchanged(db, data_version); });
  } else {
    ColmapDatabase::Transaction transaction(db);
    check_unchanged(db, data_version);
    write_matches(db, pairs, results);
    transaction.commit();
  }
}

// Verification runs on a staging copy, so a failed verification leaves the database as it was.
std::optional<detail::TemporaryFile> staging_for(const std::string& database_path,
                                                 const VerifyMatches& verify) {
  std::optional<detail::TemporaryFile> staging;
  if (verify) staging.emplace(database_path + ".staging");
  return staging;
}

}  // namespace

MatchDatabaseSummary match_database(const MatchDatabaseOptions& o) {
  ColmapDatabase db(o.database_path, ColmapDatabase::Mode::kReadWrite);
  MatchDatabaseSummary summary;
  std::optional<detail::TemporaryFile> staging = staging_for(o.database_path, o.verify);
  MatchInput in;
  {
    const ColmapDatabase::ReadTransaction snapshot(db);
    in = read_match_input(db, o, summary);
    if (staging) db.copy_to(staging->path());
  }
  const std::vector<MatchList> results = match_pairs(in, in.pairs, o, summary);
  commit_matches(db, summary.pairs, results, o.verify, staging ? &*staging : nullptr,
                 in.data_version);
  return summary;
}

namespace {

void check_shard_options(const MatchShardOptions& o) {
  if (o.num_shards < 1) {
    throw Error("--num_shards must be at least 1, not " + std::to_string(o.num_shards));
  }
  if (o.shard_index < 0 || o.shard_index >= o.num_shards) {
    throw Error("--shard_index " + std::to_string(o.shard_index) + " is outside [0, " +
                std::to_string(o.num_shards) + ")");
  }
  if (o.output_path.empty()) throw Error("a shard needs --output_path (its matches file)");
}

// The work of each pair: n1 * n2 keypoints, what exhaustive nearest-neighbour search costs.
std::vector<std::uint64_t> pair_costs(const ImagePairs& pairs,
                                      const std::vector<ImageListEntry>& images) {
  std::map<image_t, std::uint64_t> keypoints;
  for (const ImageListEntry& im : images) {
    keypoints[im.image_id] = static_cast<std::uint64_t>(im.num_keypoints);
  }
  std::vector<std::uint64_t> costs;
  costs.reserve(pairs.size());
  for (const auto& [a, b] : pairs) costs.push_back(keypoints.at(a) * keypoints.at(b));
  return costs;
}

}  // namespace

MatchShardSummary match_database_shard(const MatchShardOptions& o) {
  check_shard_options(o);
  const ColmapDatabase db(o.database_path, ColmapDatabase::Mode::kReadOnly);
  MatchShardSummary summary;
  MatchInput in;
  std::vector<ImageListEntry> images;
  {
    const ColmapDatabase::ReadTransaction snapshot(db);
    in = read_match_input(db, o, summary);
    images = image_list(db);
  }
  const std::vector<std::uint64_t> costs = pair_costs(in.pairs, images);
  const std::vector<int> shard_of = deal_pairs(costs, o.num_shards);
  ImagePairs mine;
  std::vector<std::uint64_t> positions;
  for (std::size_t p = 0; p < in.pairs.size(); ++p) {
    if (shard_of[p] != o.shard_index) continue;
    mine.push_back(in.pairs[p]);
    positions.push_back(p);
    summary.cost += costs[p];
  }
  summary.num_dealt_pairs = in.pairs.size();
  MatchShardFile file;
  file.matches = match_pairs(in, mine, o, summary);
  file.image_list_digest = image_list_digest(images);
  file.pair_list_digest = pair_list_digest(in.pairs);
  file.num_dealt_pairs = in.pairs.size();
  file.num_shards = o.num_shards;
  file.shard_index = o.shard_index;
  file.options = summary.options;
  file.raw_feature = o.raw_feature;
  file.state = in.state;
  file.pairs = std::move(mine);
  file.positions = std::move(positions);
  write_match_shard(o.output_path, file);
  return summary;
}

namespace {

// Every *.bin file of the folder, in shard order; refuses a set that is not one complete,
// consistent sharded match.
std::vector<MatchShardFile> read_shard_folder(const std::string& dir) {
  if (!fs::is_directory(dir)) throw Error("--input_path '" + dir + "' is not a folder");
  std::vector<std::string> paths;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.is_regular_file() && entry.path().extension() == ".bin") {
      paths.push_back(entry.path().string());
    }
  }
  std::sort(paths.begin(), paths.end());
  if (paths.empty()) throw Error("no shard files (*.bin) in '" + dir + "'");
  std::map<int, std::string> path_of;
  std::vector<MatchShardFile> shards(paths.size());
  for (std::size_t f = 0; f < paths.size(); ++f) {
    shards[f] = read_match_shard(paths[f]);
    const std::string differs = shard_settings_difference(shards[0], shards[f]);
    if (!differs.empty()) {
      throw Error("shard files '" + paths[0] + "' and '" + paths[f] + "' differ in their " +
                  differs + ": they are not shards of one match");
    }
    const auto [it, fresh] = path_of.emplace(shards[f].shard_index, paths[f]);
    if (!fresh) {
      throw Error("shard " + std::to_string(shards[f].shard_index) + " twice: '" + it->second +
                  "' and '" + paths[f] + "'");
    }
  }
  for (int i = 0; i < shards[0].num_shards; ++i) {
    if (path_of.count(i) == 0) {
      throw Error("shard " + std::to_string(i) + " of " + std::to_string(shards[0].num_shards) +
                  " is missing from '" + dir + "'");
    }
  }
  std::sort(shards.begin(), shards.end(), [](const MatchShardFile& a, const MatchShardFile& b) {
    return a.shard_index < b.shard_index;
  });
  return shards;
}

// The shards against the database (one snapshot): its image list, what it holds, the indices.
void check_shards_fit(const ColmapDatabase& db, const std::vector<MatchShardFile>& shards) {
  const std::vector<ImageListEntry> images = image_list(db);
  const MatchShardFile& first = shards.front();
  if (image_list_digest(images) != first.image_list_digest) {
    throw Error("the shard files were made from another database than '" + db.path() +
                "' (or its images or keypoints changed since): image list digests differ");
  }
  const DescriptorState state = db.descriptor_state();
  if (state.kind != first.state.kind || state.model != first.state.model) {
    throw Error("the shard files matched " + first.state.kind + " descriptors, '" + db.path() +
                "' now holds " + state.kind +
                (state.model.empty() ? "" : " (" + state.model + ")"));
  }
  std::map<image_t, std::int64_t> keypoints;
  for (const ImageListEntry& im : images) keypoints[im.image_id] = im.num_keypoints;
  for (const MatchShardFile& shard : shards) {
    for (std::size_t p = 0; p < shard.pairs.size(); ++p) {
      const auto [a, b] = shard.pairs[p];
      for (const auto& [i, j] : shard.matches[p]) {
        if (keypoints.count(a) == 0 || keypoints.count(b) == 0 || i >= keypoints[a] ||
            j >= keypoints[b]) {
          throw Error("shard " + std::to_string(shard.shard_index) + ": pair (" +
                      std::to_string(a) + ", " + std::to_string(b) +
                      ") has a match beyond the images' keypoints");
        }
      }
    }
  }
}

}  // namespace

ImportMatchesSummary import_matches(const ImportMatchesOptions& o) {
  std::vector<MatchShardFile> shards = read_shard_folder(o.input_path);
  ImportMatchesSummary summary;
  summary.num_shards = shards.front().num_shards;
  const std::uint64_t num_dealt = shards.front().num_dealt_pairs;
  std::uint64_t num_held = 0;
  for (const MatchShardFile& shard : shards) num_held += shard.pairs.size();
  if (num_held != num_dealt) {
    throw Error("the shard files hold " + std::to_string(num_held) + " pairs of the " +
                std::to_string(num_dealt) + " dealt");
  }
  // Each pair back at its position in the dealt list: COLMAP then verifies the pairs in the
  // order one unsharded match gives them, and writes the same two-view geometries.
  constexpr std::size_t kNone = static_cast<std::size_t>(-1);
  std::vector<std::pair<std::size_t, std::size_t>> source(num_dealt, {kNone, kNone});
  std::set<std::int64_t> seen;
  for (std::size_t f = 0; f < shards.size(); ++f) {
    for (std::size_t p = 0; p < shards[f].pairs.size(); ++p) {
      const auto [a, b] = shards[f].pairs[p];
      const std::uint64_t at = shards[f].positions[p];
      if (!seen.insert(pair_id(a, b)).second || source[at].first != kNone) {
        throw Error("pair (" + std::to_string(a) + ", " + std::to_string(b) +
                    ") is in more than one shard file");
      }
      source[at] = {f, p};
      summary.num_matches += shards[f].matches[p].size();
    }
  }
  for (const auto& [f, p] : source) summary.pairs.push_back(shards[f].pairs[p]);
  if (pair_list_digest(summary.pairs) != shards.front().pair_list_digest) {
    throw Error(
        "the shard files' pairs, in their recorded order, are not the list they were "
        "dealt from (pair list digests differ)");
  }
  ColmapDatabase db(o.database_path, ColmapDatabase::Mode::kReadWrite);
  std::optional<detail::TemporaryFile> staging = staging_for(o.database_path, o.verify);
  std::int64_t data_version = 0;
  {
    const ColmapDatabase::ReadTransaction snapshot(db);
    data_version = db.data_version();
    check_shards_fit(db, shards);
    if (staging) db.copy_to(staging->path());
  }
  std::vector<MatchList> results;
  results.reserve(source.size());
  for (const auto& [f, p] : source) results.push_back(std::move(shards[f].matches[p]));
  commit_matches(db, summary.pairs, results, o.verify, staging ? &*staging : nullptr, data_version);
  return summary;
}

}  // namespace featurebooster
