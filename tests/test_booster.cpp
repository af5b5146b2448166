// The public API: input checks, the OpenCV and raw-buffer overloads, threads, model lookup.
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <opencv2/core.hpp>
#include <random>
#include <thread>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

fb::ModelConfig small(const std::string& base) {
  fb::ModelConfig c = fb::registry_model(base);
  c.attentional_layers = 1;
  c.keypoint_encoder = {16};
  c.descriptor_encoder = {32};
  return c;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const fb::Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Booster, BadInputsAreRefusedWithClearMessages) {
  const fb::ModelConfig c = small("SIFT+Boost-F");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 1));
  const fb::RowMatrixXf g = fbtest::uniform_matrix(4, 4, 1);
  const fb::RowMatrixXf d = fbtest::uniform_matrix(4, 128, 2);
  EXPECT_NE(error_of([&] {
              b.boost(g, fbtest::uniform_matrix(4, 64, 3));
            }).find("descriptors of width 128"),
            std::string::npos);
  EXPECT_NE(
      error_of([&] { b.boost(fbtest::uniform_matrix(4, 3, 3), d); }).find("geometry of width 4"),
      std::string::npos);
  EXPECT_NE(error_of([&] { b.boost(fbtest::uniform_matrix(3, 4, 3), d); }).find("rows"),
            std::string::npos);
  fb::RowMatrixXf bad = d;
  bad(2, 5) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_NE(error_of([&] { b.boost(g, bad); }).find("keypoint 2"), std::string::npos);
  fb::RowMatrixXf inf = g;
  inf(1, 0) = std::numeric_limits<float>::infinity();
  EXPECT_NE(error_of([&] { b.boost(inf, d); }).find("NaN or infinite"), std::string::npos);
  EXPECT_NE(error_of([&] { b.boost_binary(g, d); }).find("float descriptors"), std::string::npos);
}

TEST(Booster, ZeroKeypointsGiveZeroRowsOfTheRightWidth) {
  const fb::ModelConfig c = small("SIFT+Boost-B");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 1));
  const fb::RowMatrixXf out = b.boost(fb::RowMatrixXf(0, 4), fb::RowMatrixXf(0, 128));
  EXPECT_EQ(out.rows(), 0);
  EXPECT_EQ(out.cols(), 256);
  EXPECT_EQ(b.boost_binary(fb::RowMatrixXf(0, 4), fb::RowMatrixXf(0, 128)).cols(), 32);
  const cv::Mat m =
      b.boost(std::vector<cv::KeyPoint>{}, cv::Mat(0, 128, CV_8U), cv::Size(640, 480));
  EXPECT_EQ(m.rows, 0);
  EXPECT_EQ(m.cols, 32);
  EXPECT_EQ(m.type(), CV_8U);
}

TEST(Booster, RawBuffersGiveTheSameAsEigen) {
  const fb::ModelConfig c = small("SIFT+Boost-F");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 1));
  const fb::RowMatrixXf g = fbtest::uniform_matrix(6, 4, 1);
  const fb::RowMatrixXf d = fbtest::uniform_matrix(6, 128, 2);
  std::vector<float> out(6 * 128);
  b.boost(g.data(), d.data(), 6, out.data());
  EXPECT_EQ(Eigen::Map<fb::RowMatrixXf>(out.data(), 6, 128), b.boost(g, d));
}

TEST(Booster, OpenCvOrbOverloadFollowsTheOrbRecipe) {
  const fb::ModelConfig c = small("ORB+Boost-B");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 2));
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc(20, 32, CV_8U);
  cv::randu(desc, 0, 256);
  for (float i = 0; i < 20; ++i) kps.emplace_back(10.0F * i, 5.0F * i, 31.0F + i, 18.0F * i);
  const cv::Mat boosted = b.boost(kps, desc, cv::Size(320, 240));
  ASSERT_EQ(boosted.type(), CV_8U);
  ASSERT_EQ(boosted.rows, 20);
  ASSERT_EQ(boosted.cols, 32);
  // The same by hand: geometry [x', y', size/31, radians], bits unpacked LSB-first to +-1.
  fb::RowMatrixXu8 bits(20, 32);
  std::copy(desc.ptr<unsigned char>(), desc.ptr<unsigned char>() + 640, bits.data());
  const fb::RowMatrixXu8 want =
      b.boost_binary(fb::geometry_from_opencv(kps, 31.0F, 320, 240), fb::unpack_bits_pm1(bits));
  EXPECT_EQ(0, std::memcmp(want.data(), boosted.ptr<unsigned char>(), 640));
  EXPECT_THROW(b.boost(kps, cv::Mat(20, 16, CV_8U), cv::Size(320, 240)), fb::Error);
  EXPECT_THROW(b.boost(kps, cv::Mat(19, 32, CV_8U), cv::Size(320, 240)), fb::Error);
}

