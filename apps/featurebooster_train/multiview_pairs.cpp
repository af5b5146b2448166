#include "multiview_pairs.hpp"

#include <algorithm>
#include <featurebooster/core/error.hpp>
#include <featurebooster/core/matcher.hpp>
#include <featurebooster/core/recipes.hpp>
#include <featurebooster/eval/multiview.hpp>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>

#include "json_output.hpp"
#include "multiview_scene.hpp"
#include "training_pairs.hpp"

namespace featurebooster::train {
namespace {

namespace fs = std::filesystem;

struct Scene {
  MultiviewScene files;
  std::vector<View> views;
  std::vector<DepthLookup> depths;
};

// Refuses a cache folder made with other settings, else records them.
void check_made_with(const fs::path& dir, const nlohmann::json& want) {
  const fs::path record = dir / "made_with.json";
  if (fs::exists(record)) {
    refuse_cache_made_otherwise(dir, nlohmann::json::parse(std::ifstream(record)), want);
  }
  fs::create_directories(dir);
  write_json_file(record.string(), want);
}

View orb_view_of(const Scene& scene, const std::string& png, const ModelConfig& c, int features) {
  return orb_view(cv::imread((fs::path(scene.files.folder) / png).string(), cv::IMREAD_GRAYSCALE),
                  c, features);
}

// COLMAP SIFT of the scene's images (extracted into `db_path` once), as the configuration's
// views; returns the raw SIFT keypoints and descriptors, as the database holds them.
std::pair<std::vector<RowMatrixXf>, std::vector<RowMatrixXu8>> extract_views(
    Scene& scene, const fs::path& db_path, const MultiviewSource& s, const ModelConfig& c) {
  if (!fs::exists(db_path)) {
    std::cerr << "train: colmap feature_extractor on " << scene.files.resized.size()
              << " images of " << scene.files.name << "\n";
    extract_colmap_sift(scene.files.folder, db_path.string(), s.max_features,
                        (db_path.parent_path() / "colmap.log").string());
  }
  const ColmapDatabase db(db_path.string(), ColmapDatabase::Mode::kReadOnly);
  std::map<std::string, ColmapImage> by_name;
  for (const auto& im : db.images()) by_name[im.name] = im;
  std::vector<RowMatrixXf> sift_keypoints;
  std::vector<RowMatrixXu8> sift_descriptors;
  for (const std::string& png : scene.files.resized) {
    const auto it = by_name.find(png);
    if (it == by_name.end()) throw Error("colmap extracted no features for '" + png + "'");
    const DescriptorBlob blob = db.descriptors(it->second.image_id);
    sift_keypoints.push_back(db.keypoints(it->second.image_id));
    sift_descriptors.emplace_back(
        Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols));
    scene.views.push_back(c.feature == "orb" ? orb_view_of(scene, png, c, s.max_features)
                                             : sift_view(db, it->second, c));
  }
  return {std::move(sift_keypoints), std::move(sift_descriptors)};
}

// WORK/multiview-NAME: the resized photographs and their COLMAP SIFT; depth triangulated from
// raw SIFT matches with the known cameras.
Scene load_scene(const fs::path& path, const MultiviewSource& s, const ModelConfig& c,
                 const fs::path& work) {
  const fs::path dir = work / ("multiview-" + path.lexically_normal().filename().string());
  check_made_with(dir, {{"scene", fs::absolute(path).lexically_normal().string()},
                        {"scale", s.scale},
                        {"max_num_features", s.max_features}});
  Scene scene;
  scene.files = resize_multiview_scene(path.string(), s.scale, (dir / "images").string());
  const auto [keypoints, descriptors] = extract_views(scene, dir / "database.db", s, c);
  std::size_t samples = 0;
  for (DepthSamples& d : triangulate_colmap_sift(scene.files.cameras, keypoints, descriptors, {})) {
    samples += d.size();
    const auto shared = std::make_shared<const DepthSamples>(std::move(d));
    scene.depths.emplace_back([shared](double x, double y) { return shared->at(x, y); });
  }
  std::cerr << "train: " << scene.files.name << ": " << samples
            << " triangulated depth samples over " << scene.files.images.size() << " images\n";
  return scene;
}

// A rendered scene's SIFT database holds as many features as it was extracted with: the count
// is recorded beside it, so that a run asking for another is refused rather than given it.
void check_rendered_features(const fs::path& dir, int max_features) {
  const nlohmann::json want = {{"max_num_features", max_features}};
  const fs::path record = dir / "made_with.json";
  if (!fs::exists(dir / "database.db")) {
    write_json_file(record.string(), want);
    return;
  }
  const std::string db = "'" + (dir / "database.db").string() + "'";
  if (!fs::exists(record)) {
    throw Error(db +
                " has no made_with.json beside it (made by an older trainer?): delete it, "
                "or write " +
                want.dump() + " there if it was made so");
  }
  const nlohmann::json had = nlohmann::json::parse(std::ifstream(record));
  if (had != want) {
    throw Error(db + " was extracted with " + had.dump() + ", this run asks for " + want.dump() +
                ": delete it (the scene is kept and extracted again), or use another "
                "--workspace_path");
  }
}

// A rendered scene (write_rendered_scene's layout) with its exact depth maps.
Scene load_rendered_scene(const fs::path& dir, const MultiviewSource& s, const ModelConfig& c) {
  Scene scene;
  scene.files.name = "rendered-" + dir.filename().string();
  scene.files.folder = (dir / "images").string();
  for (const auto& e : fs::directory_iterator(dir / "images")) {
    if (e.path().extension() == ".png") scene.files.images.push_back(e.path().filename());
  }
  std::sort(scene.files.images.begin(), scene.files.images.end());
  scene.files.resized = scene.files.images;
  for (const std::string& name : scene.files.images) {
    scene.files.cameras.push_back(read_strecha_camera((dir / "gt" / (name + ".camera")).string()));
    const cv::Mat d =
        read_depth_map((dir / "depth" / (fs::path(name).stem().string() + ".tiff")).string());
    const auto map = std::make_shared<const DepthMap>(
        d.cols, d.rows, std::vector<float>(d.begin<float>(), d.end<float>()));
    scene.depths.emplace_back([map](double x, double y) { return map->at(x, y); });
  }
  if (c.feature == "orb") {  // exact depth: no SIFT to triangulate
    for (const std::string& png : scene.files.resized)
      scene.views.push_back(orb_view_of(scene, png, c, s.max_features));
  } else {
    check_rendered_features(dir, s.max_features);
    extract_views(scene, dir / "database.db", s, c);
  }
  return scene;
}

}  // namespace

