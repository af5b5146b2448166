#pragma once

#include <memory>
#include <string>
#include <vector>

#include "featurebooster/config.hpp"
#include "featurebooster/types.hpp"
#include "featurebooster/weights.hpp"

namespace cv {
class KeyPoint;
class Mat;
template <typename T>
class Size_;
using Size = Size_<int>;
}  // namespace cv

namespace featurebooster {

class Network;

// A loaded FeatureBooster network. Immutable after load: safe to call from many threads.
class Booster {
 public:
  // `model`: a registry name (its installed default weights), a .safetensors file, an
  // authors' .pth checkpoint, or a user JSON configuration naming its weights.
  // `config`: registry name or JSON path overriding the configuration (needed for a .pth
  // whose file name is not a registry name).
  static Booster load(const std::string& model, const std::string& config = "");
  // Weights already in memory (e.g. random_weights() or a trainer's); shapes are checked.
  static Booster from_tensors(const ModelConfig& config, const TensorMap& tensors);

  const ModelConfig& config() const;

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

 private:
  Booster(ModelConfig config, std::shared_ptr<const Network> network);
  ModelConfig config_;
  std::shared_ptr<const Network> network_;
};

}  // namespace featurebooster
