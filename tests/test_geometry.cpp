// The published input recipes on constructed cases with known answers.
#include <cmath>
#include <opencv2/core.hpp>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

constexpr float kPi = 3.14159265358979F;

TEST(Geometry, NormalisesByCentreAndLongestSide) {
  fb::RowMatrixXf g(3, 4);
  g << 320, 240, 1, 0,  // the centre of 640 x 480
      0, 0, 2, 1,       // top-left corner
      640, 480, 3, 2;
  fb::normalize_xy(g, 640, 480);
  EXPECT_FLOAT_EQ(g(0, 0), 0.0F);
  EXPECT_FLOAT_EQ(g(0, 1), 0.0F);
  EXPECT_FLOAT_EQ(g(1, 0), -320.0F / 448.0F);
  EXPECT_FLOAT_EQ(g(1, 1), -240.0F / 448.0F);
  EXPECT_FLOAT_EQ(g(2, 0), 320.0F / 448.0F);
  EXPECT_FLOAT_EQ(g(2, 2), 3.0F);  // scale and orientation untouched
  EXPECT_FLOAT_EQ(g(2, 3), 2.0F);
  EXPECT_THROW(fb::normalize_xy(g, 0, 480), fb::Error);
}

TEST(Geometry, AffineColmapKeypointsGiveScaleAndOrientation) {
  // A keypoint of scale 3 rotated by 30 degrees: A = 3 R(30).
  const float s = 3.0F;
  const float t = kPi / 6.0F;
  fb::RowMatrixXf k(1, 6);
  k << 100, 50, s * std::cos(t), -s * std::sin(t), s * std::sin(t), s * std::cos(t);
  const fb::RowMatrixXf g = fb::geometry_from_colmap(k, 200, 100);
  EXPECT_FLOAT_EQ(g(0, 0), 0.0F);
  EXPECT_FLOAT_EQ(g(0, 1), 0.0F);
  EXPECT_NEAR(g(0, 2), 3.0F, 1e-6F);
  EXPECT_NEAR(g(0, 3), t, 1e-6F);
  // Anisotropic affine: scale is the mean of the two column norms.
  k << 0, 0, 2, 0, 0, 4;
  EXPECT_NEAR(fb::geometry_from_colmap(k, 200, 100)(0, 2), 3.0F, 1e-6F);
}

TEST(Geometry, FourAndTwoColumnKeypoints) {
  fb::RowMatrixXf four(1, 4);
  four << 10, 20, 2.5F, -1.0F;
  const fb::RowMatrixXf g4 = fb::geometry_from_colmap(four, 100, 100);
  EXPECT_FLOAT_EQ(g4(0, 2), 2.5F);
  EXPECT_FLOAT_EQ(g4(0, 3), -1.0F);
  fb::RowMatrixXf two(1, 2);
  two << 10, 20;
  const fb::RowMatrixXf g2 = fb::geometry_from_colmap(two, 100, 100);
  EXPECT_FLOAT_EQ(g2(0, 2), 1.0F);
  EXPECT_FLOAT_EQ(g2(0, 3), 0.0F);
  EXPECT_FLOAT_EQ(g2(0, 0), g4(0, 0));
  EXPECT_THROW(fb::geometry_from_colmap(fb::RowMatrixXf(2, 5), 100, 100), fb::Error);
}

TEST(Geometry, OpenCvKeypointsUseSizeDivisorAndRadians) {
  const std::vector<cv::KeyPoint> kps = {cv::KeyPoint(64.0F, 32.0F, 31.0F, 90.0F)};
  const fb::RowMatrixXf g = fb::geometry_from_opencv(kps, 31.0F, 128, 64);
  EXPECT_FLOAT_EQ(g(0, 0), 0.0F);
  EXPECT_FLOAT_EQ(g(0, 1), 0.0F);
  EXPECT_FLOAT_EQ(g(0, 2), 1.0F);
  EXPECT_NEAR(g(0, 3), kPi / 2.0F, 1e-6F);
}

