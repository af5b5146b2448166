#pragma once
// What the trainer is asked to do: its command line (main.cpp) as one struct.
#include <string>
#include <vector>

#include "fastap.hpp"
#include "multiview_pairs.hpp"
#include "training_data.hpp"

namespace featurebooster::train {

struct TrainOptions {
  std::string image_path, workspace_path, output_path;
  std::string model_config = "SIFT+Boost-F";
  int steps = 2000, batch_size = 16, warmup = 500, pairs_per_image = 4, max_num_features = 2048;
  int validate_every = 200, num_threads = 0;
  int bins = 10;         // FastAP histogram bins (the paper's 10)
  int stop_at_step = 0;  // 0: run to --steps
  PairSampling warps;    // the training pairs' homographies and light; validation's are default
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
  // > 0: a binary model trains on annealed_binary_distances(), the sharpness rising
  // geometrically from the start to the end over the steps; 0: straight-through signs
  double sign_sharpness_start = 0.0, sign_sharpness_end = 0.0;
  // raw / sqrt: raw_descriptor_start() of the descriptor / its square root; random:
  // random_weights(); a .safetensors path: fine-tune it, or
  // for a binary configuration a float model of the same trunk (binary_start_from_float())
  std::string init = "raw";
  std::string sequences_path;        // set: write the held-out images as HPatches sequences, exit
  std::string validation_sequences;  // set: validate on these sequences' pairs (1, k) instead
  MultiviewSource multiview;         // real pairs, see prepare_multiview()
  double multiview_fraction = 0.5;   // of each batch, when there are real pairs
  bool validate_only = false;        // print the validation of --init and exit
  std::vector<std::string> data_bundles;  // set: train on these (data_bundle.hpp)
  std::string write_data_bundle;          // set: write the prepared data here as a bundle, exit
  std::string rendered_scenes_path;       // set: render scenes painted with every image here, exit
  std::string device = "cpu";             // where LibTorch trains: cpu, or cuda (CUDA LibTorch)
  BoostTerm boost_term = BoostTerm::kPerQuery;
};

}  // namespace featurebooster::train
