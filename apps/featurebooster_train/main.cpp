// featurebooster_train: trains a booster for SIFT (COLMAP's, through the real colmap), ORB
// (OpenCV) or a user's configuration of them, on homography pairs made from any image folder
// and on real pairs of photographs with known cameras (multiview_pairs.hpp).
#include <malloc.h>
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <featurebooster/colmap_database.hpp>
#include <featurebooster/evaluation.hpp>
#include <featurebooster/featurebooster.hpp>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <random>

#include "../colmap_boost/colmap_runner.hpp"
#include "../colmap_boost/json_output.hpp"
#include "fastap.hpp"
#include "multiview_pairs.hpp"
#include "optimizer_state.hpp"
#include "teacher.hpp"
#include "torch_model.hpp"
#include "training_data.hpp"
#include "views.hpp"
#include "warm_start.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

// OpenBLAS's own threads fight LibTorch's (4x slower on 2 cores) and make sums
// order-dependent; present when Debian's OpenBLAS provides libblas.so.3.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace {

struct TrainOptions {
  std::string image_path, work_path, output_path;
  std::string model_config = "SIFT+Boost-F";
  int steps = 2000, batch_size = 16, warmup = 500, pairs_per_image = 4, max_num_features = 2048;
  int validate_every = 200, num_threads = 0;
  int bins = 10;         // FastAP histogram bins (the paper's 10)
  int stop_at_step = 0;  // 0: run to --steps
  double lr = 1e-3, lambda = 10.0, validation_fraction = 0.1;
  double positive_px = 3.0;     // the paper's: a reprojection error below this is a positive
  double negative_px = 15.0;    // the paper's: errors between the two are ignored
  bool symmetric = false;       // queries from both images of a pair, not only the first
  double clip_grad_norm = 0.0;  // > 0: gradients rescaled to at most this norm per step
  double unmatched_weight = 0.0, unmatched_margin = 0.5;            // see unmatched_penalty()
  double matching_weight = 0.0, matching_temperature = 0.02;        // see matching_nce()
  std::string teacher;                                              // see DistillationTeacher
  double distill_weight = 0.0, distill_temperature = 0.02;          // see distillation_kl()
  double precision_weight = 0.0, precision_temperature = 0.02;      // see mutual_precision_loss()
  double false_match_weight = 0.0, false_match_temperature = 0.02;  // mutual_false_matches()
  unsigned seed = 0;
  bool resume = false;
  bool projection_only = false;  // only final_proj learns
  // raw / sqrt: raw_descriptor_start() of the descriptor / its square root; random:
  // random_weights(); a .safetensors path: fine-tune it, or
  // for a binary configuration a float model of the same trunk (binary_start_from_float())
  std::string init = "raw";
  std::string sequences_path;        // set: write the held-out images as HPatches sequences, exit
  std::string validation_sequences;  // set: validate on these sequences' pairs (1, k) instead
  fb::train::MultiviewSource multiview;  // real pairs, see prepare_multiview()
  double multiview_fraction = 0.5;       // of each batch, when there are real pairs
  bool validate_only = false;            // print the validation of --init and exit
  fb::BoostTerm boost_term = fb::BoostTerm::kPerQuery;
};

using fb::train::Pair;
using fb::train::View;

// The cached warps are reused by name while their homographies are drawn again from the seed:
// a cache made with another seed or pair count would pair images with the wrong homographies,
// so it is refused. ORB reads the same images; SIFT adds its database and feature count.
constexpr const char* kCacheRecord = "made_with.json";

void refuse_unless_same(const fs::path& dir, const nlohmann::json& had,
                        const nlohmann::json& want) {
  if (had == want) return;
  throw fb::Error("'" + dir.string() + "' was made with " + had.dump() + ", this run asks for " +
                  want.dump() + ": use another --work_path, or delete that folder");
}

