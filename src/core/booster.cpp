#include "featurebooster/core/booster.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>

#include "fast/fast_network.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/recipes.hpp"
#include "network.hpp"
#include "parallel.hpp"

namespace featurebooster {
namespace {

// The first row holding a NaN or infinite value, or -1.
Eigen::Index first_non_finite_row(const RowMatrixXf& m) {
  // x * 0 is 0 for finite x and NaN otherwise: one vectorised sum instead of Eigen's
  // allFinite(), which took 2 % of an int8 boost.
  if ((m.array() * 0.0F).sum() == 0.0F) return -1;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    if (!m.row(i).allFinite()) return i;
  }
  return -1;
}

void check_finite(const RowMatrixXf& m, const char* what) {
  const Eigen::Index i = first_non_finite_row(m);
  if (i >= 0) {
    throw Error(std::string(what) + " of keypoint " + std::to_string(i) +
                " contain NaN or infinite values");
  }
}

// Finite weights can still overflow float32 (a corrupt 3e38): such outputs must not reach a
// database as NaN descriptors or, thresholded, as arbitrary bits.
void check_finite_output(const RowMatrixXf& out, const std::string& model) {
  const Eigen::Index i = first_non_finite_row(out);
  if (i >= 0) {
    throw Error(model + " produced NaN or infinite descriptors (keypoint " + std::to_string(i) +
                "): its weights overflow float32; they are corrupt or not trained for this input");
  }
}

RowMatrixXu8 mat_to_u8(const cv::Mat& m) {
  RowMatrixXu8 out(m.rows, m.cols);
  for (int i = 0; i < m.rows; ++i) {
    std::copy(m.ptr<unsigned char>(i), m.ptr<unsigned char>(i) + m.cols, out.row(i).data());
  }
  return out;
}

RowMatrixXf mat_to_f32(const cv::Mat& m) {
  RowMatrixXf out(m.rows, m.cols);
  for (int i = 0; i < m.rows; ++i) {
    std::copy(m.ptr<float>(i), m.ptr<float>(i) + m.cols, out.row(i).data());
  }
  return out;
}

// The network's descriptor input from an OpenCV descriptor matrix, per the feature's recipe.
RowMatrixXf descriptors_from_mat(const ModelConfig& c, const cv::Mat& d) {
  switch (c.descriptor_input) {
    case DescriptorInput::kBitsPlusMinusOne:
      if (d.type() != CV_8U || d.cols * 8 != c.descriptor_dim) {
        throw Error("model '" + c.name + "' expects CV_8U descriptors of " +
                    std::to_string(c.descriptor_dim / 8) + " bytes, got " + std::to_string(d.cols) +
                    " columns of type " + std::to_string(d.type()));
      }
      return unpack_bits_pm1(mat_to_u8(d));
    case DescriptorInput::kL2Normalized:
    case DescriptorInput::kL2FromRootSiftBytes: {
      if (d.type() == CV_8U) return sift_input_from_uint8(c.descriptor_input, mat_to_u8(d));
      if (d.type() != CV_32F) throw Error("descriptors must be CV_8U or CV_32F");
      RowMatrixXf f = mat_to_f32(d);
      l2_normalize_rows(f);
      return f;
    }
    case DescriptorInput::kFloat:
      if (d.type() != CV_32F) throw Error("model '" + c.name + "' expects CV_32F descriptors");
      return mat_to_f32(d);
  }
  throw Error("unknown descriptor recipe");
}

// Unit rows [network's, weight * unit input] / sqrt(1 + weight^2) (the network's rows are unit),
// whose squared distances add the input's, weighted.
RowMatrixXf append_weighted_input(const RowMatrixXf& network, const RowMatrixXf& input,
                                  float weight) {
  RowMatrixXf unit = input;
  l2_normalize_rows(unit);
  RowMatrixXf joined(network.rows(), network.cols() + input.cols());
  joined << network, weight * unit;
  joined /= std::sqrt(1.0F + weight * weight);
  return joined;
}

}  // namespace

