#include <featurebooster/core/booster.hpp>
#include <iostream>
#include <opencv2/core.hpp>

int main() {
  namespace fb = featurebooster;
  fb::ModelConfig c = fb::registry_model("ORB+Boost-B");
  c.attentional_layers = 1;
  const fb::Booster booster = fb::Booster::from_tensors(c, fb::random_weights(c, 1));
  std::vector<cv::KeyPoint> keypoints = {cv::KeyPoint(10, 20, 31, 45),
                                         cv::KeyPoint(50, 60, 40, 90)};
  cv::Mat descriptors(2, 32, CV_8U, cv::Scalar(0x5A));
  const cv::Mat boosted = booster.boost(keypoints, descriptors, cv::Size(640, 480));
  std::cout << "boosted " << boosted.rows << " x " << boosted.cols << '\n';
  return boosted.rows == 2 && boosted.cols == 32 ? 0 : 1;
}