std::vector<fs::path> render_scenes(const MultiviewSource& s, const fs::path& root) {
  const RenderOptions& r = s.render;
  check_made_with(root, {{"seed", s.seed},
                         {"views", r.views},
                         {"width", r.width},
                         {"height", r.height},
                         {"focal_px", r.focal_px},
                         {"textures", s.textures.size()},
                         {"renderer", 1}});
  if (s.textures.empty()) throw Error("rendered scenes need images to paint them with");
  std::vector<fs::path> folders;
  for (int k = 0; k < s.rendered_scenes; ++k) {
    std::ostringstream name;
    name.width(4);
    name.fill('0');
    name << k;
    folders.push_back(root / name.str());
    if (fs::exists(folders.back())) continue;
    std::cerr << "train: rendering scene " << k + 1 << " / " << s.rendered_scenes << "\n";
    std::mt19937_64 rng(s.seed * 1000003ULL + static_cast<std::uint64_t>(k));
    std::vector<cv::Mat> photos;
    for (int t = 0; t < 8; ++t) {
      const std::string& file =
          s.textures[std::uniform_int_distribution<std::size_t>(0, s.textures.size() - 1)(rng)];
      cv::Mat grey = cv::imread(file, cv::IMREAD_GRAYSCALE);
      if (grey.empty()) throw Error("cannot read '" + file + "'");
      const double shrink = 1024.0 / std::max(grey.cols, grey.rows);
      if (shrink < 1.0) cv::resize(grey, grey, cv::Size(), shrink, shrink, cv::INTER_AREA);
      photos.push_back(grey);
    }
    write_rendered_scene(render_scene(photos, rng(), r), folders.back().string());
  }
  return folders;
}

namespace {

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
  if (source.rendered_scenes > 0) {
    const std::size_t before = pairs.train.size();
    for (const fs::path& dir : render_scenes(source, fs::path(work_path) / "rendered")) {
      const Scene scene = load_rendered_scene(dir, source, c);
      add_pairs(scene, indices(0, scene.files.images.size()), source, pairs.train);
    }
    std::cerr << "train: " << pairs.train.size() - before << " rendered training pairs from "
              << source.rendered_scenes << " scenes\n";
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
  const torch::Tensor labels = p.labels.to(torch::kCPU).contiguous();
  const std::int8_t* l = labels.data_ptr<std::int8_t>();
  const auto columns = static_cast<std::size_t>(labels.size(1));
  const JudgedMatches j = judge_matches(
      m, p.first_known, [&](std::uint32_t a, std::uint32_t b) { return l[a * columns + b]; });
  return {j.accuracy(), static_cast<double>(j.correct), static_cast<double>(j.matches)};
}

}  // namespace featurebooster::train
