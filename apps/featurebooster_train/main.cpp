// featurebooster_train: trains a booster for SIFT (COLMAP's, through the real colmap), ORB
// (OpenCV) or a user's configuration of them, on homography pairs made from any image folder
// and on real pairs of photographs with known cameras (multiview_pairs.hpp). This file is its
// command line; the data, the loop and the validation have files of their own.
#include <CLI/CLI.hpp>
#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <iostream>
#include <map>

#include "cli_options.hpp"
#include "train_options.hpp"
#include "training_loop.hpp"
#include "training_pairs.hpp"

namespace fb = featurebooster;
using fb::train::TrainOptions;

namespace {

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
  app.add_option("--image_path", o.image_path,
                 "Folder of training images (required unless --data_bundle_path)")
      ->check(CLI::ExistingDirectory);
  add_renamed_option(&app, "--workspace_path", "--work_path", o.workspace_path,
                     "Cache of pairs and features, checkpoints (required unless "
                     "--write_rendered_scenes_path)",
                     false);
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
  add_switch(&app, "--symmetric", o.symmetric,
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
  // The training warps: a number in a range each, its default shown.
  const auto warp_option = [&app](const char* name, double& value, double max, const char* help) {
    app.add_option(name, value, help)->capture_default_str()->check(CLI::Range(0.0, max));
  };
  warp_option("--warp_scale_range", o.warps.scale_range, 0.9,
              "Training warps scale by 1 +- this (validation's keep the default)");
  warp_option("--warp_rotation_deg", o.warps.max_rotation_deg, 180.0,
              "Training warps rotate by up to this many degrees");
  warp_option("--warp_perspective", o.warps.perspective, 0.005,
              "Training warps' projective part (per pixel)");
  warp_option("--photometric", o.warps.photometric, 3.0,
              "Strength of each training view's contrast, brightness, gamma, blur and noise "
              "change (0: none)");
  warp_option("--shading", o.warps.shading, 1.0,
              "Strength of light that varies across each training view: a smooth gain and soft "
              "shadows (0: none)");
  app.add_option("--validation_fraction", o.validation_fraction, "Images held out")
      ->capture_default_str();
  app.add_option("--validate_every", o.validate_every, "Steps between validations and checkpoints")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "Seed: the same seed gives the same run")->capture_default_str();
  add_num_threads_option(&app, o.num_threads);
  app.add_option("--stop_at_step", o.stop_at_step,
                 "Stop (with a checkpoint) at this step; --resume continues the same schedule");
  CLI::Option* init =
      app.add_option("--init", o.init,
                     "Start: raw (the raw descriptor, see warm_start.hpp), sqrt (its square root: "
                     "RootSIFT for SIFT) or random weights; a model to start from is --init_path")
          ->capture_default_str();
  std::string init_path;
  app.add_option("--init_path", init_path,
                 "Start from this .safetensors model of the same configuration (fine-tuning), or "
                 "for a binary configuration from a float model of the same trunk (its output's "
                 "sign random projections); with --validate_only also an authors' .pth")
      ->excludes(init);
  add_renamed_option(&app, "--teacher_path", "--teacher", o.teacher,
                     "A trained model of the same features (e.g. a float one for a binary "
                     "configuration) whose distances --distill_weight asks this one to reproduce",
                     false);
  add_softmax_term(app, "distill", o.distill_weight, o.distill_temperature,
                   "the term matching each keypoint's softmax over the other image's keypoints "
                   "to the teacher's, both ways (0: off)");
  add_switch(&app, "--train_only_projection", o.projection_only,
             "Freeze everything but the final projection (e.g. to learn a binary model's "
             "hash of a trained float trunk)");
  app.add_option("--sign_sharpness_start", o.sign_sharpness_start,
                 "Binary configurations: train on signs relaxed to tanh(s * z / rms(z)), s rising "
                 "geometrically from this to --sign_sharpness_end over the steps, instead of "
                 "straight-through signs (0: off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--sign_sharpness_end", o.sign_sharpness_end,
                 "The relaxed signs' sharpness at the last step (default: the start's)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  add_renamed_option(&app, "--write_sequences_path", "--write_sequences", o.sequences_path,
                     "Write the held-out images as HPatches sequences here and exit", false);
  add_renamed_option(&app, "--validation_sequences_path", "--validation_sequences",
                     o.validation_sequences,
                     "Validate on the pairs (1, k) of these HPatches-layout sequences (e.g. what "
                     "--write_sequences_path wrote from the held-out images), with eval_hpatches's "
                     "features: the validation MMA@3 is then eval_hpatches's",
                     false)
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
  add_switch(&app, "--validate_only", o.validate_only,
             "Print the validation of the raw descriptors and of the start (--init or "
             "--init_path) and exit");
  add_switch(&app, "--resume", o.resume, "Continue from WORK/checkpoint.safetensors");
  app.add_option("--device", o.device,
                 "Where to train: cpu, or cuda when the trainer was built against a CUDA LibTorch "
                 "(docs/training.md)")
      ->capture_default_str()
      ->check(CLI::IsMember({"cpu", "cuda"}));
  CLI::Option* bundle =
      app.add_option("--data_bundle_path", o.data_bundles,
                     "Train and validate on this data bundle (what --write_data_bundle_path wrote: "
                     "no images, scenes or COLMAP needed) instead of --image_path and the scenes; "
                     "repeated: on all their pairs together (bundles made at different sizes or "
                     "feature counts)")
          ->check(CLI::ExistingFile);
  // The bundle holds the data: the options that make data would be ignored, so they are refused.
  for (const char* makes_data :
       {"--image_path", "--pairs_per_image", "--max_num_features", "--validation_fraction",
        "--warp_scale_range", "--warp_rotation_deg", "--warp_perspective", "--photometric",
        "--shading", "--validation_sequences_path", "--validation_sequences",
        "--write_sequences_path", "--write_sequences", "--multiview_path", "--multiview_holdout",
        "--multiview_validation_path", "--multiview_scale", "--rendered_scenes",
        "--rendered_views"})
    bundle->excludes(app.get_option(makes_data));
  app.add_option("--write_data_bundle_path", o.write_data_bundle,
                 "Prepare the data as for training (pairs, features, labels), write it here as "
                 "one compact file (a .fbdata bundle, for --data_bundle_path) and exit")
      ->excludes(bundle);
  app.add_option("--write_rendered_scenes_path", o.rendered_scenes_path,
                 "Render --rendered_scenes scenes of --rendered_views views, painted with every "
                 "image of --image_path (the seed draws them), into this folder (NNNN/images, "
                 "gt in Strecha's camera format, depth) and exit: scenes with known cameras for "
                 "run_benchmark.py --gt_path, e.g. painted with photographs never trained on")
      ->excludes(bundle);
  return run_command_line(app, argc, argv, [&] {
    if (o.image_path.empty() && o.data_bundles.empty())
      throw fb::Error("--image_path is required (or --data_bundle_path)");
    if (o.workspace_path.empty() && o.rendered_scenes_path.empty())
      throw fb::Error("--workspace_path is required");
    if (o.negative_px < o.positive_px)
      throw fb::Error("--negative_px must be at least --positive_px");
    if (o.teacher.empty() != (o.distill_weight == 0.0))
      throw fb::Error("--teacher_path and --distill_weight go together");
    if (!init_path.empty()) {
      o.init = init_path;
    } else if (o.init != "raw" && o.init != "sqrt" && o.init != "random") {
      if (!std::filesystem::exists(o.init)) {
        throw fb::Error(
            "--init is raw, sqrt or random (a model to start from goes in "
            "--init_path), not '" +
            o.init + "'");
      }
      std::cerr << "note: --init with a model file is deprecated (it goes in 0.3); use "
                   "--init_path\n";
    }
    o.multiview.max_features = o.max_num_features;
    o.multiview.positive_px = o.positive_px;
    o.multiview.negative_px = o.negative_px;
    if (!o.rendered_scenes_path.empty()) {
      fb::train::write_rendered_scenes(o);
    } else if (o.sequences_path.empty()) {
      fb::train::train(o);
    } else {
      fb::train::write_sequences(o);
    }
  });
}
