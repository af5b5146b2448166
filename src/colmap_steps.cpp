#include "featurebooster/colmap_steps.hpp"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>

#include "featurebooster/booster.hpp"
#include "featurebooster/error.hpp"
#include "featurebooster/geometry.hpp"
#include "file_io.hpp"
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

struct ImageJob {
  ColmapImage image;
  RowMatrixXf keypoints;
  DescriptorBlob original;
  DescriptorBlob boosted;
};

void boost_in_place(const std::string& path, const BoostDatabaseOptions& o, const Booster& booster,
                    BoostDatabaseSummary& summary) {
  ColmapDatabase db(path, ColmapDatabase::Mode::kReadWrite);
  if (db.is_boosted()) {
    const DescriptorState s = db.descriptor_state();
    throw Error("'" + o.database_path + "' is already boosted (" + s.model + ", " + s.kind +
                "); run `colmap_boost restore` first");
  }
  const ModelConfig& c = booster.config();
  ColmapDatabase::Transaction transaction(db);
  const std::vector<ColmapImage> images = db.images();
  const int threads = detail::resolve_threads(o.num_threads);
  const std::size_t batch = static_cast<std::size_t>(threads) * 2;
  for (std::size_t start = 0; start < images.size(); start += batch) {
    std::vector<ImageJob> jobs;
    for (std::size_t i = start; i < std::min(images.size(), start + batch); ++i) {
      ImageJob job{
          images[i], db.keypoints(images[i].image_id), db.descriptors(images[i].image_id), {}};
      if (job.original.rows == 0 && job.keypoints.rows() == 0) continue;
      if (job.original.cols != c.descriptor_dim || job.original.rows != job.keypoints.rows()) {
        throw Error("image '" + job.image.name + "': " + std::to_string(job.keypoints.rows()) +
                    " keypoints and " + std::to_string(job.original.rows) + " x " +
                    std::to_string(job.original.cols) + " descriptors; model '" + c.name +
                    "' needs " + std::to_string(c.descriptor_dim) + "-byte SIFT descriptors");
      }
      jobs.push_back(std::move(job));
    }
    detail::parallel_for(jobs.size(), threads, [&](std::size_t j) {
      ImageJob& job = jobs[j];
      const RowMatrixXf geometry =
          geometry_from_colmap(job.keypoints, job.image.width, job.image.height);
      job.boosted = boosted_blob(booster.boost(geometry, sift_from_uint8(blob_to_u8(job.original))),
                                 c.binary);
    });
    for (const ImageJob& job : jobs) {
      db.save_original_descriptors(job.image.image_id, job.original);
      db.write_descriptors(job.image.image_id, job.boosted);
      summary.num_keypoints += static_cast<std::size_t>(job.keypoints.rows());
      ++summary.num_images;
      if (o.fail_after_images > 0 && summary.num_images >= o.fail_after_images) {
        throw Error("failing on purpose after " + std::to_string(summary.num_images) + " images");
      }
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
  if (c.descriptor_input != DescriptorInput::kL2Normalized || c.descriptor_dim != 128 ||
      c.geometry != GeometryInput::kXYScaleOrientation) {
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
    // Work on a temporary copy, renamed only when complete: no half-written output.
    const std::string tmp = o.output_database_path + ".tmp-featurebooster";
    fs::remove(tmp);
    try {
      copy_database(o.database_path, tmp);
      boost_in_place(tmp, o, booster, summary);
      fs::rename(tmp, o.output_database_path);
    } catch (...) {
      fs::remove(tmp);
      throw;
    }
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
                                        const std::string& raw_feature) {
  MatchableDescriptors d;
  if (state.kind == "binary") {
    if (blob.cols * 8 != state.width) throw Error("binary descriptors of unexpected width");
    d.binary = true;
    d.bits = blob_to_u8(blob);
  } else if (state.kind == "float32") {
    if (blob.cols != static_cast<std::int64_t>(state.width) * 4) {
      throw Error("float descriptors of unexpected width");
    }
    d.floats.resize(blob.rows, state.width);
    if (!blob.data.empty()) std::memcpy(d.floats.data(), blob.data.data(), blob.data.size());
  } else if (raw_feature == "rootsift") {
    d.floats = rootsift_from_uint8(blob_to_u8(blob));
  } else if (raw_feature == "sift") {
    d.floats = sift_from_uint8(blob_to_u8(blob));
  } else {
    throw Error("unknown raw feature '" + raw_feature + "' (sift or rootsift)");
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

std::vector<std::pair<image_t, image_t>> read_pairs(const std::string& path,
                                                    const std::vector<ColmapImage>& images) {
  std::map<std::string, image_t> ids;
  for (const auto& im : images) ids[im.name] = im.image_id;
  std::ifstream in(path);
  if (!in) throw Error("cannot read match list '" + path + "'");
  std::vector<std::pair<image_t, image_t>> pairs;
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
    pairs.emplace_back(ids[a], ids[b]);
  }
  return pairs;
}

}  // namespace

MatchDatabaseSummary match_database(const MatchDatabaseOptions& o) {
  ColmapDatabase db(o.database_path, ColmapDatabase::Mode::kReadWrite);
  const DescriptorState state = db.descriptor_state();
  const std::vector<ColmapImage> images = db.images();
  MatchDatabaseSummary summary;
  if (o.match_type == "exhaustive") {
    for (std::size_t i = 0; i < images.size(); ++i) {
      for (std::size_t j = i + 1; j < images.size(); ++j) {
        summary.pairs.emplace_back(images[i].image_id, images[j].image_id);
      }
    }
  } else if (o.match_type == "pairs") {
    summary.pairs = read_pairs(o.match_list_path, images);
  } else {
    throw Error("unknown match type '" + o.match_type + "' (exhaustive or pairs)");
  }

  std::map<image_t, MatchableDescriptors> descriptors;
  for (const auto& [a, b] : summary.pairs) {
    for (image_t id : {a, b}) {
      if (descriptors.count(id) == 0) {
        descriptors[id] = decode_descriptors(db.descriptors(id), state, o.raw_feature);
      }
    }
  }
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
    const MatchableDescriptors& d1 = descriptors.at(summary.pairs[p].first);
    const MatchableDescriptors& d2 = descriptors.at(summary.pairs[p].second);
    results[p] = summary.binary ? match_binary(d1.bits, d2.bits, summary.options)
                                : match_float(d1.floats, d2.floats, summary.options);
    const std::size_t finished = ++done;
    if (o.progress && (finished % 64 == 0 || finished == summary.pairs.size())) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      o.progress(finished, summary.pairs.size());
    }
  });
  summary.seconds = seconds_since(start);

  ColmapDatabase::Transaction transaction(db);
  for (std::size_t p = 0; p < summary.pairs.size(); ++p) {
    const auto [a, b] = summary.pairs[p];
    db.delete_matches_and_geometries(a, b);
    db.write_matches(a, b, results[p]);
    summary.num_matches += results[p].size();
  }
  transaction.commit();
  return summary;
}

}  // namespace featurebooster
