// The evaluation verbs end to end: real COLMAP SIFT, OpenCV ORB, JSON in the documented shape.
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "colmap_fixture.hpp"
#include "featurebooster/featurebooster.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

// An HPatches-layout root made by the test: a viewpoint sequence (known homographies) and an
// illumination sequence (identity, brightness and contrast changes) from the bundled image.
std::string synthetic_hpatches() {
  const std::string root = fbtest::temp_dir("hpatches_synthetic");
  const cv::Mat base =
      cv::imread(FEATUREBOOSTER_SOURCE_DIR "/examples/shapes.png", cv::IMREAD_GRAYSCALE);
  fs::create_directories(root + "/v_shapes");
  fs::create_directories(root + "/i_shapes");
  fs::create_directories(root + "/not_a_sequence");
  cv::imwrite(root + "/v_shapes/1.png", base);
  cv::Mat colour;  // .ppm holds colour
  cv::cvtColor(base, colour, cv::COLOR_GRAY2BGR);
  cv::imwrite(root + "/i_shapes/1.ppm", colour);
  const double warps[2][9] = {{0.97, 0.04, 10, -0.03, 0.98, 6, 1e-5, 2e-5, 1},
                              {1.04, -0.05, -15, 0.04, 1.01, -4, -2e-5, 1e-5, 1}};
  for (int k = 0; k < 2; ++k) {
    const cv::Mat H(3, 3, CV_64F, const_cast<double*>(warps[k]));
    cv::Mat warped, bright;
    cv::warpPerspective(base, warped, H, base.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    cv::imwrite(root + "/v_shapes/" + std::to_string(k + 2) + ".png", warped);
    std::ofstream hv(root + "/v_shapes/H_1_" + std::to_string(k + 2));
    for (int i = 0; i < 9; ++i) hv << warps[k][i] << (i % 3 == 2 ? '\n' : ' ');
    colour.convertTo(bright, -1, 0.8 + 0.3 * k, 20.0 * k);
    cv::imwrite(root + "/i_shapes/" + std::to_string(k + 2) + ".ppm", bright);
    std::ofstream(root + "/i_shapes/H_1_" + std::to_string(k + 2)) << "1 0 0\n0 1 0\n0 0 1\n";
  }
  return root;
}

}  // namespace

TEST(EvalHpatches, SyntheticSequencesGiveTheDocumentedJsonAndPlot) {
  FB_REQUIRE_COLMAP();
  const std::string root = synthetic_hpatches();
  const std::string dir = fbtest::temp_dir("eval_hpatches");
  const std::string model = fbtest::self_made_sift_model(dir, "SIFT+Boost-B");
  const auto r = colmap_boost("eval_hpatches --dataset_path " + root +
                              " --method sift --method orb --method " + model + " --output_path " +
                              dir + "/r.json --plot_path " + dir + "/mma.png");
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(dir + "/r.json"));
  EXPECT_EQ(j["thresholds"], nlohmann::json({1, 2, 3, 4, 5, 6, 7, 8, 9, 10}));
  ASSERT_EQ(j["methods"].size(), 3U);
  for (const std::string& m : {std::string("sift"), std::string("orb"), model}) {
    SCOPED_TRACE(m);
    const auto& e = j["methods"].at(m);  // keyed exactly as given
    EXPECT_GT(e["num_features"].get<double>(), 100.0);
    EXPECT_GT(e["num_matches"].get<double>(), 50.0);
    for (const char* category : {"all", "illumination", "viewpoint"}) {
      ASSERT_EQ(e["mma"][category].size(), 10U) << category;
      for (std::size_t t = 1; t < 10; ++t) {
        EXPECT_GE(e["mma"][category][t].get<double>(), e["mma"][category][t - 1].get<double>());
      }
    }
  }
  // Exact homographies of a synthetic scene: raw SIFT and ORB are almost always right at 10 px.
  EXPECT_GT(j["methods"]["sift"]["mma"]["viewpoint"][9].get<double>(), 0.8);
  EXPECT_GT(j["methods"]["orb"]["mma"]["illumination"][9].get<double>(), 0.8);
  const cv::Mat plot = cv::imread(dir + "/mma.png");
  EXPECT_GT(plot.cols, 1000);
}

TEST(EvalHpatches, MissingCategoryGivesAnEmptyList) {
  FB_REQUIRE_SHARED("data/dev-eval/hpatches-style/v_boat");
  const std::string dir = fbtest::temp_dir("eval_boat");
  const auto r =
      colmap_boost("eval_hpatches --dataset_path " + fbtest::shared_dir() +
                   "/data/dev-eval/hpatches-style --method orb --output_path " + dir + "/r.json");
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(dir + "/r.json"));
  EXPECT_TRUE(j["methods"]["orb"]["mma"]["illumination"].empty());
  EXPECT_EQ(j["methods"]["orb"]["mma"]["viewpoint"].size(), 10U);
  EXPECT_GT(j["methods"]["orb"]["mma"]["all"][2].get<double>(), 0.5);  // boat, MMA@3
}