TEST(Booster, AppendedInputBitsFollowTheNetworksBits) {
  const fb::ModelConfig c = small("ORB+Boost-B");
  fb::ModelConfig appended = c;
  appended.append_input_bits = true;
  appended.output_dim = c.output_dim + c.descriptor_dim;
  const fb::TensorMap w = fb::random_weights(c, 4);  // the same tensors serve both
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc(40, 32, CV_8U);
  cv::randu(desc, 0, 256);
  for (float i = 0; i < 40; ++i) kps.emplace_back(7.0F * i, 5.0F * i, 31.0F + i, 9.0F * i);
  const cv::Mat network_bits = fb::Booster::from_tensors(c, w).boost(kps, desc, cv::Size(320, 240));
  for (const bool fast : {true, false}) {
    fb::EngineOptions engine;
    engine.backend = fast ? fb::Backend::kFast : fb::Backend::kReference;
    const cv::Mat out =
        fb::Booster::from_tensors(appended, w, engine).boost(kps, desc, cv::Size(320, 240));
    ASSERT_EQ(out.cols, 64);
    ASSERT_EQ(out.rows, 40);
    // Bytes 0-31: the network's bits; 32-63: ORB's own, unchanged.
    EXPECT_EQ(cv::norm(out.colRange(0, 32), network_bits, cv::NORM_INF), 0.0) << fast;
    EXPECT_EQ(cv::norm(out.colRange(32, 64), desc, cv::NORM_INF), 0.0) << fast;
  }
  EXPECT_EQ(fb::Booster::from_tensors(appended, w)
                .boost(fb::RowMatrixXf(0, 4), fb::RowMatrixXf(0, 256))
                .cols(),
            512);
}

TEST(Booster, AppendedWeightedInputFollowsTheNetworksUnitOutput) {
  const fb::ModelConfig c = small("SIFT+Boost-F");
  fb::ModelConfig appended = c;
  appended.append_input_weight = 0.75F;
  appended.output_dim = c.output_dim + c.descriptor_dim;
  const fb::TensorMap w = fb::random_weights(c, 4);  // the same tensors serve both
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(40, 4, 1, 0.5F);
  const fb::RowMatrixXf d = fbtest::gaussian_matrix(40, 128, 2, 3.0F);  // rows far from unit
  const fb::RowMatrixXf network = fb::Booster::from_tensors(c, w).boost(g, d);
  const float scale = 1.0F / std::sqrt(1.0F + 0.75F * 0.75F);
  for (const bool fast : {true, false}) {
    fb::EngineOptions engine;
    engine.backend = fast ? fb::Backend::kFast : fb::Backend::kReference;
    const fb::RowMatrixXf out = fb::Booster::from_tensors(appended, w, engine).boost(g, d);
    ASSERT_EQ(out.cols(), 256);
    EXPECT_LE((out.leftCols(128) - scale * network).cwiseAbs().maxCoeff(), 1e-5F) << fast;
    for (Eigen::Index i = 0; i < out.rows(); ++i) {
      const Eigen::RowVectorXf unit_input = d.row(i).normalized();
      EXPECT_LE((out.row(i).rightCols(128) - 0.75F * scale * unit_input).cwiseAbs().maxCoeff(),
                1e-6F);
      EXPECT_NEAR(out.row(i).norm(), 1.0F, 1e-5F);
    }
  }
  EXPECT_EQ(fb::Booster::from_tensors(appended, w)
                .boost(fb::RowMatrixXf(0, 4), fb::RowMatrixXf(0, 128))
                .cols(),
            256);
}

