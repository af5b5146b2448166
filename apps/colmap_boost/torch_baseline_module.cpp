// The LibTorch baseline module (see torch_baseline.hpp); built when LibTorch is found.
#include <torch/torch.h>

#include "torch_baseline.hpp"
#include "torch_model.hpp"

// Debian's LibTorch multiplies through OpenBLAS, whose own thread pool ignores
// torch::set_num_threads; both get the benchmark's thread count.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace {

class LibTorchBaseline : public TorchBaseline {
 public:
  LibTorchBaseline(const featurebooster::ModelConfig& config,
                   const featurebooster::TensorMap& tensors, int threads)
      : model_(config) {
    torch::set_num_threads(threads);
    if (openblas_set_num_threads != nullptr) openblas_set_num_threads(threads);
    model_->import_tensors(tensors);
    model_->eval();
  }
  featurebooster::RowMatrixXf boost(const featurebooster::RowMatrixXf& geometry,
                                    const featurebooster::RowMatrixXf& descriptors) override {
    const c10::InferenceMode inference;
    const auto view = [](const featurebooster::RowMatrixXf& m) {
      return torch::from_blob(const_cast<float*>(m.data()), {m.rows(), m.cols()});
    };
    const torch::Tensor out = model_->forward(view(geometry), view(descriptors)).contiguous();
    return Eigen::Map<const featurebooster::RowMatrixXf>(out.data_ptr<float>(), out.size(0),
                                                         out.size(1));
  }

 private:
  featurebooster::TorchBooster model_;
};

}  // namespace

extern "C" __attribute__((visibility("default"))) TorchBaseline* featurebooster_make_torch_baseline(
    const featurebooster::ModelConfig& config, const featurebooster::TensorMap& tensors,
    int threads) {
  return new LibTorchBaseline(config, tensors, threads);
}
