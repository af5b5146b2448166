#include "run_data.hpp"

#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <iostream>
#include <map>

#include "training_pairs.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace featurebooster::train {
namespace {

// A bundle's real pairs were labelled with its --positive_px and --negative_px; its homography
// pairs are labelled with the run's, so they must be the same.
void refuse_labels_made_otherwise(const std::string& bundle, const nlohmann::json& made_with,
                                  const TrainOptions& o) {
  const nlohmann::json want = {{"positive_px", o.positive_px}, {"negative_px", o.negative_px}};
  const nlohmann::json had = {{"positive_px", made_with.value("positive_px", 0.0)},
                              {"negative_px", made_with.value("negative_px", 0.0)}};
  if (had != want) {
    throw fb::Error("data bundle '" + bundle + "' was labelled with " + had.dump() +
                    ", this run asks for " + want.dump());
  }
}

void append(std::vector<Pair>& to, std::vector<Pair>& from) {
  to.insert(to.end(), std::make_move_iterator(from.begin()), std::make_move_iterator(from.end()));
}

}  // namespace

torch::Device training_device(const std::string& name) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda") {
    if (!torch::cuda::is_available()) {
      throw fb::Error(
          "--device cuda: this LibTorch has no CUDA or sees no GPU (build against a CUDA "
          "LibTorch, see docs/training.md)");
    }
    return torch::kCUDA;
  }
  throw fb::Error("--device is cpu or cuda, not '" + name + "'");
}

void move_to(TrainingData& data, const torch::Device& device) {
  if (device.is_cpu()) return;
  std::map<const void*, torch::Tensor> moved;
  const auto move = [&](torch::Tensor& t) {
    const auto [it, added] = moved.emplace(t.data_ptr(), torch::Tensor());
    if (added) it->second = t.to(device);
    t = it->second;
  };
  for (auto* set : {&data.train, &data.validation, &data.real.train, &data.real.validation}) {
    for (Pair& p : *set) {
      for (View* v : {&p.first, &p.second}) {
        move(v->geometry);
        move(v->descriptors);
      }
    }
  }
  for (Pair& p : data.real.train) move(p.labels);  // validation reads its labels on the CPU
}

TrainingData training_data(const TrainOptions& o, const fb::ModelConfig& c) {
  TrainingData data;
  if (!o.data_bundles.empty()) {
    fs::create_directories(o.workspace_path);  // for checkpoints
    for (const std::string& path : o.data_bundles) {
      TrainingData bundle = read_data_bundle(path, c);
      refuse_labels_made_otherwise(path, bundle.made_with, o);
      std::cerr << "train: data from " << path << ", made with " << bundle.made_with.dump() << '\n';
      append(data.train, bundle.train);
      append(data.validation, bundle.validation);
      append(data.real.train, bundle.real.train);
      append(data.real.validation, bundle.real.validation);
    }
  } else {
    const auto [images, validation] = split_images(o);
    if (!o.validate_only && o.multiview_fraction < 1.0)
      data.train = prepare_homography_pairs(images, o.pairs_per_image, "train", o, c);
    data.validation = o.validation_sequences.empty()
                          ? prepare_homography_pairs(validation, 1, "val", o, c)
                          : sequence_pairs(o, c);
    if (!o.multiview.train_scenes.empty() || !o.multiview.validation_scenes.empty() ||
        (o.multiview.rendered_scenes > 0 && !o.validate_only)) {
      fb::train::MultiviewSource source = o.multiview;
      for (const fs::path& p : images) source.textures.push_back(p.string());
      source.seed = o.seed;
      if (o.validate_only) source.rendered_scenes = 0;
      data.real = fb::train::prepare_multiview(source, c, o.workspace_path);
    }
    std::vector<std::string> held_out;
    for (const fs::path& p : validation) held_out.push_back(p.filename().string());
    const MultiviewSource& m = o.multiview;
    data.made_with = {{"image_path", o.image_path},
                      {"validation_images", held_out},
                      {"seed", o.seed},
                      {"pairs_per_image", o.pairs_per_image},
                      {"warps", warp_settings(o.warps)},
                      {"max_num_features", o.max_num_features},
                      {"validation_sequences", o.validation_sequences},
                      {"positive_px", o.positive_px},
                      {"negative_px", o.negative_px},
                      {"multiview_paths", m.train_scenes},
                      {"multiview_holdout", m.holdout},
                      {"multiview_validation_paths", m.validation_scenes},
                      {"multiview_scale", m.scale},
                      {"rendered_scenes", m.rendered_scenes},
                      {"rendered_views", m.render.views}};
  }
  if (o.validate_only) {
    data.train.clear();
    data.real.train.clear();
  }
  return data;
}

}  // namespace featurebooster::train
