#include "views.hpp"

#include <algorithm>
#include <featurebooster/core/recipes.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <filesystem>
#include <opencv2/features2d.hpp>

#include "colmap_runner.hpp"

namespace featurebooster::train {
namespace {

torch::Tensor tensor_of(const RowMatrixXf& m) {
  return torch::from_blob(const_cast<float*>(m.data()), {m.rows(), m.cols()}).clone();
}

}  // namespace

View feature_view(const RowMatrixXf& geometry, const RowMatrixXf& keypoints,
                  const RowMatrixXu8& raw_descriptors, const ModelConfig& c) {
  const RowMatrixXf descriptors = c.descriptor_input == DescriptorInput::kBitsPlusMinusOne
                                      ? unpack_bits_pm1(raw_descriptors)
                                      : sift_input_from_uint8(c.descriptor_input, raw_descriptors);
  const torch::Tensor raw =
      torch::from_blob(const_cast<unsigned char*>(raw_descriptors.data()),
                       {raw_descriptors.rows(), raw_descriptors.cols()}, torch::kUInt8)
          .clone();
  return {tensor_of(geometry), tensor_of(descriptors), keypoints, raw};
}

View orb_view(const cv::Mat& image, const ModelConfig& c, int max_features) {
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  cv::ORB::create(max_features, 1.2F, 8)->detectAndCompute(image, cv::noArray(), kps, desc);
  const RowMatrixXf g = geometry_from_opencv(kps, c.opencv_size_divisor, image.cols, image.rows);
  RowMatrixXu8 bits(desc.rows, desc.cols);
  for (int i = 0; i < desc.rows; ++i)
    std::copy(desc.ptr<unsigned char>(i), desc.ptr<unsigned char>(i) + desc.cols,
              bits.row(i).data());
  RowMatrixXf keypoints(static_cast<Eigen::Index>(kps.size()), 2);
  for (std::size_t i = 0; i < kps.size(); ++i)
    keypoints.row(static_cast<Eigen::Index>(i)) << kps[i].pt.x, kps[i].pt.y;
  return feature_view(g, keypoints, bits, c);
}

View sift_view(const ColmapDatabase& db, const ColmapImage& im, const ModelConfig& c) {
  const RowMatrixXf k = db.keypoints(im.image_id);
  const DescriptorBlob blob = db.descriptors(im.image_id);
  const RowMatrixXf keypoints = k.leftCols(2).array() - 0.5F;  // COLMAP's pixel centre is at 0.5
  return feature_view(geometry_from_colmap(k, im.width, im.height), keypoints,
                      Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols), c);
}

void extract_colmap_sift(const std::string& image_dir, const std::string& db_path, int max_features,
                         const std::string& log_path) {
  const std::string scratch = db_path + ".tmp";
  std::filesystem::remove(scratch);
  std::vector<std::string> args = {"--database_path",          scratch, "--image_path", image_dir,
                                   "--SiftExtraction.use_gpu", "0"};
  if (max_features > 0) {
    args.insert(args.end(), {"--SiftExtraction.max_num_features", std::to_string(max_features)});
  }
  // The evaluations' SIFT settings: train on the features the model is measured on.
  for (const std::string& arg : default_eval_sift_args()) args.push_back(arg);
  run_colmap(colmap_run_logging_to(log_path), "feature_extractor", args);
  std::filesystem::rename(scratch, db_path);
}

}  // namespace featurebooster::train
