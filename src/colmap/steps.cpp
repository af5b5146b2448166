#include "featurebooster/colmap/steps.hpp"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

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
  summary.state = {c.binary ? "binary" : "float32", c.name, c.output_dim};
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
    d.floats = sift_from_uint8(blob_to_u8(blob));
  }
  return d;
}

MatchOptions default_match_options(const DescriptorState& state, const std::string& raw_feature) {
  const MatchDefaults defaults = state.model.empty() ? registry_feature_match(raw_feature)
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

// What match_database reads, all from one snapshot of the database.
struct MatchInput {
  DescriptorState state;
  ImagePairs pairs;
  std::map<image_t, MatchableDescriptors> descriptors;
  std::int64_t data_version = 0;
};

MatchInput read_match_input(const ColmapDatabase& db, const MatchDatabaseOptions& o,
                            MatchDatabaseSummary& summary, detail::TemporaryFile* staging) {
  const ColmapDatabase::ReadTransaction snapshot(db);
  MatchInput in;
  in.data_version = db.data_version();
  in.state = db.descriptor_state();
  const std::vector<ColmapImage> images = db.images();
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
  if (staging != nullptr) db.copy_to(staging->path());
  return in;
}

void check_unchanged(const ColmapDatabase& db, const MatchInput& in) {
  if (db.data_version() != in.data_version) {
    throw Error("'" + db.path() +
                "' was changed by another process while matching; nothing was written (run "
                "match again)");
  }
}

void write_matches(ColmapDatabase& db, const ImagePairs& pairs,
                   const std::vector<MatchList>& results) {
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    db.delete_matches_and_geometries(pairs[p].first, pairs[p].second);
    db.write_matches(pairs[p].first, pairs[p].second, results[p]);
  }
}

}  // namespace

MatchDatabaseSummary match_database(const MatchDatabaseOptions& o) {
  ColmapDatabase db(o.database_path, ColmapDatabase::Mode::kReadWrite);
  MatchDatabaseSummary summary;
  // Verification runs on a staging copy, so a failed verification leaves the database as it was.
  std::optional<detail::TemporaryFile> staging;
  if (o.verify) staging.emplace(o.database_path + ".staging");
  MatchInput in = read_match_input(db, o, summary, staging ? &*staging : nullptr);
  summary.pairs = in.pairs;
  const DescriptorState& state = in.state;
  summary.options = default_match_options(state, o.raw_feature);
  // A ratio of 1 or more, or a negative distance, switches that test off.
  if (o.max_ratio) {
    summary.options.max_ratio = *o.max_ratio >= 1.0 ? std::nullopt : o.max_ratio;
  }
  if (o.max_distance) {
    summary.options.max_distance = *o.max_distance < 0.0 ? std::nullopt : o.max_distance;
  }
  summary.options.cross_check = o.cross_check;
  summary.binary = state.kind == "binary";

  std::vector<MatchList> results(summary.pairs.size());
  std::atomic<std::size_t> done{0};
  std::mutex progress_mutex;
  const auto start = Clock::now();
  detail::parallel_for(summary.pairs.size(), o.num_threads, [&](std::size_t p) {
    const MatchableDescriptors& d1 = in.descriptors.at(summary.pairs[p].first);
    const MatchableDescriptors& d2 = in.descriptors.at(summary.pairs[p].second);
    results[p] = match_descriptors(d1, d2, summary.options);
    const std::size_t finished = ++done;
    if (o.progress && (finished % 64 == 0 || finished == summary.pairs.size())) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      o.progress(finished, summary.pairs.size());
    }
  });
  summary.seconds = seconds_since(start);
  for (const MatchList& m : results) summary.num_matches += m.size();

  if (staging) {
    {
      ColmapDatabase copy(staging->path(), ColmapDatabase::Mode::kReadWrite);
      ColmapDatabase::Transaction transaction(copy);
      write_matches(copy, summary.pairs, results);
      transaction.commit();
    }
    o.verify(staging->path(), summary.pairs);
    db.replace_pairs_from(staging->path(), summary.pairs, [&] { check_unchanged(db, in); });
  } else {
    ColmapDatabase::Transaction transaction(db);
    check_unchanged(db, in);
    write_matches(db, summary.pairs, results);
    transaction.commit();
  }
  return summary;
}

}  // namespace featurebooster
