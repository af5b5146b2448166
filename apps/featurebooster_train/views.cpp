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

View network_view(const RowMatrixXf& geometry, const RowMatrixXf& descriptors,
                  const RowMatrixXf& keypoints) {
  return {tensor_of(geometry), tensor_of(descriptors), keypoints};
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
  View v;
  v.geometry = tensor_of(g);
  v.descriptors = tensor_of(unpack_bits_pm1(bits));
  v.keypoints.resize(static_cast<Eigen::Index>(kps.size()), 2);
  for (std::size_t i = 0; i < kps.size(); ++i)
    v.keypoints.row(static_cast<Eigen::Index>(i)) << kps[i].pt.x, kps[i].pt.y;
  return v;
}

View sift_view(const ColmapDatabase& db, const ColmapImage& im, const ModelConfig& c) {
  const RowMatrixXf k = db.keypoints(im.image_id);
  const DescriptorBlob blob = db.descriptors(im.image_id);
  View v;
  v.geometry = tensor_of(geometry_from_colmap(k, im.width, im.height));
  v.descriptors = tensor_of(sift_input_from_uint8(
      c.descriptor_input, Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols)));
  v.keypoints = k.leftCols(2).array() - 0.5F;  // COLMAP's pixel centre is at 0.5
  return v;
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
