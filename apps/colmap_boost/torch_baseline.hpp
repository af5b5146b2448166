#pragma once

#include <featurebooster/core/config.hpp>
#include <featurebooster/core/types.hpp>
#include <featurebooster/core/weights.hpp>
#include <memory>

// The LibTorch baseline of `bench --backend libtorch`: the same weights through the trainer's
// LibTorch model. It lives in a module loaded only for that backend, so colmap_boost neither
// links LibTorch nor pays its start-up time otherwise.
class TorchBaseline {
 public:
  virtual ~TorchBaseline() = default;
  virtual featurebooster::RowMatrixXf boost(const featurebooster::RowMatrixXf& geometry,
                                            const featurebooster::RowMatrixXf& descriptors) = 0;
};

// The module's one entry point (extern "C" for dlsym).
using MakeTorchBaseline = TorchBaseline* (*)(const featurebooster::ModelConfig& config,
                                             const featurebooster::TensorMap& tensors, int threads);
constexpr const char* kMakeTorchBaselineSymbol = "featurebooster_make_torch_baseline";

// Loads the module (installed, else the build tree's); null with `why` set when it is absent.
std::unique_ptr<TorchBaseline> load_torch_baseline(const featurebooster::ModelConfig& config,
                                                   const featurebooster::TensorMap& tensors,
                                                   int threads, std::string& why);