std::string backend_name(Backend backend) {
  switch (backend) {
    case Backend::kReference:
      return "reference";
    case Backend::kFast:
      return "fast";
    case Backend::kBFloat16:
      return "bf16";
    case Backend::kInt8:
      return "int8";
  }
  return "unknown";
}

Backend parse_backend(const std::string& name) {
  for (Backend b : {Backend::kReference, Backend::kFast, Backend::kBFloat16, Backend::kInt8}) {
    if (backend_name(b) == name) return b;
  }
  throw Error("unknown backend '" + name + "' (reference, fast, bf16, int8)");
}

Booster::Booster(ModelConfig config, std::shared_ptr<const TensorMap> tensors, EngineOptions engine)
    : config_(std::move(config)),
      tensors_(std::move(tensors)),
      network_(std::make_shared<const Network>(config_, *tensors_)),
      engine_(engine) {
  if (engine_.num_threads < 0) throw Error("num_threads must be >= 0");
  if (engine_.backend == Backend::kReference) return;
  if (!fast::FastNetwork::supports(config_)) {
    if (engine_.backend == Backend::kFast) return;  // the reference engine is the fast path
    throw Error(backend_name(engine_.backend) + " needs an attention-free (AFT) model");
  }
  const std::string name = backend_name(engine_.backend);
  const auto& offered = config_.reduced_precision;
  if (engine_.backend != Backend::kFast && !engine_.force_precision &&
      std::find(offered.begin(), offered.end(), name) == offered.end()) {
    throw Error(name + " is not offered for '" + config_.name +
                "': it was not measured within 0.5 MMA@3 points of float32 for these weights "
                "(use the fast backend)");
  }
  const fast::Precision precision = engine_.backend == Backend::kBFloat16
                                        ? fast::Precision::kBFloat16
                                    : engine_.backend == Backend::kInt8 ? fast::Precision::kInt8
                                                                        : fast::Precision::kFloat32;
  fast_ =
      std::make_shared<const fast::FastNetwork>(config_, *tensors_, precision, fast::detect_isa());
  // The reference network has checked the tensors; the fast engine keeps its own packed copy,
  // so this one would only hold a third copy of the weights (tensors_ serves with_engine()).
  network_.reset();
}

Booster Booster::load(const std::string& model, const std::string& config, EngineOptions engine) {
  LoadedModel m = load_model(model, config);
  try {
    auto tensors = std::make_shared<const TensorMap>(std::move(m.tensors));
    return Booster(std::move(m.config), std::move(tensors), engine);
  } catch (const Error& e) {
    throw Error(m.weights_path + ": " + e.what());
  }
}

Booster Booster::from_tensors(const ModelConfig& config, const TensorMap& tensors,
                              EngineOptions engine) {
  return Booster(config, std::make_shared<const TensorMap>(tensors), engine);
}

Booster Booster::with_engine(EngineOptions engine) const {
  return Booster(config_, tensors_, engine);
}

const ModelConfig& Booster::config() const { return config_; }

const EngineOptions& Booster::engine() const { return engine_; }

const TensorMap& Booster::tensors() const { return *tensors_; }

std::string cpu_isa_name() { return fast::isa_name(fast::detect_isa()); }

std::string Booster::engine_description() const {
  if (!fast_) return "reference";
  return "fast " + fast::precision_name(fast_->precision()) + " (" + fast::isa_name(fast_->isa()) +
         ")";
}

