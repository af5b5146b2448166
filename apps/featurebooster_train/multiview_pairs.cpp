#include "multiview_pairs.hpp"

#include <algorithm>
#include <featurebooster/error.hpp>
#include <featurebooster/geometry.hpp>
#include <featurebooster/matcher.hpp>
#include <featurebooster/multiview.hpp>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <opencv2/imgcodecs.hpp>

#include "../colmap_boost/json_output.hpp"
#include "../colmap_boost/multiview_scene.hpp"

namespace featurebooster::train {
namespace {

namespace fs = std::filesystem;

struct Scene {
  MultiviewScene files;
  std::vector<View> views;
  std::vector<DepthSamples> depths;
};

// WORK/multiview-NAME: the resized images and their COLMAP SIFT; refused when made with other
// settings.
Scene load_scene(const fs::path& path, const MultiviewSource& s, const ModelConfig& c,
                 const fs::path& work) {
  const fs::path dir = work / ("multiview-" + path.lexically_normal().filename().string());
  const nlohmann::json want = {{"scene", fs::absolute(path).lexically_normal().string()},
                               {"scale", s.scale},
                               {"max_num_features", s.max_features}};
  const fs::path record = dir / "made_with.json";
  if (fs::exists(record)) {
    const nlohmann::json had = nlohmann::json::parse(std::ifstream(record));
    if (had != want) {
      throw Error("'" + dir.string() + "' was made with " + had.dump() + ", this run asks for " +
                  want.dump() + ": use another --work_path, or delete that folder");
    }
  }
  Scene scene;
  scene.files = resize_multiview_scene(path.string(), s.scale, (dir / "images").string());
  write_json_file(record.string(), want);
  const fs::path db_path = dir / "database.db";
  if (!fs::exists(db_path)) {
    std::cerr << "train: colmap feature_extractor on " << scene.files.images.size() << " images of "
              << scene.files.name << "\n";
    extract_colmap_sift(scene.files.folder, db_path.string(), s.max_features,
                        (dir / "colmap.log").string());
  }
  const ColmapDatabase db(db_path.string(), ColmapDatabase::Mode::kReadOnly);
  std::map<std::string, ColmapImage> by_name;
  for (const auto& im : db.images()) by_name[im.name] = im;
  std::vector<RowMatrixXf> sift_keypoints, sift_descriptors;
  for (const std::string& png : scene.files.resized) {
    const auto it = by_name.find(png);
    if (it == by_name.end()) throw Error("colmap extracted no features for '" + png + "'");
    const DescriptorBlob blob = db.descriptors(it->second.image_id);
    sift_keypoints.emplace_back(db.keypoints(it->second.image_id).leftCols(2).array() - 0.5F);
    sift_descriptors.push_back(
        sift_from_uint8(Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols)));
    scene.views.push_back(c.feature == "orb"
                              ? orb_view(cv::imread((fs::path(scene.files.folder) / png).string(),
                                                    cv::IMREAD_GRAYSCALE),
                                         c, s.max_features)
                              : sift_view(db, it->second, c));
  }
  scene.depths = triangulate_depths(scene.files.cameras, sift_keypoints, sift_descriptors, {});
  std::size_t samples = 0;
  for (const auto& d : scene.depths) samples += d.size();
  std::cerr << "train: " << scene.files.name << ": " << samples
            << " triangulated depth samples over " << scene.files.images.size() << " images\n";
  return scene;
}

// Every pair (i < j) of the images `use` selects, with enough labelled correspondences.
void add_pairs(const Scene& scene, const std::vector<std::size_t>& use, const MultiviewSource& s,
               std::vector<Pair>& out) {
  LabelOptions o;
  o.positive_px = s.positive_px;
  o.negative_px = s.negative_px;
  for (std::size_t u = 0; u < use.size(); ++u) {
    for (std::size_t v = u + 1; v < use.size(); ++v) {
      const std::size_t i = use[u];
      const std::size_t j = use[v];
      Pair p{scene.views[i], scene.views[j]};
      if (p.first.keypoints.rows() == 0 || p.second.keypoints.rows() == 0) continue;
      const Eigen::MatrixXi l = multiview_labels(
          scene.files.cameras[i], p.first.keypoints, scene.depths[i], scene.files.cameras[j],
          p.second.keypoints, scene.depths[j], o, &p.first_known);
      if (num_rows_with_positive(l) < static_cast<std::size_t>(s.min_positives)) continue;
      const Eigen::Matrix<std::int8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r =
          l.cast<std::int8_t>();
      p.labels =
          torch::from_blob(const_cast<std::int8_t*>(r.data()), {r.rows(), r.cols()}, torch::kInt8)
              .clone();
      out.push_back(std::move(p));
    }
  }
}

std::vector<std::size_t> indices(std::size_t from, std::size_t to) {
  std::vector<std::size_t> v;
  for (std::size_t i = from; i < to; ++i) v.push_back(i);
  return v;
}

}  // namespace

MultiviewPairs prepare_multiview(const MultiviewSource& source, const ModelConfig& c,
                                 const std::string& work_path) {
  MultiviewPairs pairs;
  for (const std::string& path : source.train_scenes) {
    const Scene scene = load_scene(path, source, c, work_path);
    const std::vector<std::string>& names = scene.files.images;
    const std::size_t n = names.size();
    const std::size_t held = std::min<std::size_t>(static_cast<std::size_t>(source.holdout), n);
    const std::size_t before = pairs.train.size();
    add_pairs(scene, indices(0, n - held), source, pairs.train);
    add_pairs(scene, indices(n - held, n), source, pairs.validation);
    std::cerr << "train: " << scene.files.name << ": " << pairs.train.size() - before
              << " real training pairs; images "
              << (held > 0 ? names[n - held] + " to " + names.back() : "none")
              << " held out for validation\n";
  }
  for (const std::string& path : source.validation_scenes) {
    const Scene scene = load_scene(path, source, c, work_path);
    const std::size_t before = pairs.validation.size();
    add_pairs(scene, indices(0, scene.files.images.size()), source, pairs.validation);
    std::cerr << "train: " << scene.files.name << ": " << pairs.validation.size() - before
              << " real validation pairs\n";
  }
  return pairs;
}

LabelledAccuracy labelled_accuracy(const Pair& p, const RowMatrixXf& first,
                                   const RowMatrixXf& second, bool binary) {
  MatchOptions mutual;
  mutual.cross_check = true;
  const MatchList m = binary ? match_binary(pack_signs(first), pack_signs(second), mutual)
                             : match_float(first, second, mutual);
  const torch::Tensor labels = p.labels.contiguous();
  const std::int8_t* l = labels.data_ptr<std::int8_t>();
  const auto columns = static_cast<std::size_t>(labels.size(1));
  const JudgedMatches j = judge_matches(
      m, p.first_known, [&](std::uint32_t a, std::uint32_t b) { return l[a * columns + b]; });
  return {j.accuracy(), static_cast<double>(j.correct), static_cast<double>(j.matches)};
}

}  // namespace featurebooster::train
