// Evaluation metrics on constructed cases with known answers.
#include <Eigen/Geometry>
#include <cmath>
#include <fstream>
#include <random>

#include "featurebooster/core/error.hpp"
#include "featurebooster/eval/evaluation.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

fb::RowMatrixXf grid_points(int n) {
  fb::RowMatrixXf k(n, 2);
  for (int i = 0; i < n; ++i)
    k.row(i) << static_cast<float>(10 + 7 * (i % 20)), static_cast<float>(15 + 9 * (i / 20));
  return k;
}

fb::RowMatrixXf warp(const fb::RowMatrixXf& k, const Eigen::Matrix3d& H) {
  fb::RowMatrixXf out(k.rows(), 2);
  for (Eigen::Index i = 0; i < k.rows(); ++i) {
    const Eigen::Vector3d p = H * Eigen::Vector3d(k(i, 0), k(i, 1), 1.0);
    out.row(i) << static_cast<float>(p.x() / p.z()), static_cast<float>(p.y() / p.z());
  }
  return out;
}

Eigen::Matrix3d some_homography() {
  Eigen::Matrix3d H;
  H << 0.9, 0.1, 12, -0.05, 1.1, -7, 1e-4, -2e-4, 1;
  return H;
}

}  // namespace

TEST(Mma, PerfectMatcherScoresOneAtEveryThreshold) {
  const fb::RowMatrixXf a = grid_points(100);
  const Eigen::Matrix3d H = some_homography();
  fb::MatchList m;
  for (std::uint32_t i = 0; i < 100; ++i) m.push_back({i, i});
  for (double v : fb::match_accuracy(a, warp(a, H), m, H, fb::mma_thresholds()))
    EXPECT_NEAR(v, 1.0, 1e-12);
}

TEST(Mma, ShiftedKeypointsGiveTheExpectedCurve) {
  // Match i is off by exactly i % 10 + 0.5 pixels: at threshold t, the share with error <= t.
  const fb::RowMatrixXf a = grid_points(100);
  fb::RowMatrixXf b = a;
  fb::MatchList m;
  for (std::uint32_t i = 0; i < 100; ++i) {
    b(i, 0) += static_cast<float>(i % 10) + 0.5F;
    m.push_back({i, i});
  }
  const std::vector<double> acc =
      fb::match_accuracy(a, b, m, Eigen::Matrix3d::Identity(), fb::mma_thresholds());
  ASSERT_EQ(acc.size(), 10U);
  for (int t = 1; t <= 10; ++t)
    EXPECT_NEAR(acc[static_cast<std::size_t>(t - 1)], t / 10.0, 1e-12) << t;
}

TEST(Mma, NoMatchesScoreZeroAndBadIndicesAreRefused) {
  const fb::RowMatrixXf a = grid_points(4);
  for (double v : fb::match_accuracy(a, a, {}, Eigen::Matrix3d::Identity(), fb::mma_thresholds()))
    EXPECT_EQ(v, 0.0);
  EXPECT_THROW(fb::match_accuracy(a, a, {{0, 9}}, Eigen::Matrix3d::Identity(), {1.0}), fb::Error);
}

TEST(Mma, HomographyFilesAreRead) {
  const std::string dir = fbtest::temp_dir("homography");
  std::ofstream(dir + "/H_1_2") << "1 0 5\n0 1 -3\n0 0 1\n";
  const Eigen::Matrix3d H = fb::read_homography(dir + "/H_1_2");
  EXPECT_EQ(H(0, 2), 5.0);
  EXPECT_EQ(H(1, 2), -3.0);
  std::ofstream(dir + "/bad") << "1 0 5\n0 1\n";
  EXPECT_THROW(fb::read_homography(dir + "/bad"), fb::Error);
  EXPECT_THROW(fb::read_homography(dir + "/missing"), fb::Error);
}

TEST(PoseAuc, IdentityPoseGivesAucOne) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = 1.0;
  const fb::PoseError e =
      fb::relative_pose_error(T, Eigen::Matrix3d::Identity(), Eigen::Vector3d(2, 0, 0));
  EXPECT_NEAR(e.max(), 0.0, 1e-9);
  for (double auc : fb::pose_auc({e.max(), e.max(), e.max()}, {5, 10, 20}))
    EXPECT_NEAR(auc, 1.0, 1e-9);
}