TEST(Booster, OpenCvSiftOverloadAcceptsUint8AndFloat) {
  const fb::ModelConfig c = small("SIFT+Boost-F");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 2));
  std::vector<cv::KeyPoint> kps = {cv::KeyPoint(1, 2, 6, 30), cv::KeyPoint(40, 20, 8, 300)};
  cv::Mat u8(2, 128, CV_8U);
  cv::randu(u8, 0, 100);
  cv::Mat f32;
  u8.convertTo(f32, CV_32F);
  const cv::Mat a = b.boost(kps, u8, cv::Size(64, 48));
  const cv::Mat bf = b.boost(kps, f32, cv::Size(64, 48));
  ASSERT_EQ(a.type(), CV_32F);
  EXPECT_LE(cv::norm(a, bf, cv::NORM_INF), 1e-6);
}

TEST(Booster, ConcurrentCallsGiveTheSameResults) {
  const fb::ModelConfig c = small("SIFT+Boost-B");
  const fb::Booster b = fb::Booster::from_tensors(c, fb::random_weights(c, 4));
  std::vector<fb::RowMatrixXf> g, d, want;
  for (unsigned i = 0; i < 8; ++i) {
    g.push_back(fbtest::uniform_matrix(50 + i, 4, i));
    d.push_back(fbtest::uniform_matrix(50 + i, 128, 100 + i));
    want.push_back(b.boost(g.back(), d.back()));
  }
  std::vector<int> mismatches(4, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int rep = 0; rep < 20; ++rep) {
        for (std::size_t i = 0; i < g.size(); ++i) {
          if (b.boost(g[i], d[i]) != want[i]) ++mismatches[static_cast<std::size_t>(t)];
        }
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(mismatches, std::vector<int>(4, 0));
}

TEST(Booster, UserJsonConfigurationNamesItsWeights) {
  const std::string dir = fbtest::temp_dir("user_json");
  fb::ModelConfig c = small("SIFT+Boost-F");
  c.name = "my-sift";
  const fb::TensorMap w = fb::random_weights(c, 9);
  fb::save_model(dir + "/my-sift.safetensors", c, w);
  nlohmann::json j = c.to_json();
  j["weights"] = "my-sift.safetensors";
  std::ofstream(dir + "/my-sift.json") << j.dump();
  const fb::Booster loaded = fb::Booster::load(dir + "/my-sift.json");
  EXPECT_EQ(loaded.config().name, "my-sift");
  const fb::RowMatrixXf g = fbtest::uniform_matrix(5, 4, 1);
  const fb::RowMatrixXf d = fbtest::uniform_matrix(5, 128, 2);
  EXPECT_EQ(loaded.boost(g, d), fb::Booster::from_tensors(c, w).boost(g, d));
  std::ofstream(dir + "/no-weights.json") << c.to_json().dump();
  EXPECT_NE(error_of([&] { fb::Booster::load(dir + "/no-weights.json"); }).find("names no weights"),
            std::string::npos);
}

TEST(Booster, RegistryNamesFindWeightsOnTheModelPath) {
  const std::string dir = fbtest::temp_dir("model_path");
  const fb::ModelConfig c = fb::registry_model("ORB+Boost-B");
  fb::save_model(dir + "/ORB+Boost-B.safetensors", c, fb::random_weights(c, 5));
  ::setenv("FEATUREBOOSTER_MODEL_PATH", ("/nonexistent:" + dir).c_str(), 1);
  EXPECT_EQ(fb::Booster::load("ORB+Boost-B").config().name, "ORB+Boost-B");
  ::setenv("FEATUREBOOSTER_MODEL_PATH", "/nonexistent", 1);
  EXPECT_NE(error_of([] { fb::Booster::load("ALIKE+Boost-F"); }).find("FEATUREBOOSTER_MODEL_PATH"),
            std::string::npos);
  ::unsetenv("FEATUREBOOSTER_MODEL_PATH");
  EXPECT_NE(error_of([] { fb::Booster::load("/no/such/file.safetensors"); }).find("does not exist"),
            std::string::npos);
}