// Needs no data: refused before anything is extracted.
TEST(EvalHpatches, FoldersWithoutSequencesAndUnknownMethodsAreRefused) {
  const std::string dir = fbtest::temp_dir("eval_refused");
  const auto empty = colmap_boost("eval_hpatches --dataset_path " + dir +
                                  " --method orb --output_path " + dir + "/x.json");
  EXPECT_NE(empty.status, 0);
  EXPECT_NE(empty.output.find("no HPatches sequences"), std::string::npos) << empty.output;
  // A sequence the method would run on: the name is refused before any image is read.
  fs::create_directories(dir + "/v_x");
  for (const char* image : {"/v_x/1.png", "/v_x/2.png"}) fbtest::write_bytes(dir + image, "");
  std::ofstream(dir + "/v_x/H_1_2") << "1 0 0\n0 1 0\n0 0 1\n";
  const auto unknown = colmap_boost("eval_hpatches --dataset_path " + dir +
                                    " --method surf --output_path " + dir + "/x.json");
  EXPECT_NE(unknown.status, 0);
  EXPECT_NE(unknown.output.find("surf"), std::string::npos) << unknown.output;
  EXPECT_FALSE(fs::exists(dir + "/x.json"));
}

TEST(EvalPairs, ScanNetPairsGiveAucsInTheDocumentedJson) {
  FB_REQUIRE_COLMAP();
  FB_REQUIRE_SHARED("data/dev-eval/scannet-pairs/pairs_with_gt.txt");
  const std::string dir = fbtest::temp_dir("eval_pairs");
  const std::string s = fbtest::shared_dir() + "/data/dev-eval/scannet-pairs";
  const auto r =
      colmap_boost("eval_pairs --pairs_path " + s + "/pairs_with_gt.txt --image_path " + s +
                   "/images --method sift --method orb --output_path " + dir + "/r.json");
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(dir + "/r.json"));
  for (const char* m : {"sift", "orb"}) {
    const auto& e = j["methods"].at(m);
    double previous = 0.0;
    for (const char* t : {"5", "10", "20"}) {
      const double auc = e["auc"].at(t).get<double>();
      EXPECT_GE(auc, previous) << m << " " << t;  // AUC grows with the threshold
      EXPECT_LE(auc, 1.0);
      previous = auc;
    }
    EXPECT_GT(e["num_matches"].get<double>(), 5.0);
    EXPECT_LE(e["num_inliers"].get<double>(), e["num_matches"].get<double>());
  }
}

// Real pairs of a calibrated scene, small enough to be quick: labels from the known cameras
// must find the correct matches (a wrong camera convention gives an accuracy near 0).
TEST(EvalMultiview, CalibratedSceneGivesAccuraciesInTheDocumentedJson) {
  FB_REQUIRE_COLMAP();
  FB_REQUIRE_SHARED("data/multiview-gt/entry-P10/gt/0000.jpg.camera");
  const std::string dir = fbtest::temp_dir("eval_multiview");
  const auto r = colmap_boost("eval_multiview --scene_path " + fbtest::shared_dir() +
                              "/data/multiview-gt/entry-P10 --scale 0.25 --method sift --method "
                              "orb --output_path " +
                              dir + "/r.json");
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(dir + "/r.json"));
  EXPECT_GE(j["num_pairs"].get<int>(), 20);  // the ten views overlap pairwise, mostly
  EXPECT_LE(j["num_pairs"].get<int>(), 45);
  for (const char* m : {"sift", "orb"}) {
    const auto& e = j["methods"].at(m);
    EXPECT_GT(e["mma3"].get<double>(), 0.2) << m;
    EXPECT_LE(e["mma3"].get<double>(), 1.0) << m;
    EXPECT_GT(e["num_correct"].get<double>(), 20.0) << m;
    EXPECT_LE(e["num_correct"].get<double>(), e["num_matches"].get<double>()) << m;
  }
  // A folder without gt/ is refused with what it needs.
  const auto bad = colmap_boost("eval_multiview --scene_path " + dir + " --method sift " +
                                "--output_path " + dir + "/bad.json");
  EXPECT_NE(bad.status, 0);
  EXPECT_NE(bad.output.find("images/ and gt/NAME.camera"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(dir + "/bad.json"));
}

TEST(DrawMatches, HomographyGroundTruthColoursTheMatches) {
  FB_REQUIRE_COLMAP();
  const std::string root = synthetic_hpatches();
  const std::string dir = fbtest::temp_dir("draw_matches");
  const auto r =
      colmap_boost("draw_matches --image_path1 " + root + "/v_shapes/1.png --image_path2 " + root +
                   "/v_shapes/2.png --homography_path " + root + "/v_shapes/H_1_2 --method sift" +
                   " --output_path " + dir + "/m.png");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("correct"), std::string::npos);
  const cv::Mat m = cv::imread(dir + "/m.png");
  EXPECT_EQ(m.cols, 1280);
  const auto bad = colmap_boost("draw_matches --method sift --output_path " + dir + "/n.png");
  EXPECT_NE(bad.status, 0);
  EXPECT_FALSE(fs::exists(dir + "/n.png"));
}