TEST(PoseAuc, KnownRotationErrorsGiveKnownAuc) {
  // Rotation errors of exactly 2 and 8 degrees, exact translation direction.
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topRightCorner<3, 1>() << 0, 0, 1;
  std::vector<double> errors;
  for (double deg : {2.0, 8.0}) {
    const Eigen::Matrix3d R =
        Eigen::AngleAxisd(deg * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const fb::PoseError e = fb::relative_pose_error(T, R, Eigen::Vector3d(0, 0, 3));
    EXPECT_NEAR(e.rotation_deg, deg, 1e-9);
    EXPECT_NEAR(e.translation_deg, 0.0, 1e-9);
    errors.push_back(e.max());
  }
  // The recall curve of the widely used definition (SuperGlue's): points (0, 0), (2, 0.5),
  // (8, 1) joined linearly, then flat at the last recall up to the threshold.
  const std::vector<double> auc = fb::pose_auc(errors, {5, 10, 20});
  EXPECT_NEAR(auc[0], (0.5 + 0.5 * 3) / 5, 1e-12);               // 0.4
  EXPECT_NEAR(auc[1], (0.5 + 0.75 * 6 + 1.0 * 2) / 10, 1e-12);   // 0.7
  EXPECT_NEAR(auc[2], (0.5 + 0.75 * 6 + 1.0 * 12) / 20, 1e-12);  // 0.85
  EXPECT_EQ(fb::pose_auc({}, {5})[0], 0.0);
}

TEST(PoseAuc, TranslationErrorIgnoresSignAndScale) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topRightCorner<3, 1>() << 1, 0, 0;
  const fb::PoseError flipped =
      fb::relative_pose_error(T, Eigen::Matrix3d::Identity(), Eigen::Vector3d(-5, 0, 0));
  EXPECT_NEAR(flipped.translation_deg, 0.0, 1e-9);
  const fb::PoseError right_angle =
      fb::relative_pose_error(T, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 1, 0));
  EXPECT_NEAR(right_angle.translation_deg, 90.0, 1e-9);
}

TEST(RelativePose, RecoversASyntheticTwoViewGeometry) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-2.0, 2.0), depth(4.0, 8.0);
  Eigen::Matrix3d K;
  K << 600, 0, 320, 0, 600, 240, 0, 0, 1;
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(0.2, Eigen::Vector3d(0.3, 1, 0.1).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.8, 0.1, 0.2);
  Eigen::MatrixX2d p0(200, 2), p1(200, 2);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d X(u(rng), u(rng), depth(rng));
    p0.row(i) = (K * X).hnormalized().transpose();
    p1.row(i) = (K * (R * X + t)).hnormalized().transpose();
  }
  for (int i = 0; i < 20; ++i) p1.row(i) += Eigen::RowVector2d(40.0 + i, -30.0);  // outliers
  const fb::PoseEstimate est = fb::estimate_relative_pose(p0, p1, K, K);
  ASSERT_TRUE(est.ok);
  EXPECT_GE(est.num_inliers, 175);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = t;
  EXPECT_LT(fb::relative_pose_error(T, est.R, est.t).max(), 0.5);
  EXPECT_FALSE(fb::estimate_relative_pose(p0.topRows(4), p1.topRows(4), K, K).ok);
}

TEST(PosePairs, TheWidelyUsedFormatIsParsed) {
  const std::string dir = fbtest::temp_dir("pose_pairs");
  std::ofstream(dir + "/pairs.txt")
      << "a.jpg b.jpg 0 0 500 0 320 0 500 240 0 0 1 510 0 320 0 510 240 0 0 1 "
         "1 0 0 0.5 0 1 0 0 0 0 1 0 0 0 0 1\n\n";
  const auto pairs = fb::read_pose_pairs(dir + "/pairs.txt");
  ASSERT_EQ(pairs.size(), 1U);
  EXPECT_EQ(pairs[0].name1, "b.jpg");
  EXPECT_EQ(pairs[0].K1(0, 0), 510.0);
  EXPECT_EQ(pairs[0].T_0to1(0, 3), 0.5);
  std::ofstream(dir + "/short.txt") << "a.jpg b.jpg 0 0 1 2 3\n";
  EXPECT_THROW(fb::read_pose_pairs(dir + "/short.txt"), fb::Error);
}

TEST(PosePairs, ScanNetDevEvalFileParses) {
  FB_REQUIRE_SHARED("data/dev-eval/scannet-pairs/pairs_with_gt.txt");
  const auto pairs =
      fb::read_pose_pairs(fbtest::shared_dir() + "/data/dev-eval/scannet-pairs/pairs_with_gt.txt");
  EXPECT_EQ(pairs.size(), 15U);
  for (const auto& p : pairs) {
    const Eigen::Matrix3d R = p.T_0to1.topLeftCorner<3, 3>();
    EXPECT_NEAR(R.determinant(), 1.0, 1e-3);
    EXPECT_GT(p.K0(0, 0), 100.0);
  }
}
