#include "training_pairs.hpp"

#include <algorithm>
#include <featurebooster/colmap/database.hpp>
#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <fstream>
#include <iostream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "eval_features.hpp"
#include "json_output.hpp"
#include "training_data.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace featurebooster::train {
namespace {

// The cached warps are reused by name while their homographies are drawn again from the seed:
// a cache made with another seed or pair count would pair images with the wrong homographies,
// so it is refused. ORB reads the same images; SIFT adds its database and feature count.
constexpr const char* kCacheRecord = "made_with.json";

// Caches made with the default warps (and by older trainers) record none.
void check_or_record_images(const fs::path& dir, int pairs_per_image, unsigned seed,
                            const fb::PairSampling& warps) {
  nlohmann::json want = {{"seed", seed}, {"pairs_per_image", pairs_per_image}};
  if (warp_settings(warps) != warp_settings(fb::PairSampling{}))
    want["warps"] = warp_settings(warps);
  const fs::path record = dir / kCacheRecord;
  if (fs::exists(record)) {
    nlohmann::json had = nlohmann::json::parse(std::ifstream(record));
    had.erase("sift_max_num_features");
    refuse_cache_made_otherwise(dir, had, want);
    return;
  }
  if (fs::exists(dir) && !fs::is_empty(dir)) {
    throw fb::Error("'" + dir.string() + "' has no " + kCacheRecord +
                    " (made by an older trainer?): delete it, or write " + want.dump() +
                    " there if it was made so");
  }
  fs::create_directories(dir);
  write_json_file(record.string(), want);
}

// The SIFT database of a cache, checked against (or, when just made, recorded with) its
// feature count.
void check_or_record_sift_features(const fs::path& dir, int max_num_features, bool made_now) {
  const fs::path record = dir / kCacheRecord;
  nlohmann::json had = nlohmann::json::parse(std::ifstream(record));
  if (made_now) {
    had["sift_max_num_features"] = max_num_features;
    write_json_file(record.string(), had);
    return;
  }
  nlohmann::json want = had;
  want["sift_max_num_features"] = max_num_features;
  refuse_cache_made_otherwise(dir, had, want);
}

}  // namespace

nlohmann::json warp_settings(const fb::PairSampling& s) {
  return {{"scale_range", s.scale_range},
          {"max_rotation_deg", s.max_rotation_deg},
          {"perspective", s.perspective},
          {"photometric", s.photometric},
          {"shading", s.shading}};
}

void refuse_cache_made_otherwise(const fs::path& dir, const nlohmann::json& had,
                                 const nlohmann::json& want) {
  if (had == want) return;
  throw fb::Error("'" + dir.string() + "' was made with " + had.dump() + ", this run asks for " +
                  want.dump() + ": use another --workspace_path, or delete that folder");
}

// Makes (or reuses) the warped pairs and their features: WORK/data/NAME_k_{a,b}.png, H files.
std::vector<Pair> prepare_homography_pairs(const std::vector<fs::path>& images, int pairs_per_image,
                                           const std::string& tag, const TrainOptions& o,
                                           const fb::ModelConfig& c) {
  const fs::path dir = fs::path(o.workspace_path) / ("data-" + tag);
  const fb::PairSampling warps = tag == "train" ? o.warps : fb::PairSampling{};
  check_or_record_images(dir, pairs_per_image, o.seed, warps);
  std::mt19937 rng(o.seed + (tag == "val" ? 7919U : 0U));
  std::vector<std::pair<std::string, Eigen::Matrix3d>> made;
  for (const auto& path : images) {
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw fb::Error("cannot read training image '" + path.string() + "'");
    for (int k = 0; k < pairs_per_image; ++k) {
      const std::string stem = path.stem().string() + "_" + std::to_string(k);
      const fb::WarpedPair p = fb::make_warped_pair(image, warps, rng);
      if (!fs::exists(dir / (stem + "_b.png"))) {
        cv::imwrite((dir / (stem + "_a.png")).string(), p.first);
        cv::imwrite((dir / (stem + "_b.png")).string(), p.second);
      }
      made.emplace_back(stem, p.homography);
    }
  }
  std::vector<Pair> pairs;
  // A crop without features (sky, a blank wall) teaches nothing and has no width to multiply.
  const auto keep = [&pairs](Pair p) {
    if (p.first.keypoints.rows() > 0 && p.second.keypoints.rows() > 0)
      pairs.push_back(std::move(p));
  };
  if (c.feature == "orb") {
    for (const auto& [stem, H] : made) {
      keep(
          {fb::train::orb_view(cv::imread((dir / (stem + "_a.png")).string(), cv::IMREAD_GRAYSCALE),
                               c, o.max_num_features),
           fb::train::orb_view(cv::imread((dir / (stem + "_b.png")).string(), cv::IMREAD_GRAYSCALE),
                               c, o.max_num_features),
           H});
    }
    return pairs;
  }
  const std::string db_path = (dir / "database.db").string();
  if (!fs::exists(db_path)) {
    std::cerr << "train: colmap feature_extractor on " << made.size() * 2 << " " << tag
              << " images\n";
    fb::train::extract_colmap_sift(dir.string(), db_path, o.max_num_features,
                                   (dir / "colmap.log").string());
    check_or_record_sift_features(dir, o.max_num_features, true);
  } else {
    check_or_record_sift_features(dir, o.max_num_features, false);
  }
  const fb::ColmapDatabase db(db_path, fb::ColmapDatabase::Mode::kReadOnly);
  std::map<std::string, fb::ColmapImage> by_name;
  for (const auto& im : db.images()) by_name[im.name] = im;
  for (const auto& [stem, H] : made) {
    keep({fb::train::sift_view(db, by_name.at(stem + "_a.png"), c),
          fb::train::sift_view(db, by_name.at(stem + "_b.png"), c), H});
  }
  return pairs;
}

