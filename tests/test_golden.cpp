// The authors' checkpoints, run by our engine, against the outputs of their implementation.
#include <sqlite3.h>

#include <filesystem>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

const char* kGoldenNpz = "golden/featurebooster_official_golden.npz";

std::string checkpoint(const std::string& model) {
  return fbtest::shared_dir() + "/weights/featurebooster-official/" + model + ".pth";
}

// Bits must agree except where the reference value is within `tolerance` of zero.
void expect_bits_equal(const fb::RowMatrixXu8& got, const fb::RowMatrixXu8& want,
                       const fb::RowMatrixXf* reference_values, float tolerance) {
  ASSERT_EQ(got.rows(), want.rows());
  ASSERT_EQ(got.cols(), want.cols());
  int differing = 0;
  for (Eigen::Index i = 0; i < got.rows(); ++i) {
    for (Eigen::Index c = 0; c < got.cols() * 8; ++c) {
      const bool a = ((got(i, c / 8) >> (c % 8)) & 1) != 0;
      const bool b = ((want(i, c / 8) >> (c % 8)) & 1) != 0;
      if (a == b) continue;
      if (reference_values != nullptr && std::abs((*reference_values)(i, c)) <= tolerance) continue;
      ++differing;
    }
  }
  EXPECT_EQ(differing, 0);
}

void check_golden(const fb::Booster& booster, const std::string& prefix) {
  const std::string npz = fbtest::shared_dir() + "/" + kGoldenNpz;
  const fb::RowMatrixXf desc = fbtest::read_npz_array(npz, prefix + "_desc_in").as_float();
  const fb::RowMatrixXf kpts = fbtest::read_npz_array(npz, prefix + "_kpts_in").as_float();
  const fb::RowMatrixXf want = fbtest::read_npz_array(npz, prefix + "_out").as_float();
  const fb::RowMatrixXf got = booster.boost(kpts, desc);
  ASSERT_EQ(got.rows(), want.rows());
  ASSERT_EQ(got.cols(), want.cols());
  const float max_error = (got - want).cwiseAbs().maxCoeff();
  std::cout << "[ golden ] " << prefix << " max |error| = " << max_error << '\n';
  EXPECT_LE(max_error, 1e-5F);
  if (booster.config().binary) {
    const fb::RowMatrixXu8 bits = fbtest::read_npz_array(npz, prefix + "_bits_packed").as_uint8();
    expect_bits_equal(booster.boost_binary(kpts, desc), bits, nullptr, 0.0F);
  }
}

}  // namespace

TEST(Golden, OfficialSiftBoostFMatchesAuthorsOutputs) {
  FB_REQUIRE_SHARED(kGoldenNpz);
  check_golden(fb::Booster::load(checkpoint("SIFT+Boost-F")), "SIFT_Boost_F");
}

TEST(Golden, OfficialSiftBoostBMatchesAuthorsOutputsAndBits) {
  FB_REQUIRE_SHARED(kGoldenNpz);
  check_golden(fb::Booster::load(checkpoint("SIFT+Boost-B")), "SIFT_Boost_B");
}

TEST(Golden, GoldenPixelPositionsFollowTheNormalisationRecipe) {
  FB_REQUIRE_SHARED(kGoldenNpz);
  const std::string npz = fbtest::shared_dir() + "/" + kGoldenNpz;
  fb::RowMatrixXf xy = fbtest::read_npz_array(npz, "SIFT_Boost_F_pixel_xy").as_float();
  const fb::RowMatrixXf kpts = fbtest::read_npz_array(npz, "SIFT_Boost_F_kpts_in").as_float();
  fb::normalize_xy(xy, 640, 480);
  EXPECT_LE((xy - kpts.leftCols(2)).cwiseAbs().maxCoeff(), 1e-6F);
}

TEST(Golden, ConvertedSafetensorsGiveTheSameOutputs) {
  FB_REQUIRE_SHARED(kGoldenNpz);
  const std::string dir = fbtest::temp_dir("golden_convert");
  for (const std::string model : {"SIFT+Boost-F", "SIFT+Boost-B"}) {
    const std::string out = dir + "/" + model + ".safetensors";
    const auto r = fbtest::run_command(fbtest::colmap_boost_path() + " convert --input_path '" +
                                       checkpoint(model) + "' --output_path '" + out + "'");
    ASSERT_EQ(r.status, 0) << r.output;
    // The configuration now travels in the file's metadata: load it under another name.
    const std::string renamed = dir + "/renamed.safetensors";
    std::filesystem::copy_file(out, renamed, std::filesystem::copy_options::overwrite_existing);
    const fb::Booster booster = fb::Booster::load(renamed);
    EXPECT_EQ(booster.config().name, model);
    check_golden(booster, model == "SIFT+Boost-F" ? "SIFT_Boost_F" : "SIFT_Boost_B");
  }
}

