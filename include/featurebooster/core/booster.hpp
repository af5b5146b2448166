#pragma once

#include <memory>
#include <string>
#include <vector>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/types.hpp"
#include "featurebooster/core/weights.hpp"

namespace cv {
class KeyPoint;
class Mat;
template <typename T>
class Size_;
using Size = Size_<int>;
}  // namespace cv

namespace featurebooster {

class Network;
namespace fast {
class FastNetwork;
}

// Which engine runs the network. All give the reference's outputs within their tolerance:
// fast (float32 SIMD kernels, chosen for this CPU at run time) within 1e-4; bf16 and int8
// (reduced-precision weights and products) within their measured quality cost.
enum class Backend { kReference, kFast, kBFloat16, kInt8 };
std::string backend_name(Backend backend);       // "reference", "fast", "bf16", "int8"
Backend parse_backend(const std::string& name);  // throws Error for another name
// The SIMD target the fast engine uses on this CPU: "avx512", "avx2" or "generic"
// (FEATUREBOOSTER_ISA=generic|avx2 forces a lower one).
std::string cpu_isa_name();
struct EngineOptions {
  Backend backend = Backend::kFast;
  int num_threads = 1;  // threads for one image (0: one per core); several images: see colmap_steps
  // Run bf16 / int8 even where the configuration does not offer it (benchmarks, measuring).
  bool force_precision = false;
};

// A loaded FeatureBooster network. Immutable after load: safe to call from many threads.
class Booster {
 public:
  // `model`: a registry name (its installed default weights), a .safetensors file, an
  // authors' .pth checkpoint, or a user JSON configuration naming its weights.
  // `config`: registry name or JSON path overriding the configuration (needed for a .pth
  // whose file name is not a registry name).
  static Booster load(const std::string& model, const std::string& config = "",
                      EngineOptions engine = {});
  // Weights already in memory (e.g. random_weights() or a trainer's); shapes are checked.
  static Booster from_tensors(const ModelConfig& config, const TensorMap& tensors,
                              EngineOptions engine = {});
  // The same weights on another engine or thread count.
  Booster with_engine(EngineOptions engine) const;

  const ModelConfig& config() const;
  const EngineOptions& engine() const;
  const TensorMap& tensors() const;
  // What actually runs, e.g. "fast float32 (avx512)"; multi-head models run the reference.
  std::string engine_description() const;

  // geometry: N x keypoint_dim (already normalised), descriptors: N x descriptor_dim.
  // Returns N x output_dim: after the last activation and L2 normalisation, before
  // binarisation. All N keypoints must come from one image.
  RowMatrixXf boost(const RowMatrixXf& geometry, const RowMatrixXf& descriptors) const;
  // The same over raw row-major buffers; `out` holds n * output_dim floats.
  void boost(const float* geometry, const float* descriptors, std::size_t n, float* out) const;
  // Binary models: the output thresholded at 0, packed LSB-first (N x output_dim / 8 bytes).
  RowMatrixXu8 boost_binary(const RowMatrixXf& geometry, const RowMatrixXf& descriptors) const;

  // OpenCV: keypoints and their descriptors (CV_8U N x 32 for ORB, CV_8U or CV_32F N x 128
  // for SIFT, CV_32F otherwise) from one image. Returns CV_8U N x 32 for binary models, CV_32F
  // N x output_dim for float ones.
  cv::Mat boost(const std::vector<cv::KeyPoint>& keypoints, const cv::Mat& descriptors,
                cv::Size image_size) const;
  // The same from COLMAP keypoint rows (2, 4 or 6 columns, x and y from the image corner, as a
  // COLMAP database and the ETH files hold them; see geometry_from_colmap()).
  cv::Mat boost_colmap(const RowMatrixXf& keypoints, const cv::Mat& descriptors,
                       cv::Size image_size) const;

 private:
  // Normalised geometry and OpenCV descriptors (the feature's recipe) -> OpenCV output.
  cv::Mat boost_to_mat(const RowMatrixXf& geometry, const cv::Mat& descriptors) const;
  Booster(ModelConfig config, std::shared_ptr<const TensorMap> tensors, EngineOptions engine);
  ModelConfig config_;
  std::shared_ptr<const TensorMap> tensors_;
  std::shared_ptr<const Network> network_;         // the reference engine, kept only when it runs
  std::shared_ptr<const fast::FastNetwork> fast_;  // null: the reference engine runs
  EngineOptions engine_;
};

}  // namespace featurebooster