// The pairs (1, k) of HPatches-layout sequences with the features eval_hpatches gives them by
// default (its SiftCache and eval_network_input(), no feature cap), so that validation MMA@3 is
// eval_hpatches's MMA@3.
std::vector<Pair> sequence_pairs(const TrainOptions& o, const fb::ModelConfig& c) {
  const std::vector<fb::HpatchesSequence> sequences =
      fb::read_hpatches_sequences(o.validation_sequences);
  std::cerr << "train: features of the sequences in " << o.validation_sequences << "\n";
  SiftCache sift(extraction_options(ExtractionCli{}));
  const auto view_of = [&](const fb::HpatchesSequence& s, std::size_t k) {
    const EvalNetworkInput in = eval_network_input(s.path, s.images[k], c, sift);
    return feature_view(in.geometry, in.keypoints, in.raw_descriptors, c);
  };
  std::vector<Pair> pairs;
  for (const auto& s : sequences) {
    if (c.feature != "orb") sift.extract(s.path, s.images);
    const View reference = view_of(s, 0);
    for (std::size_t k = 1; k < s.images.size(); ++k)
      pairs.push_back({reference, view_of(s, k), s.homographies[k - 1]});
  }
  return pairs;
}

// Descriptors of the first views, up to 20000 rows: what --init raw studies to place its carrier.
fb::RowMatrixXf descriptor_sample(const std::vector<Pair>& pairs) {
  std::vector<torch::Tensor> parts;
  std::int64_t rows = 0;
  for (const Pair& p : pairs) {
    if (rows >= 20000) break;
    parts.push_back(p.first.descriptors);
    rows += p.first.descriptors.size(0);
  }
  if (parts.empty()) return {};
  const torch::Tensor all = torch::cat(parts).contiguous();
  return Eigen::Map<const fb::RowMatrixXf>(all.data_ptr<float>(), all.size(0), all.size(1));
}

std::vector<fs::path> image_files(const std::string& dir) {
  std::vector<fs::path> images;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string ext = e.path().extension().string();
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".JPG")
      images.push_back(e.path());
  }
  std::sort(images.begin(), images.end());
  return images;
}

// The training images and the held-out tenth (by seed), recorded in WORK/split.json.
std::pair<std::vector<fs::path>, std::vector<fs::path>> split_images(const TrainOptions& o) {
  std::vector<fs::path> images = image_files(o.image_path);
  if (images.size() < 2) throw fb::Error("'" + o.image_path + "' needs at least two images");
  std::shuffle(images.begin(), images.end(), std::mt19937(o.seed));
  const auto held_out = std::max<std::size_t>(
      1, static_cast<std::size_t>(o.validation_fraction * static_cast<double>(images.size())));
  const std::vector<fs::path> validation(images.end() - static_cast<std::ptrdiff_t>(held_out),
                                         images.end());
  images.resize(images.size() - held_out);
  fs::create_directories(o.workspace_path);
  std::vector<std::string> held_out_names;
  held_out_names.reserve(validation.size());
  for (const auto& p : validation) held_out_names.push_back(p.filename().string());
  write_json_file((fs::path(o.workspace_path) / "split.json").string(),
                  {{"validation", held_out_names}});
  return {images, validation};
}

// HPatches layout (v_NAME/1.png .. 6.png, H_1_k) of the held-out images, for eval_hpatches.
void write_sequences(const TrainOptions& o) {
  const std::vector<fs::path> validation = split_images(o).second;
  std::mt19937 rng(o.seed + 104729U);
  for (const auto& path : validation) {
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw fb::Error("cannot read '" + path.string() + "'");
    const fb::WarpedSequence q = fb::make_warped_sequence(image, 5, fb::PairSampling{}, rng);
    const fs::path dir = fs::path(o.sequences_path) / ("v_" + path.stem().string());
    fs::create_directories(dir);
    cv::imwrite((dir / "1.png").string(), q.reference);
    for (std::size_t k = 0; k < q.targets.size(); ++k) {
      cv::imwrite((dir / (std::to_string(k + 2) + ".png")).string(), q.targets[k]);
      std::ofstream h(dir / ("H_1_" + std::to_string(k + 2)));
      h.precision(17);
      h << q.homographies[k] << '\n';
    }
  }
  std::cout << "wrote " << validation.size() << " sequences to " << o.sequences_path << '\n';
}

void write_rendered_scenes(const TrainOptions& o) {
  if (o.multiview.rendered_scenes < 1)
    throw fb::Error("--write_rendered_scenes_path needs --rendered_scenes of 1 or more");
  MultiviewSource source = o.multiview;
  for (const fs::path& p : image_files(o.image_path)) source.textures.push_back(p.string());
  if (source.textures.empty()) throw fb::Error("'" + o.image_path + "' has no images to paint");
  source.seed = o.seed;
  const std::vector<fs::path> scenes = render_scenes(source, o.rendered_scenes_path);
  std::cout << "wrote " << scenes.size() << " rendered scenes of " << source.render.views
            << " views, painted with " << source.textures.size() << " images, to "
            << o.rendered_scenes_path << '\n';
}

}  // namespace featurebooster::train