RowMatrixXf Booster::boost(const RowMatrixXf& geometry, const RowMatrixXf& descriptors) const {
  const std::string model = "model '" + config_.name + "'";
  if (descriptors.rows() > 0 && descriptors.cols() != config_.descriptor_dim) {
    throw Error(model + " expects descriptors of width " + std::to_string(config_.descriptor_dim) +
                ", got " + std::to_string(descriptors.cols()));
  }
  if (geometry.rows() > 0 && geometry.cols() != config_.keypoint_dim) {
    throw Error(model + " expects geometry of width " + std::to_string(config_.keypoint_dim) +
                ", got " + std::to_string(geometry.cols()));
  }
  if (geometry.rows() != descriptors.rows()) {
    throw Error("geometry has " + std::to_string(geometry.rows()) + " rows but descriptors have " +
                std::to_string(descriptors.rows()));
  }
  if (descriptors.rows() == 0) return RowMatrixXf(0, config_.output_dim);
  check_finite(geometry, "geometry values");
  check_finite(descriptors, "descriptor values");
  RowMatrixXf out;
  if (fast_) {
    out.resize(descriptors.rows(), config_.network_output_dim());
    fast_->forward(geometry.data(), descriptors.data(), static_cast<int>(descriptors.rows()),
                   out.data(), detail::resolve_threads(engine_.num_threads));
  } else {
    out = network_->forward(geometry, descriptors);
  }
  if (config_.append_input_bits) {
    // The input is +-1 per bit, so pack_signs() gives the extractor's bytes back unchanged.
    RowMatrixXf joined(out.rows(), config_.output_dim);
    joined << out, descriptors;
    out = std::move(joined);
  } else if (config_.append_input_weight > 0.0F) {
    out = append_weighted_input(out, descriptors, config_.append_input_weight);
  }
  // Every other entry point (raw buffers, binary, OpenCV) returns through here.
  check_finite_output(out, model);
  return out;
}

void Booster::boost(const float* geometry, const float* descriptors, std::size_t n,
                    float* out) const {
  const auto rows = static_cast<Eigen::Index>(n);
  const RowMatrixXf g = Eigen::Map<const RowMatrixXf>(geometry, rows, config_.keypoint_dim);
  const RowMatrixXf d = Eigen::Map<const RowMatrixXf>(descriptors, rows, config_.descriptor_dim);
  Eigen::Map<RowMatrixXf>(out, rows, config_.output_dim) = boost(g, d);
}

RowMatrixXu8 Booster::boost_binary(const RowMatrixXf& geometry,
                                   const RowMatrixXf& descriptors) const {
  if (!config_.binary) throw Error("model '" + config_.name + "' gives float descriptors");
  return pack_signs(boost(geometry, descriptors));
}

cv::Mat Booster::boost(const std::vector<cv::KeyPoint>& keypoints, const cv::Mat& descriptors,
                       cv::Size image_size) const {
  if (static_cast<int>(keypoints.size()) != descriptors.rows) {
    throw Error(std::to_string(keypoints.size()) + " keypoints but " +
                std::to_string(descriptors.rows) + " descriptor rows");
  }
  return boost_to_mat(geometry_from_opencv(keypoints, config_.opencv_size_divisor, image_size.width,
                                           image_size.height),
                      descriptors);
}

cv::Mat Booster::boost_colmap(const RowMatrixXf& keypoints, const cv::Mat& descriptors,
                              cv::Size image_size) const {
  if (keypoints.rows() != descriptors.rows) {
    throw Error(std::to_string(keypoints.rows()) + " keypoints but " +
                std::to_string(descriptors.rows) + " descriptor rows");
  }
  return boost_to_mat(geometry_from_colmap(keypoints, image_size.width, image_size.height),
                      descriptors);
}

cv::Mat Booster::boost_to_mat(const RowMatrixXf& geometry, const cv::Mat& descriptors) const {
  if (config_.geometry != GeometryInput::kXYScaleOrientation) {
    throw Error("model '" + config_.name +
                "' needs keypoint scores; use boost(geometry, descriptors) with x, y, score");
  }
  if (geometry.rows() == 0) {
    return config_.binary ? cv::Mat(0, config_.output_dim / 8, CV_8U)
                          : cv::Mat(0, config_.output_dim, CV_32F);
  }
  const RowMatrixXf out = boost(geometry, descriptors_from_mat(config_, descriptors));
  if (config_.binary) {
    const RowMatrixXu8 bits = pack_signs(out);
    cv::Mat m(static_cast<int>(bits.rows()), static_cast<int>(bits.cols()), CV_8U);
    std::copy(bits.data(), bits.data() + bits.size(), m.ptr<unsigned char>());
    return m;
  }
  cv::Mat m(static_cast<int>(out.rows()), static_cast<int>(out.cols()), CV_32F);
  std::copy(out.data(), out.data() + out.size(), m.ptr<float>());
  return m;
}

}  // namespace featurebooster
