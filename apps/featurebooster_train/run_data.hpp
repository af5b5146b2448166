#pragma once
// Where a run's data comes from (the images and scenes, or a data bundle) and where it trains.
#include <torch/torch.h>

#include <string>

#include "data_bundle.hpp"
#include "train_options.hpp"

namespace featurebooster::train {

// The device --device names; refused when this LibTorch cannot use it.
torch::Device training_device(const std::string& name);
// The run's pairs: read from the --data_bundle_path files (all their pairs together), or made
// (and cached in the work folder) from --image_path and the scenes, with the settings that made
// them. --validate_only keeps only the validation pairs.
TrainingData training_data(const TrainOptions& o, const ModelConfig& c);
// Moves every pair's network inputs, and the real training pairs' labels, to `device`; views
// shared by pairs stay shared. Validation reads real pairs' labels on the CPU.
void move_to(TrainingData& data, const torch::Device& device);

}  // namespace featurebooster::train