namespace {

struct ColmapImage {
  int width = 0;
  int height = 0;
  fb::RowMatrixXf keypoints;
  fb::RowMatrixXu8 descriptors;
};

// Reads one image's features straight from the COLMAP 3.8 database's blobs.
ColmapImage read_colmap_image(const std::string& db_path, int image_id) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  ColmapImage image;
  auto query = [&](const std::string& sql, auto&& row) {
    sqlite3_stmt* stmt = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt, nullptr), SQLITE_OK) << sql;
    sqlite3_bind_int(stmt, 1, image_id);
    ASSERT_EQ(sqlite3_step(stmt), SQLITE_ROW) << sql;
    row(stmt);
    sqlite3_finalize(stmt);
  };
  query(
      "SELECT c.width, c.height FROM images i JOIN cameras c ON i.camera_id = c.camera_id "
      "WHERE i.image_id = ?",
      [&](sqlite3_stmt* s) {
        image.width = sqlite3_column_int(s, 0);
        image.height = sqlite3_column_int(s, 1);
      });
  query("SELECT rows, cols, data FROM keypoints WHERE image_id = ?", [&](sqlite3_stmt* s) {
    image.keypoints.resize(sqlite3_column_int(s, 0), sqlite3_column_int(s, 1));
    std::memcpy(image.keypoints.data(), sqlite3_column_blob(s, 2),
                static_cast<std::size_t>(image.keypoints.size()) * 4);
  });
  query("SELECT rows, cols, data FROM descriptors WHERE image_id = ?", [&](sqlite3_stmt* s) {
    image.descriptors.resize(sqlite3_column_int(s, 0), sqlite3_column_int(s, 1));
    std::memcpy(image.descriptors.data(), sqlite3_column_blob(s, 2),
                static_cast<std::size_t>(image.descriptors.size()));
  });
  sqlite3_close(db);
  return image;
}

}  // namespace

TEST(Golden, ColmapBoatDatabaseThroughTheRecipesAndBothCheckpoints) {
  FB_REQUIRE_SHARED("golden/colmap-boat/database.db");
  const std::string dir = fbtest::shared_dir() + "/golden/colmap-boat/";
  const fb::Booster boost_f = fb::Booster::load(checkpoint("SIFT+Boost-F"));
  const fb::Booster boost_b = fb::Booster::load(checkpoint("SIFT+Boost-B"));
  for (int k = 1; k <= 2; ++k) {
    const std::string p = dir + "image" + std::to_string(k) + "_";
    const ColmapImage image = read_colmap_image(dir + "database.db", k);
    ASSERT_EQ(image.keypoints.cols(), 6);

    const fb::RowMatrixXf geometry =
        fb::geometry_from_colmap(image.keypoints, image.width, image.height);
    EXPECT_LE((geometry - fbtest::read_npy(p + "geometry.npy").as_float()).cwiseAbs().maxCoeff(),
              1e-5F);
    const fb::RowMatrixXf sift = fb::sift_from_uint8(image.descriptors);
    EXPECT_LE((sift - fbtest::read_npy(p + "sift_float.npy").as_float()).cwiseAbs().maxCoeff(),
              1e-6F);

    const fb::RowMatrixXf f = boost_f.boost(geometry, sift);
    const float max_error =
        (f - fbtest::read_npy(p + "SIFT_Boost_F.npy").as_float()).cwiseAbs().maxCoeff();
    std::cout << "[ golden ] boat image " << k << " (" << f.rows()
              << " keypoints) SIFT+Boost-F max |error| = " << max_error << '\n';
    EXPECT_LE(max_error, 1e-5F);

    const fb::RowMatrixXf b = boost_b.boost(geometry, sift);
    expect_bits_equal(fb::pack_signs(b), fbtest::read_npy(p + "SIFT_Boost_B_packed.npy").as_uint8(),
                      &b, 1e-5F);
  }
}
