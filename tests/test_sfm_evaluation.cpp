// eval_sfm: camera poses of COLMAP models and Strecha ground truth, the similarity alignment,
// and the errors it reports, against poses made from a known transformation.
#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "colmap_fixture.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/eval/sfm_evaluation.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

fb::CameraPose random_pose(std::mt19937& rng, const std::string& name) {
  std::normal_distribution<double> n(0.0, 1.0);
  fb::CameraPose p;
  p.name = name;
  p.rotation = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
  p.centre = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 3.0;
  return p;
}

std::vector<fb::CameraPose> ground_truth(int count) {
  std::mt19937 rng(7);
  std::vector<fb::CameraPose> gt;
  for (int i = 0; i < count; ++i) gt.push_back(random_pose(rng, std::to_string(i) + ".jpg"));
  return gt;
}

// What a reconstruction in another frame gives: X' = s R X + t for every camera.
std::vector<fb::CameraPose> transformed(const std::vector<fb::CameraPose>& poses,
                                        const fb::Similarity& t) {
  std::vector<fb::CameraPose> out = poses;
  for (auto& p : out) {
    p.centre = t.apply(p.centre);
    p.rotation = p.rotation * t.rotation.transpose();
  }
  return out;
}

fb::Similarity some_similarity() {
  fb::Similarity t;
  t.scale = 0.37;
  t.rotation = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).matrix();
  t.translation = Eigen::Vector3d(4.0, -2.0, 9.5);
  return t;
}

// Strecha's layout: K, distortion, R (camera to world), C, size.
void write_strecha(const std::string& dir, const std::vector<fb::CameraPose>& poses) {
  fs::create_directories(dir);
  for (const auto& p : poses) {
    std::ofstream out(dir + "/" + p.name + ".camera");
    out.precision(17);
    out << "1000 0 500\n0 1000 400\n0 0 1\n0 0 0\n";
    const Eigen::Matrix3d r = p.rotation.transpose();
    for (int i = 0; i < 3; ++i) out << r(i, 0) << ' ' << r(i, 1) << ' ' << r(i, 2) << '\n';
    out << p.centre.transpose() << "\n1000 800\n";
  }
}

// COLMAP's images.txt: IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, then a points line.
void write_images_txt(const std::string& dir, const std::vector<fb::CameraPose>& poses) {
  fs::create_directories(dir);
  std::ofstream out(dir + "/images.txt");
  out.precision(17);
  out << "# Image list with two lines of data per image:\n";
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Eigen::Quaterniond q(poses[i].rotation);
    const Eigen::Vector3d t = -poses[i].rotation * poses[i].centre;
    out << i + 1 << ' ' << q.w() << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << t(0)
        << ' ' << t(1) << ' ' << t(2) << " 1 " << poses[i].name << '\n'
        << (i % 2 == 0 ? "" : "10.5 20.5 -1 30.5 40.5 7") << '\n';
  }
}

}  // namespace

TEST(SfmEvaluation, SimilarityAlignmentRecoversAKnownTransformation) {
  const std::vector<fb::CameraPose> gt = ground_truth(8);
  const fb::Similarity want = some_similarity();
  std::vector<Eigen::Vector3d> from;
  std::vector<Eigen::Vector3d> to;
  for (const auto& p : gt) {
    from.push_back(p.centre);
    to.push_back(want.apply(p.centre));
  }
  const fb::Similarity got = fb::align_similarity(from, to);
  EXPECT_NEAR(got.scale, want.scale, 1e-12);
  EXPECT_LT((got.rotation - want.rotation).norm(), 1e-12);
  EXPECT_LT((got.translation - want.translation).norm(), 1e-10);
  // Collinear centres leave a rotation free: refused.
  const std::vector<Eigen::Vector3d> line = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {5, 5, 5}};
  EXPECT_THROW(fb::align_similarity(line, line), fb::Error);
}

TEST(SfmEvaluation, ErrorsAreInGroundTruthUnitsAfterAlignment) {
  const std::vector<fb::CameraPose> gt = ground_truth(6);
  // The reconstruction's frame is the inverse of some similarity applied to the truth.
  const fb::Similarity t = some_similarity();
  fb::Similarity inverse;
  inverse.scale = 1.0 / t.scale;
  inverse.rotation = t.rotation.transpose();
  inverse.translation = -inverse.scale * inverse.rotation * t.translation;
  std::vector<fb::CameraPose> estimate = transformed(gt, inverse);
  const fb::SfmAccuracy exact = fb::evaluate_sfm(estimate, gt);
  EXPECT_EQ(exact.num_registered, 6U);
  EXPECT_LT(exact.centre_max, 1e-9);
  EXPECT_LT(exact.rotation_max_deg, 1e-5);
  EXPECT_NEAR(exact.alignment.scale, t.scale, 1e-9);

  // One camera rotated by 2 degrees: 5 of the 15 pairs see 2 degrees, the others none.
  estimate[3].rotation = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()).matrix() *
                         estimate[3].rotation;
  const fb::SfmAccuracy rotated = fb::evaluate_sfm(estimate, gt);
  EXPECT_NEAR(rotated.rotation_max_deg, 2.0, 1e-6);
  EXPECT_LT(rotated.rotation_median_deg, 1e-5);

  // Dropped images are not registered; unknown ones are an error.
  estimate.erase(estimate.begin());
  EXPECT_EQ(fb::evaluate_sfm(estimate, gt).num_registered, 5U);
  std::mt19937 rng(3);
  estimate.push_back(random_pose(rng, "other.jpg"));
  EXPECT_THROW(fb::evaluate_sfm(estimate, gt), fb::Error);
  EXPECT_THROW(fb::evaluate_sfm({gt[0], gt[1]}, gt), fb::Error);
}