TEST(Geometry, SiftUint8IsScaledAndL2Normalised) {
  fb::RowMatrixXu8 d = fb::RowMatrixXu8::Zero(2, 128);
  d(0, 0) = 3;
  d(0, 1) = 4;
  const fb::RowMatrixXf f = fb::sift_from_uint8(d);
  EXPECT_FLOAT_EQ(f(0, 0), 0.6F);
  EXPECT_FLOAT_EQ(f(0, 1), 0.8F);
  EXPECT_FLOAT_EQ(f.row(1).norm(), 0.0F);  // an all-zero descriptor stays zero, not NaN
}

TEST(Geometry, RootSiftIsSquareRootOfL1Normalised) {
  fb::RowMatrixXu8 d = fb::RowMatrixXu8::Zero(1, 128);
  d(0, 0) = 1;
  d(0, 1) = 3;
  const fb::RowMatrixXf r = fb::rootsift_from_uint8(d);
  EXPECT_FLOAT_EQ(r(0, 0), 0.5F);
  EXPECT_FLOAT_EQ(r(0, 1), std::sqrt(0.75F));
  EXPECT_NEAR(r.row(0).norm(), 1.0F, 1e-6F);
}

TEST(Geometry, BitsAreLeastSignificantFirst) {
  fb::RowMatrixXu8 packed = fb::RowMatrixXu8::Zero(1, 32);
  packed(0, 0) = 0x01;  // bit 0 of byte 0 -> column 0
  packed(0, 1) = 0x80;  // bit 7 of byte 1 -> column 15
  const fb::RowMatrixXf pm = fb::unpack_bits_pm1(packed);
  ASSERT_EQ(pm.cols(), 256);
  EXPECT_EQ(pm(0, 0), 1.0F);
  EXPECT_EQ(pm(0, 1), -1.0F);
  EXPECT_EQ(pm(0, 15), 1.0F);
  EXPECT_EQ(pm(0, 8), -1.0F);
  EXPECT_EQ((pm.array() > 0).count(), 2);
  EXPECT_EQ(fb::pack_signs(pm), packed);
  const fb::RowMatrixXf columns = fb::bits_to_float_columns(packed);
  EXPECT_EQ(columns(0, 15), 1.0F);
  EXPECT_EQ(columns(0, 14), 0.0F);
}

TEST(Geometry, PackSignsTreatsZeroAsSetAndRoundTrips) {
  fb::RowMatrixXu8 packed(3, 32);
  for (Eigen::Index i = 0; i < packed.size(); ++i) {
    packed.data()[i] = static_cast<unsigned char>((i * 37 + 11) % 256);
  }
  EXPECT_EQ(fb::pack_signs(fb::unpack_bits_pm1(packed)), packed);
  fb::RowMatrixXf zeros = fb::RowMatrixXf::Zero(1, 8);
  EXPECT_EQ(fb::pack_signs(zeros)(0, 0), 0xFF);
  EXPECT_THROW(fb::pack_signs(fb::RowMatrixXf::Zero(1, 7)), fb::Error);
}

TEST(FeatureFiles, EthLayoutRoundTripAndTruncation) {
  const std::string dir = fbtest::temp_dir("feature_files");
  fb::RowMatrixXf m(3, 4);
  m << 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12.5F;
  fb::write_feature_matrix(dir + "/k.bin", m);
  const std::string bytes = fbtest::read_bytes(dir + "/k.bin");
  ASSERT_EQ(bytes.size(), 8U + 12U * 4U);
  EXPECT_EQ(bytes[0], 3);  // <int32 N><int32 D>, little-endian
  EXPECT_EQ(bytes[4], 4);
  EXPECT_EQ(fb::read_feature_matrix(dir + "/k.bin"), m);
  fbtest::write_bytes(dir + "/short.bin", bytes.substr(0, bytes.size() - 4));
  EXPECT_THROW(fb::read_feature_matrix(dir + "/short.bin"), fb::Error);
  EXPECT_EQ(fb::read_feature_matrix([&] {
              fb::write_feature_matrix(dir + "/empty.bin", fb::RowMatrixXf(0, 128));
              return dir + "/empty.bin";
            }())
                .cols(),
            128);
}

