#include "training_loop.hpp"

#include <malloc.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <featurebooster/core/error.hpp>
#include <featurebooster/core/weights.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <fstream>
#include <iostream>
#include <limits>
#include <optional>
#include <random>
#include <thread>

#include "json_output.hpp"
#include "optimizer_state.hpp"
#include "run_data.hpp"
#include "teacher.hpp"
#include "training_data.hpp"
#include "training_pairs.hpp"
#include "validation.hpp"
#include "warm_start.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

// OpenBLAS's own threads fight LibTorch's (4x slower on 2 cores) and make sums
// order-dependent; present when Debian's OpenBLAS provides libblas.so.3.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace featurebooster::train {
namespace {

torch::Tensor distances(const torch::Tensor& a, const torch::Tensor& b, bool binary) {
  return binary ? fb::binary_distances(a, b) : fb::float_distances(a, b);
}

torch::Tensor labels_of(const Pair& p, double positive_px, double negative_px,
                        const torch::Device& device) {
  if (p.real()) return p.labels.to(torch::kInt32);
  const Eigen::MatrixXi l = fb::homography_labels(p.first.keypoints, p.second.keypoints,
                                                  p.homography, positive_px, negative_px);
  const Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = l;
  return torch::from_blob(const_cast<int*>(r.data()), {r.rows(), r.cols()}, torch::kInt32)
      .to(device, /*non_blocking=*/false, /*copy=*/true);
}

double learning_rate(const TrainOptions& o, int step) {
  if (step < o.warmup) return o.lr * (step + 1) / o.warmup;
  const double progress = static_cast<double>(step - o.warmup) / std::max(1, o.steps - o.warmup);
  return o.lr * 0.5 * (1.0 + std::cos(3.14159265358979323846 * std::min(1.0, progress)));
}

// The relaxed signs' sharpness at `step` (0: straight-through signs); it depends on the step
// alone, so that a resumed run anneals as a whole one.
double sign_sharpness(const TrainOptions& o, int step) {
  if (o.sign_sharpness_start <= 0.0) return 0.0;
  const double end = o.sign_sharpness_end > 0.0 ? o.sign_sharpness_end : o.sign_sharpness_start;
  const double progress = static_cast<double>(step) / std::max(1, o.steps - 1);
  return o.sign_sharpness_start * std::pow(end / o.sign_sharpness_start, std::min(1.0, progress));
}

}  // namespace

void train(const TrainOptions& o) {
  if (o.output_path.empty() && !o.validate_only && o.write_data_bundle.empty()) {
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
  if (o.sign_sharpness_start > 0.0 && !c.binary) {
    throw fb::Error("--sign_sharpness_start needs a binary configuration; '" + c.name +
                    "' is float");
  }
  const torch::Device device = training_device(o.device);
  TrainingData data = training_data(o, c);
  const std::vector<Pair>& train_pairs = data.train;
  const std::vector<Pair>& val_pairs = data.validation;
  const fb::train::MultiviewPairs& real = data.real;
  std::cerr << "train: " << train_pairs.size() << " homography and " << real.train.size()
            << " real training pairs; " << val_pairs.size() << " homography validation pairs"
            << (o.validation_sequences.empty() ? "" : " (from " + o.validation_sequences + ")")
            << ", " << real.validation.size() << " real\n";
  if (!o.write_data_bundle.empty()) {
    const std::uintmax_t bytes = write_data_bundle(o.write_data_bundle, data, c);
    std::cout << "wrote " << o.write_data_bundle << " (" << bytes / 1e6 << " MB)\n";
    return;
  }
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
    throw fb::Error(
        "--init_path takes a .safetensors model (with --validate_only also an "
        "authors' .pth), not '" +
        o.init + "'");
  }
  model->to(device);
  move_to(data, device);
  torch::optim::AdamW optimiser(fb::trainable_parameters(model, o.projection_only),
                                torch::optim::AdamWOptions(o.lr));
  int start = 0;
  // The checkpoint with the best validation MMA@3 so far, kept as WORK/best.safetensors.
  struct Best {
    double mma = -1.0;
    int step = 0;
  } best;
  const fs::path checkpoint = fs::path(o.workspace_path) / "checkpoint.safetensors";
  const fs::path optimiser_state = fs::path(o.workspace_path) / "optimizer.safetensors";
  const fs::path state = fs::path(o.workspace_path) / "state.json";
  if (o.resume && fs::exists(state)) {
    model->import_tensors(fb::read_safetensors(checkpoint.string()).tensors);
    fb::load_optimizer_state(optimiser_state.string(), optimiser, model);
    const nlohmann::json saved = nlohmann::json::parse(std::ifstream(state));
    start = saved["step"].get<int>();
    best = {saved.value("best_validation_mma3", -1.0), saved.value("best_step", 0)};
    std::cerr << "train: resumed at step " << start << '\n';
  }
  std::optional<fb::DistillationTeacher> teacher;
  if (!o.teacher.empty()) {
    teacher.emplace(fb::load_model(o.teacher), c);
    teacher->to(device);
  }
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
    const double sharpness = sign_sharpness(o, step);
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
      const torch::Tensor labels = labels_of(p, o.positive_px, o.negative_px, device);
      // fixed: computed once per pair
      fb::FastApResult& original = (from_real ? real_originals : originals)[index];
      if (!original.ap.defined()) {
        original =
            fb::pair_fastap(distances(p.first.descriptors, p.second.descriptors, input_binary),
                            labels, input_range, o.bins, o.symmetric);
      }
      const torch::Tensor d =
          sharpness > 0.0
              ? fb::relaxed_hamming(model, p.first.geometry, p.first.descriptors, p.second.geometry,
                                    p.second.descriptors, sharpness)
              : distances(model->forward(p.first.geometry, p.first.descriptors),
                          model->forward(p.second.geometry, p.second.descriptors), binary);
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
                << learning_rate(o, step);
      if (sharpness > 0.0) std::cerr << "  sign sharpness " << sharpness;
      std::cerr << "  gradient norm (largest) " << largest_norm << "  "
                << (done - start) * o.batch_size / seconds << " pairs/s\n";
      largest_norm = 0.0;
    }
    if (done % o.validate_every == 0 || done == last) {
      const double mma = validate(true, "step " + std::to_string(done) + " validation MMA@3");
      if (mma > best.mma) {
        best = {mma, done};
        fb::save_model((fs::path(o.workspace_path) / "best.safetensors").string(), c,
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

}  // namespace featurebooster::train