void check_or_record_images(const fs::path& dir, int pairs_per_image, unsigned seed) {
  const nlohmann::json want = {{"seed", seed}, {"pairs_per_image", pairs_per_image}};
  const fs::path record = dir / kCacheRecord;
  if (fs::exists(record)) {
    nlohmann::json had = nlohmann::json::parse(std::ifstream(record));
    had.erase("sift_max_num_features");
    refuse_unless_same(dir, had, want);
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
  refuse_unless_same(dir, had, want);
}

// Makes (or reuses) the warped pairs and their features: WORK/data/NAME_k_{a,b}.png, H files.
std::vector<Pair> prepare(const std::vector<fs::path>& images, int pairs_per_image,
                          const std::string& tag, const TrainOptions& o, const fb::ModelConfig& c) {
  const fs::path dir = fs::path(o.work_path) / ("data-" + tag);
  check_or_record_images(dir, pairs_per_image, o.seed);
  std::mt19937 rng(o.seed + (tag == "val" ? 7919U : 0U));
  std::vector<std::pair<std::string, Eigen::Matrix3d>> made;
  for (const auto& path : images) {
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw fb::Error("cannot read training image '" + path.string() + "'");
    for (int k = 0; k < pairs_per_image; ++k) {
      const std::string stem = path.stem().string() + "_" + std::to_string(k);
      const fb::WarpedPair p = fb::make_warped_pair(image, fb::PairSampling{}, rng);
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
// default (featurebooster::default_eval_sift_args() with no feature cap, or
// featurebooster::kDefaultEvalOrbFeatures ORB features), so that validation MMA@3 is
// eval_hpatches's MMA@3. SIFT is extracted into a scratch database, removed afterwards.
std::vector<Pair> sequence_pairs(const TrainOptions& o, const fb::ModelConfig& c) {
  const std::vector<fb::HpatchesSequence> sequences =
      fb::read_hpatches_sequences(o.validation_sequences);
  std::vector<Pair> pairs;
  const auto image_of = [](const fb::HpatchesSequence& s, std::size_t k) {
    const fs::path path = fs::path(s.path) / s.images[k];
    cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw fb::Error("cannot read '" + path.string() + "'");
    return image;
  };
  if (c.feature == "orb") {
    for (const auto& s : sequences) {
      const View reference = fb::train::orb_view(image_of(s, 0), c, fb::kDefaultEvalOrbFeatures);
      for (std::size_t k = 1; k < s.images.size(); ++k)
        pairs.push_back({reference,
                         fb::train::orb_view(image_of(s, k), c, fb::kDefaultEvalOrbFeatures),
                         s.homographies[k - 1]});
    }
    return pairs;
  }
  const fs::path scratch = fs::path(o.work_path) / "data-sequences.tmp";
  fs::remove_all(scratch);
  fs::create_directories(scratch);
  const std::string db_path = (scratch / "database.db").string();
  std::cerr << "train: colmap feature_extractor on the sequences in " << o.validation_sequences
            << "\n";
  fb::train::extract_colmap_sift(o.validation_sequences, db_path, 0,
                                 (scratch / "colmap.log").string());
  {
    const fb::ColmapDatabase db(db_path, fb::ColmapDatabase::Mode::kReadOnly);
    std::map<std::string, fb::ColmapImage> by_name;
    for (const auto& im : db.images()) by_name[im.name] = im;
    const auto view_of = [&](const fb::HpatchesSequence& s, std::size_t k) {
      const std::string name =
          (fs::relative(s.path, o.validation_sequences) / s.images[k]).generic_string();
      const auto it = by_name.find(name);
      if (it == by_name.end()) throw fb::Error("colmap extracted no features for '" + name + "'");
      return fb::train::sift_view(db, it->second, c);
    };
    for (const auto& s : sequences) {
      const View reference = view_of(s, 0);
      for (std::size_t k = 1; k < s.images.size(); ++k)
        pairs.push_back({reference, view_of(s, k), s.homographies[k - 1]});
    }
  }
  fs::remove_all(scratch);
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

torch::Tensor distances(const torch::Tensor& a, const torch::Tensor& b, bool binary) {
  return binary ? fb::binary_distances(a, b) : fb::float_distances(a, b);
}

torch::Tensor labels_of(const Pair& p, double positive_px, double negative_px) {
  if (p.real()) return p.labels.to(torch::kInt32);
  const Eigen::MatrixXi l = fb::homography_labels(p.first.keypoints, p.second.keypoints,
                                                  p.homography, positive_px, negative_px);
  const Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = l;
  return torch::from_blob(const_cast<int*>(r.data()), {r.rows(), r.cols()}, torch::kInt32).clone();
}

// The model's outputs (or, not boosted, the raw descriptors) of one view.
fb::RowMatrixXf outputs_of(fb::TorchBooster& model, const View& v, bool boosted) {
  torch::Tensor out = boosted ? model->forward(v.geometry, v.descriptors) : v.descriptors;
  out = out.contiguous();
  return Eigen::Map<const fb::RowMatrixXf>(out.data_ptr<float>(), out.size(0), out.size(1));
}

// Mean matching accuracy at 3 px with mutual nearest neighbours, as eval_hpatches measures it.
double validation_mma3(const std::vector<Pair>& pairs, fb::TorchBooster& model, bool boosted) {
  torch::NoGradGuard no_grad;
  const fb::ModelConfig& c = model->config();
  fb::MatchOptions mutual;
  mutual.cross_check = true;
  double sum = 0.0;
  for (const Pair& p : pairs) {
    // A view without features (a blank image of a sequence) has no matches: accuracy 0, as
    // eval_hpatches counts it.
    if (p.first.keypoints.rows() == 0 || p.second.keypoints.rows() == 0) continue;
    const auto describe = [&](const View& v) { return outputs_of(model, v, boosted); };
    const fb::RowMatrixXf a = describe(p.first), b = describe(p.second);
    const bool binary =
        boosted ? c.binary : c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne;
    const fb::MatchList m = binary ? fb::match_binary(fb::pack_signs(a), fb::pack_signs(b), mutual)
                                   : fb::match_float(a, b, mutual);
    sum += fb::match_accuracy(p.first.keypoints, p.second.keypoints, m, p.homography, {3.0})[0];
  }
  return pairs.empty() ? 0.0 : sum / static_cast<double>(pairs.size());
}

// Matching accuracy of mutual nearest neighbours on real pairs (see labelled_accuracy()),
// averaged over the pairs.
fb::train::LabelledAccuracy real_validation(const std::vector<Pair>& pairs, fb::TorchBooster& model,
                                            bool boosted) {
  torch::NoGradGuard no_grad;
  const fb::ModelConfig& c = model->config();
  fb::train::LabelledAccuracy mean;
  for (const Pair& p : pairs) {
    const auto describe = [&](const View& v) { return outputs_of(model, v, boosted); };
    const bool binary =
        boosted ? c.binary : c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne;
    const auto r = fb::train::labelled_accuracy(p, describe(p.first), describe(p.second), binary);
    mean.mma += r.mma;
    mean.correct_per_pair += r.correct_per_pair;
    mean.matches_per_pair += r.matches_per_pair;
  }
  if (!pairs.empty()) {
    const auto n = static_cast<double>(pairs.size());
    mean = {mean.mma / n, mean.correct_per_pair / n, mean.matches_per_pair / n};
  }
  return mean;
}

std::string summary(const fb::train::LabelledAccuracy& a) {
  return "MMA@3 " + std::to_string(a.mma) + ", correct " + std::to_string(a.correct_per_pair) +
         " of " + std::to_string(a.matches_per_pair) + " matches per pair";
}

double learning_rate(const TrainOptions& o, int step) {
  if (step < o.warmup) return o.lr * (step + 1) / o.warmup;
  const double progress = static_cast<double>(step - o.warmup) / std::max(1, o.steps - o.warmup);
  return o.lr * 0.5 * (1.0 + std::cos(3.14159265358979323846 * std::min(1.0, progress)));
}

// The training images and the held-out tenth (by seed), recorded in WORK/split.json.
std::pair<std::vector<fs::path>, std::vector<fs::path>> split_images(const TrainOptions& o) {
  std::vector<fs::path> images;
  for (const auto& e : fs::directory_iterator(o.image_path)) {
    const std::string ext = e.path().extension().string();
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".JPG")
      images.push_back(e.path());
  }
  std::sort(images.begin(), images.end());
  if (images.size() < 2) throw fb::Error("'" + o.image_path + "' needs at least two images");
  std::shuffle(images.begin(), images.end(), std::mt19937(o.seed));
  const auto held_out = std::max<std::size_t>(
      1, static_cast<std::size_t>(o.validation_fraction * static_cast<double>(images.size())));
  const std::vector<fs::path> validation(images.end() - static_cast<std::ptrdiff_t>(held_out),
                                         images.end());
  images.resize(images.size() - held_out);
  fs::create_directories(o.work_path);
  std::vector<std::string> held_out_names;
  held_out_names.reserve(validation.size());
  for (const auto& p : validation) held_out_names.push_back(p.filename().string());
  write_json_file((fs::path(o.work_path) / "split.json").string(),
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

void train(const TrainOptions& o) {
  if (o.output_path.empty() && !o.validate_only) {
    throw fb::Error("--output_path is required to train");
  }
  torch::manual_seed(o.seed);
  if (openblas_set_num_threads != nullptr) openblas_set_num_threads(1);
  // Every pair allocates and frees tensors of N x M floats (megabytes). glibc hands such blocks
  // back to the kernel at once, and each step then page-faults them in again: keeping them in
  // the heap made real pairs of 1024 keypoints train 1.65x faster.
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_TOP_PAD, 256 << 20);
  const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  torch::set_num_threads(o.num_threads > 0 ? std::min(o.num_threads, cores) : cores);
  // A model file validated alone brings its own configuration (an authors' .pth its recipe).
  const bool init_is_model = o.init != "raw" && o.init != "sqrt" && o.init != "random";
  const fb::ModelConfig c = o.validate_only && init_is_model ? fb::load_model(o.init).config
                                                             : fb::resolve_config(o.model_config);
  if (c.feature != "sift" && c.feature != "orb")
    throw fb::Error("the trainer extracts sift or orb; '" + c.name + "' needs " + c.feature);
  const auto [images, validation] = split_images(o);
  const std::vector<Pair> train_pairs = o.validate_only || o.multiview_fraction >= 1.0
                                            ? std::vector<Pair>{}
                                            : prepare(images, o.pairs_per_image, "train", o, c);
  const std::vector<Pair> val_pairs =
      o.validation_sequences.empty() ? prepare(validation, 1, "val", o, c) : sequence_pairs(o, c);
  fb::train::MultiviewPairs real;
  if (!o.multiview.train_scenes.empty() || !o.multiview.validation_scenes.empty() ||
      (o.multiview.rendered_scenes > 0 && !o.validate_only)) {
    fb::train::MultiviewSource source = o.multiview;
    for (const fs::path& p : images) source.textures.push_back(p.string());
    source.seed = o.seed;
    if (o.validate_only) source.rendered_scenes = 0;
    real = fb::train::prepare_multiview(source, c, o.work_path);
  }
  if (o.validate_only) real.train.clear();
  std::cerr << "train: " << train_pairs.size() << " homography and " << real.train.size()
            << " real training pairs; " << val_pairs.size() << " homography validation pairs"
            << (o.validation_sequences.empty() ? "" : " (from " + o.validation_sequences + ")")
            << ", " << real.validation.size() << " real\n";
  if (!o.validate_only && train_pairs.empty() && real.train.empty())
    throw fb::Error("no training pairs");

  fb::TorchBooster model(c);
  if (o.init == "raw" || o.init == "sqrt") {
    model->import_tensors(fb::raw_descriptor_start(
        c, o.seed, descriptor_sample(train_pairs.empty() ? real.train : train_pairs),
        o.init == "raw" ? fb::RawMapping::kIdentity : fb::RawMapping::kSquareRoot));
  } else if (o.init == "random") {
    model->import_tensors(fb::random_weights(c, o.seed));
  } else if (fs::path(o.init).extension() == ".safetensors" ||
             (o.validate_only && fs::path(o.init).extension() == ".pth")) {
    const fb::LoadedModel start = fb::load_model(o.init);
    if (c.binary && !start.config.binary) {
      model->import_tensors(fb::binary_start_from_float(c, start.config, start.tensors, o.seed));
    } else {
      model->import_tensors(start.tensors);  // shapes checked there
    }
  } else {
    throw fb::Error("--init is raw, sqrt, random or a .safetensors model to fine-tune, not '" +
                    o.init + "'");
  }
  torch::optim::AdamW optimiser(fb::trainable_parameters(model, o.projection_only),
                                torch::optim::AdamWOptions(o.lr));
  int start = 0;
  // The checkpoint with the best validation MMA@3 so far, kept as WORK/best.safetensors.
  struct Best {
    double mma = -1.0;
    int step = 0;
  } best;
  const fs::path checkpoint = fs::path(o.work_path) / "checkpoint.safetensors";
  const fs::path optimiser_state = fs::path(o.work_path) / "optimizer.safetensors";
  const fs::path state = fs::path(o.work_path) / "state.json";
  if (o.resume && fs::exists(state)) {
    model->import_tensors(fb::read_safetensors(checkpoint.string()).tensors);
    fb::load_optimizer_state(optimiser_state.string(), optimiser, model);
    const nlohmann::json saved = nlohmann::json::parse(std::ifstream(state));
    start = saved["step"].get<int>();
    best = {saved.value("best_validation_mma3", -1.0), saved.value("best_step", 0)};
    std::cerr << "train: resumed at step " << start << '\n';
  }
  std::optional<fb::DistillationTeacher> teacher;
  if (!o.teacher.empty()) teacher.emplace(fb::load_model(o.teacher), c);
  const bool binary = c.binary;
  const bool input_binary = c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne;
  // What selects the best checkpoint: the homography validation's MMA@3, averaged with the
  // real pairs' where there are any.
  const auto validate = [&](bool boosted, const std::string& what) {
    const double mma = validation_mma3(val_pairs, model, boosted);
    std::cerr << "train: " << what << " " << mma;
    if (real.validation.empty()) {
      std::cerr << '\n';
      return mma;
    }
    const fb::train::LabelledAccuracy r = real_validation(real.validation, model, boosted);
    std::cerr << "; real pairs " << summary(r) << '\n';
    return (mma + r.mma) / 2.0;
  };
  validate(false, "validation MMA@3 of the raw descriptors");
  validate(true, "validation MMA@3 at the start");
  if (o.validate_only) return;
  std::vector<fb::FastApResult> originals(train_pairs.size()), real_originals(real.train.size());
  const auto t0 = std::chrono::steady_clock::now();
  const int last = o.stop_at_step > 0 ? std::min(o.stop_at_step, o.steps) : o.steps;
  double largest_norm = 0.0;
  // The distances' range: Hamming up to the bit count, 2 - 2 d.d' of unit vectors up to 4.
  const double input_range = input_binary ? c.descriptor_dim : 4.0;
  const double output_range = binary ? c.output_dim : 4.0;
  for (int step = start; step < last; ++step) {
    for (auto& group : optimiser.param_groups())
      static_cast<torch::optim::AdamWOptions&>(group.options()).lr(learning_rate(o, step));
    // The pairs of a step depend only on (seed, step): a resumed run sees what a whole one would.
    std::mt19937 pick(o.seed * 1000003U + static_cast<unsigned>(step));
    optimiser.zero_grad();
    double step_loss = 0.0;
    for (int b = 0; b < o.batch_size; ++b) {
      // Real pairs with probability --multiview_fraction (drawn only when there are any, so
      // that homography-only runs repeat earlier ones).
      const bool from_real =
          !real.train.empty() &&
          (train_pairs.empty() || std::bernoulli_distribution(o.multiview_fraction)(pick));
      const std::vector<Pair>& pool = from_real ? real.train : train_pairs;
      const std::size_t index =
          std::uniform_int_distribution<std::size_t>(0, pool.size() - 1)(pick);
      const Pair& p = pool[index];
      const torch::Tensor labels = labels_of(p, o.positive_px, o.negative_px);
      // fixed: computed once per pair
      fb::FastApResult& original = (from_real ? real_originals : originals)[index];
      if (!original.ap.defined()) {
        original =
            fb::pair_fastap(distances(p.first.descriptors, p.second.descriptors, input_binary),
                            labels, input_range, o.bins, o.symmetric);
      }
      const torch::Tensor a = model->forward(p.first.geometry, p.first.descriptors);
      const torch::Tensor bb = model->forward(p.second.geometry, p.second.descriptors);
      const torch::Tensor d = distances(a, bb, binary);
      const auto boosted = fb::pair_fastap(d, labels, output_range, o.bins, o.symmetric);
      torch::Tensor loss = fb::booster_loss(boosted, original, o.lambda, o.boost_term);
      if (o.unmatched_weight > 0.0) {
        loss = loss + o.unmatched_weight *
                          fb::unmatched_penalty(d, labels, o.unmatched_margin, o.symmetric);
      }
      if (o.matching_weight > 0.0) {
        loss = loss + o.matching_weight *
                          fb::matching_nce(d, labels, output_range, o.matching_temperature);
      }
      if (o.precision_weight > 0.0) {
        loss = loss + o.precision_weight * fb::mutual_precision_loss(d, labels, output_range,
                                                                     o.precision_temperature);
      }
      if (o.false_match_weight > 0.0) {
        loss = loss + o.false_match_weight * fb::mutual_false_matches(d, labels, output_range,
                                                                      o.false_match_temperature);
      }
      if (teacher) {
        const torch::Tensor t = teacher->distances(p.first.geometry, p.first.descriptors,
                                                   p.second.geometry, p.second.descriptors);
        loss = loss +
               o.distill_weight * fb::distillation_kl(d, t, output_range, o.distill_temperature);
      }
      loss = loss / o.batch_size;
      loss.backward();
      step_loss += loss.item<double>();
    }
    // The whole gradient's norm, reported (largest since the last line) and optionally clipped:
    // one degenerate pair can otherwise undo hundreds of steps.
    const double norm = torch::nn::utils::clip_grad_norm_(
        model->parameters(),
        o.clip_grad_norm > 0.0 ? o.clip_grad_norm : std::numeric_limits<double>::infinity());
    largest_norm = std::max(largest_norm, norm);
    optimiser.step();
    const int done = step + 1;
    if (done % 10 == 0 || done == o.steps) {
      const double seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::cerr << "train: step " << done << " / " << o.steps << "  loss " << step_loss << "  lr "
                << learning_rate(o, step) << "  gradient norm (largest) " << largest_norm << "  "
                << (done - start) * o.batch_size / seconds << " pairs/s\n";
      largest_norm = 0.0;
    }
    if (done % o.validate_every == 0 || done == last) {
      const double mma = validate(true, "step " + std::to_string(done) + " validation MMA@3");
      if (mma > best.mma) {
        best = {mma, done};
        fb::save_model((fs::path(o.work_path) / "best.safetensors").string(), c,
                       model->export_tensors());
      }
      fb::save_model(checkpoint.string(), c, model->export_tensors());
      fb::save_optimizer_state(optimiser_state.string(), optimiser, model);
      write_json_file(state.string(), {{"step", done},
                                       {"seed", o.seed},
                                       {"best_validation_mma3", best.mma},
                                       {"best_step", best.step}});
    }
  }
  fb::save_model(o.output_path, c, model->export_tensors());
  std::cout << "wrote " << o.output_path << '\n';
}

// --NAME_weight and --NAME_temperature of a loss term over softmaxes of the other image's
// keypoints (see matching_nce(), mutual_precision_loss(), mutual_false_matches() and
// distillation_kl()).
void add_softmax_term(CLI::App& app, const std::string& name, double& weight, double& temperature,
                      const std::string& what) {
  app.add_option("--" + name + "_weight", weight, "Weight of " + what)
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--" + name + "_temperature", temperature,
                 "Its softmax temperature, as a fraction of the largest distance")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "featurebooster_train: train a FeatureBooster network on homography pairs of an image "
      "folder and real pairs of scenes with known cameras"};
  TrainOptions o;
  app.add_option("--image_path", o.image_path, "Folder of training images")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--work_path", o.work_path, "Cache of pairs and features, checkpoints")
      ->required();
  app.add_option("--output_path", o.output_path, "The trained .safetensors (needed to train)");
  app.add_option("--model_config", o.model_config, "Registry name or JSON configuration")
      ->capture_default_str();
  app.add_option("--steps", o.steps, "Optimiser steps")->capture_default_str();
  app.add_option("--batch_size", o.batch_size, "Pairs per step (accumulated)")
      ->capture_default_str();
  app.add_option("--lr", o.lr, "AdamW learning rate")->capture_default_str();
  app.add_option("--warmup", o.warmup, "Linear warm-up steps, then cosine decay")
      ->capture_default_str();
  app.add_option("--lambda", o.lambda, "Weight of the boost term")->capture_default_str();
  app.add_option("--boost_term", o.boost_term,
                 "query: the paper's AP(original) / AP(boosted) per query; pair: of the pair's "
                 "mean APs (hard real pairs make per-query ratios of hundreds)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, fb::BoostTerm>{
          {"query", fb::BoostTerm::kPerQuery}, {"pair", fb::BoostTerm::kPair}}))
      ->default_str("query");
  app.add_option("--bins", o.bins, "FastAP histogram bins")
      ->capture_default_str()
      ->check(CLI::Range(2, 1000));
  app.add_option("--positive_px", o.positive_px,
                 "Reprojection error (px) below which a keypoint pair is a positive")
      ->capture_default_str()
      ->check(CLI::Range(0.5, 1000.0));
  app.add_option("--negative_px", o.negative_px,
                 "Reprojection error (px) above which a keypoint pair is a negative; between "
                 "--positive_px and this it is ignored")
      ->capture_default_str()
      ->check(CLI::Range(0.5, 1000.0));
  app.add_flag("--symmetric", o.symmetric,
               "Queries from both images of each pair (default: the first image's, as the paper)");
  app.add_option("--clip_grad_norm", o.clip_grad_norm,
                 "Rescale each step's gradient to at most this norm (0: no clipping)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--unmatched_weight", o.unmatched_weight,
                 "Weight of the term pushing keypoints without a correspondence away from their "
                 "nearest neighbour (0: off, the paper's loss)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--unmatched_margin", o.unmatched_margin,
                 "Distance below which that term pushes (float: 2 - 2 d.d'; binary: bits)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  add_softmax_term(app, "matching", o.matching_weight, o.matching_temperature,
                   "the term asking each keypoint's correspondences to be nearer than every "
                   "other keypoint of the other image, as mutual nearest-neighbour matching does "
                   "(0: off, the paper's loss)");
  add_softmax_term(app, "precision", o.precision_weight, o.precision_temperature,
                   "the term asking for correct mutual nearest-neighbour matches rather than more "
                   "of them: 1 - the dual softmax's share on the correspondences (0: off)");
  add_softmax_term(app, "false_match", o.false_match_weight, o.false_match_temperature,
                   "the term against false mutual nearest-neighbour matches alone: the dual "
                   "softmax's mass on non-correspondences per keypoint (0: off)");
  app.add_option("--pairs_per_image", o.pairs_per_image, "Warped pairs made from each image")
      ->capture_default_str();
  app.add_option("--max_num_features", o.max_num_features, "Features per image")
      ->capture_default_str();
  app.add_option("--validation_fraction", o.validation_fraction, "Images held out")
      ->capture_default_str();
  app.add_option("--validate_every", o.validate_every, "Steps between validations and checkpoints")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "Seed: the same seed gives the same run")->capture_default_str();
  app.add_option("--num_threads", o.num_threads, "Threads (0: one per core; capped at the cores)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--stop_at_step", o.stop_at_step,
                 "Stop (with a checkpoint) at this step; --resume continues the same schedule");
  app.add_option("--init", o.init,
                 "Start: raw (the raw descriptor, see warm_start.hpp), sqrt (its square root: "
                 "RootSIFT for SIFT), random weights, a "
                 ".safetensors model of the same configuration to fine-tune, or for a binary "
                 "configuration a float model of the same trunk (its output's sign random "
                 "projections)")
      ->capture_default_str();
  app.add_option("--teacher", o.teacher,
                 "A trained model of the same features (e.g. a float one for a binary "
                 "configuration) whose distances --distill_weight asks this one to reproduce");
  add_softmax_term(app, "distill", o.distill_weight, o.distill_temperature,
                   "the term matching each keypoint's softmax over the other image's keypoints "
                   "to the teacher's, both ways (0: off)");
  app.add_flag("--train_only_projection", o.projection_only,
               "Freeze everything but the final projection (e.g. to learn a binary model's "
               "hash of a trained float trunk)");
  app.add_option("--write_sequences", o.sequences_path,
                 "Write the held-out images as HPatches sequences here and exit");
  app.add_option("--validation_sequences", o.validation_sequences,
                 "Validate on the pairs (1, k) of these HPatches-layout sequences (e.g. what "
                 "--write_sequences wrote from the held-out images), with eval_hpatches's "
                 "features: the validation MMA@3 is then eval_hpatches's")
      ->check(CLI::ExistingDirectory);
  app.add_option("--multiview_path", o.multiview.train_scenes,
                 "Real pairs for training: a scene folder with images/ and gt/*.camera (Strecha's "
                 "format, as in ../shared/data/multiview-gt); repeatable")
      ->check(CLI::ExistingDirectory);
  app.add_option("--multiview_holdout", o.multiview.holdout,
                 "The last images (by name) of each --multiview_path scene validate instead")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--multiview_validation_path", o.multiview.validation_scenes,
                 "A scene whose every pair validates (never trained on); repeatable")
      ->check(CLI::ExistingDirectory);
  app.add_option("--multiview_scale", o.multiview.scale,
                 "The scenes' images are resized by this before extraction")
      ->capture_default_str()
      ->check(CLI::Range(0.05, 1.0));
  app.add_option("--rendered_scenes", o.multiview.rendered_scenes,
                 "Rendered scenes (boxes, cylinders and walls painted with the training images, "
                 "under changing light, with exact depth) whose pairs join the real training "
                 "pairs; made once in WORK/rendered")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--rendered_views", o.multiview.render.views, "Views of each rendered scene")
      ->capture_default_str()
      ->check(CLI::Range(2, 64));
  app.add_option("--multiview_fraction", o.multiview_fraction,
                 "Share of each batch drawn from the real and rendered pairs (1: those only)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--validate_only", o.validate_only,
               "Print the validation of the raw descriptors and of --init (a .safetensors or "
               "an authors' .pth) and exit");
  app.add_flag("--resume", o.resume, "Continue from WORK/checkpoint.safetensors");
  try {
    app.parse(argc, argv);
    if (o.negative_px < o.positive_px)
      throw fb::Error("--negative_px must be at least --positive_px");
    if (o.teacher.empty() != (o.distill_weight == 0.0))
      throw fb::Error("--teacher and --distill_weight go together");
    o.multiview.max_features = o.max_num_features;
    o.multiview.positive_px = o.positive_px;
    o.multiview.negative_px = o.negative_px;
    if (o.sequences_path.empty()) {
      train(o);
    } else {
      write_sequences(o);
    }
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << '\n';
    return 1;
  }
  return 0;
}