// `colmap feature_extractor` stores u = round(512 sqrt(L1-normalised SIFT)); the authors'
// checkpoints want L2 SIFT, which (u / 512)^2, L2-normalised, gives back up to rounding.
TEST(Geometry, L2SiftIsRecoveredFromColmapRootSiftBytes) {
  const fb::RowMatrixXf sift = fbtest::uniform_matrix(20, 128, 5).array().abs().square().matrix();
  fb::RowMatrixXu8 bytes(sift.rows(), sift.cols());
  for (Eigen::Index i = 0; i < sift.rows(); ++i) {
    const float l1 = sift.row(i).sum();
    for (Eigen::Index j = 0; j < sift.cols(); ++j) {
      bytes(i, j) = static_cast<unsigned char>(std::lround(512.0F * std::sqrt(sift(i, j) / l1)));
    }
  }
  const fb::RowMatrixXf recovered = fb::l2_sift_from_rootsift_uint8(bytes);
  for (Eigen::Index i = 0; i < sift.rows(); ++i) {
    const Eigen::RowVectorXf want = sift.row(i).normalized();
    EXPECT_GT(recovered.row(i).dot(want), 0.999F) << i;  // rounding to bytes only
    EXPECT_NEAR(recovered.row(i).norm(), 1.0F, 1e-5F);
    // Taking the bytes as SIFT (our models' recipe) is a different, flatter vector.
    EXPECT_LT(fb::sift_from_uint8(bytes).row(i).dot(want), 0.99F) << i;
  }
  EXPECT_TRUE(fb::sift_input_from_uint8(fb::DescriptorInput::kL2FromRootSiftBytes, bytes)
                  .isApprox(recovered));
  EXPECT_TRUE(fb::sift_input_from_uint8(fb::DescriptorInput::kL2Normalized, bytes)
                  .isApprox(fb::sift_from_uint8(bytes)));
}

// The authors' SIFT checkpoints (.pth named after a registry model) get that recipe; our own
// weights and JSON configurations keep theirs.
TEST(Geometry, AuthorsSiftCheckpointsTakeL2SiftBack) {
  const std::string dir = fbtest::temp_dir("authors_recipe");
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  const std::string pth = dir + "/SIFT+Boost-F.pth";
  fbtest::write_bytes(pth, fbtest::make_torch_checkpoint(fb::random_weights(c, 3)));
  const fb::LoadedModel authors = fb::load_model(pth);
  EXPECT_EQ(authors.config.descriptor_input, fb::DescriptorInput::kL2FromRootSiftBytes);
  EXPECT_EQ(fb::load_model(pth, "SIFT+Boost-F").config.descriptor_input,
            fb::DescriptorInput::kL2FromRootSiftBytes);
  const std::string json = dir + "/mine.json";
  fbtest::write_bytes(json, R"({"base": "SIFT+Boost-F"})");
  EXPECT_EQ(fb::load_model(pth, json).config.descriptor_input, fb::DescriptorInput::kL2Normalized);
  EXPECT_EQ(fb::registry_model("SIFT+Boost-F").descriptor_input,
            fb::DescriptorInput::kL2Normalized);
  // Converted to safetensors, the recipe travels in the metadata.
  const std::string st = dir + "/converted.safetensors";
  fb::save_model(st, authors.config, authors.tensors);
  EXPECT_EQ(fb::load_model(st).config.descriptor_input, fb::DescriptorInput::kL2FromRootSiftBytes);
  // OpenCV's CV_8U path applies it too.
  const fb::Booster booster = fb::Booster::load(st);
  fb::RowMatrixXu8 u(3, 128);
  for (Eigen::Index i = 0; i < u.size(); ++i) u.data()[i] = static_cast<unsigned char>(i % 97);
  cv::Mat bytes(3, 128, CV_8U, u.data());
  const std::vector<cv::KeyPoint> keypoints = {
      {10.0F, 20.0F, 4.0F, 30.0F}, {40.0F, 25.0F, 6.0F, 90.0F}, {30.0F, 50.0F, 3.0F, 0.0F}};
  const cv::Mat got = booster.boost(keypoints, bytes, cv::Size(64, 64));
  const fb::RowMatrixXf want =
      booster.boost(fb::geometry_from_opencv(keypoints, c.opencv_size_divisor, 64, 64),
                    fb::l2_sift_from_rootsift_uint8(u));
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < c.output_dim; ++j) EXPECT_EQ(got.at<float>(i, j), want(i, j));
  }
}
