#include "torch_baseline.hpp"

#include <dlfcn.h>

#include <filesystem>

std::unique_ptr<TorchBaseline> load_torch_baseline(const featurebooster::ModelConfig& config,
                                                   const featurebooster::TensorMap& tensors,
                                                   int threads, std::string& why) {
  std::string path = FEATUREBOOSTER_TORCH_MODULE_INSTALLED;
  if (!std::filesystem::exists(path)) path = FEATUREBOOSTER_TORCH_MODULE_BUILD;
  if (path.empty() || !std::filesystem::exists(path)) {
    why = "this build has no LibTorch module (LibTorch was not found when it was configured)";
    return nullptr;
  }
  // Kept loaded for the life of the process: LibTorch does not support being unloaded.
  void* module = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (module == nullptr) {
    why = std::string("cannot load ") + path + ": " + dlerror();
    return nullptr;
  }
  auto make = reinterpret_cast<MakeTorchBaseline>(dlsym(module, kMakeTorchBaselineSymbol));
  if (make == nullptr) {
    why = path + " lacks " + kMakeTorchBaselineSymbol;
    return nullptr;
  }
  return std::unique_ptr<TorchBaseline>(make(config, tensors, threads));
}
