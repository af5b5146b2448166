#pragma once

#include <torch/torch.h>

#include <string>

#include "torch_model.hpp"

namespace featurebooster {

// AdamW's moments and step counts, saved by parameter name in safetensors: a resumed run
// continues exactly where it stopped (LibTorch's own archive keys state by memory address).
void save_optimizer_state(const std::string& path, torch::optim::AdamW& optimiser,
                          TorchBooster& model);
void load_optimizer_state(const std::string& path, torch::optim::AdamW& optimiser,
                          TorchBooster& model);

}  // namespace featurebooster