TEST(SfmEvaluation, CommandReadsStrechaAndColmapTextFiles) {
  const std::string dir = fbtest::temp_dir("eval_sfm");
  const std::vector<fb::CameraPose> gt = ground_truth(5);
  write_strecha(dir + "/gt", gt);
  std::vector<fb::CameraPose> estimate = transformed(gt, some_similarity());
  estimate[0].centre += Eigen::Vector3d(0.0, 0.0, 0.37 * 0.5);  // 0.5 ground-truth units off
  write_images_txt(dir + "/sparse/0", estimate);
  write_images_txt(dir + "/sparse/1", {estimate[0], estimate[1], estimate[2]});

  const std::string json = dir + "/r.json";
  const auto r = fbtest::run_command(fbtest::colmap_boost_path() + " eval_sfm --model_path " + dir +
                                     "/sparse --gt_path " + dir + "/gt --output_path " + json);
  ASSERT_EQ(r.status, 0) << r.output;
  nlohmann::json j;
  std::ifstream(json) >> j;
  EXPECT_EQ(j["num_reg_images"], 5);  // the larger model
  EXPECT_EQ(j["num_gt_images"], 5);
  EXPECT_LT(j["rotation_max_deg"].get<double>(), 1e-5);
  // A least-squares fit spreads one camera's offset: it dominates the maximum, and the RMSE of
  // an offset d on one of n cameras lies between d / n and d / sqrt(n).
  EXPECT_GT(j["centre_max"].get<double>(), 0.25);
  EXPECT_LT(j["centre_max"].get<double>(), 0.5);
  EXPECT_GT(j["centre_rmse"].get<double>(), 0.5 / 5);
  EXPECT_LT(j["centre_rmse"].get<double>(), 0.5 / std::sqrt(5.0));
  EXPECT_NEAR(j["alignment_scale"].get<double>(), 1.0 / 0.37, 0.05 / 0.37);  // one camera off

  const auto missing = fbtest::run_command(fbtest::colmap_boost_path() + " eval_sfm --model_path " +
                                           dir + " --gt_path " + dir + "/gt");
  EXPECT_NE(missing.status, 0);
  EXPECT_NE(missing.output.find("holds no COLMAP model"), std::string::npos) << missing.output;
}

TEST(SfmEvaluation, StrechaGroundTruthOfTheSharedScenesReads) {
  FB_REQUIRE_SHARED("data/multiview-gt/entry-P10/gt/0000.jpg.camera");
  const auto gt =
      fb::read_strecha_cameras(fbtest::shared_dir() + "/data/multiview-gt/entry-P10/gt");
  ASSERT_EQ(gt.size(), 10U);
  EXPECT_EQ(gt[0].name, "0000.jpg");
  EXPECT_NEAR(gt[0].centre(0), -4.11244, 1e-9);
  // The file's R is camera to world; the pose holds world to camera, its transpose.
  EXPECT_NEAR(gt[0].rotation(2, 1), -0.881128, 1e-9);
  const fb::SfmAccuracy self = fb::evaluate_sfm(gt, gt);
  EXPECT_LT(self.centre_max, 1e-9);
  EXPECT_NEAR(self.alignment.scale, 1.0, 1e-12);
}

// A model written by the real COLMAP mapper, in binary and (model_converter) text, gives the
// same poses; evaluated against itself it has no error.
TEST(SfmEvaluation, RealColmapModelsReadTheSameInBinaryAndText) {
  FB_REQUIRE_COLMAP();
  const std::string dir = fbtest::temp_dir("eval_sfm_real");
  const auto run = fbtest::run_command(fbtest::colmap_boost_path() +
                                       " pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR
                                       "/examples/scene --workspace_path " +
                                       dir + "/w --model sift --num_threads 2");
  ASSERT_EQ(run.status, 0) << run.output;
  const std::string model = dir + "/w/sparse/0";
  fs::create_directories(dir + "/txt");
  ASSERT_EQ(fbtest::run_command("QT_QPA_PLATFORM=offscreen colmap model_converter --input_path " +
                                model + " --output_path " + dir + "/txt --output_type TXT")
                .status,
            0);
  const auto binary = fb::read_colmap_poses(model);
  const auto text = fb::read_colmap_poses(dir + "/txt");
  ASSERT_EQ(binary.size(), 5U);
  ASSERT_EQ(text.size(), binary.size());
  std::map<std::string, fb::CameraPose> by_name;
  for (const auto& p : text) by_name[p.name] = p;
  for (const auto& p : binary) {
    ASSERT_EQ(by_name.count(p.name), 1U) << p.name;
    EXPECT_LT((by_name[p.name].centre - p.centre).norm(), 1e-6);
    EXPECT_LT((by_name[p.name].rotation - p.rotation).norm(), 1e-9);
  }
  const auto r = fbtest::run_command(fbtest::colmap_boost_path() + " eval_sfm --model_path " + dir +
                                     "/w/sparse --gt_path " + dir + "/txt");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("registered 5 / 5 images"), std::string::npos) << r.output;
}
