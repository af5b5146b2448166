// colmap_boost inside a real COLMAP workflow: databases written by the real colmap binary.

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>

#include "colmap_fixture.hpp"
#include "featurebooster/colmap/eth_features.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/featurebooster.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// Bytes and, where the schema has it, COLMAP 4's descriptors.type.
bool same_blob(const fb::DescriptorBlob& a, const fb::DescriptorBlob& b) {
  return a.rows == b.rows && a.cols == b.cols && a.data == b.data && a.type == b.type;
}

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

fbtest::CommandResult colmap(const std::string& binary, const std::string& args) {
  return fbtest::run_command("QT_QPA_PLATFORM=offscreen " + binary + " " + args);
}

fb::RowMatrixXu8 as_u8(const fb::DescriptorBlob& b) {
  return Eigen::Map<const fb::RowMatrixXu8>(b.data.data(), b.rows, b.cols);
}

std::int64_t count_rows(const std::string& db, const std::string& sql) {
  return fbtest::Sql(db).integer(sql);
}

// The boosted blobs must be exactly what the library gives for the same inputs.
void expect_boosted_like_direct_call(const std::string& db_path,
                                     const std::map<fb::image_t, fb::DescriptorBlob>& original,
                                     const fb::Booster& booster) {
  const fb::ColmapDatabase db(db_path, fb::ColmapDatabase::Mode::kReadOnly);
  for (const auto& im : db.images()) {
    SCOPED_TRACE(im.name);
    const fb::RowMatrixXf g =
        fb::geometry_from_colmap(db.keypoints(im.image_id), im.width, im.height);
    const fb::RowMatrixXf d = fb::sift_input_from_uint8(booster.config().descriptor_input,
                                                        as_u8(original.at(im.image_id)));
    const fb::DescriptorBlob got = db.descriptors(im.image_id);
    if (booster.config().binary) {
      const fb::RowMatrixXu8 want = booster.boost_binary(g, d);
      ASSERT_EQ(got.cols, booster.config().output_dim / 8);
      ASSERT_EQ(got.cols, want.cols());
      EXPECT_EQ(0, std::memcmp(got.data.data(), want.data(), got.data.size()));
    } else {
      const fb::RowMatrixXf want = booster.boost(g, d);
      ASSERT_EQ(got.cols, want.cols() * 4);
      EXPECT_EQ(0, std::memcmp(got.data.data(), want.data(), got.data.size()));
    }
  }
}

// A fresh folder named after the running test (with its binary): ctest runs them in parallel.
std::string test_dir() {
  std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
  std::replace(name.begin(), name.end(), '/', '-');
  return fbtest::temp_dir(name);
}

// Every test runs on a database from each COLMAP binary (fbtest::colmap_binaries()).
class Colmap : public ::testing::TestWithParam<fbtest::ColmapBinary> {
 protected:
  void SetUp() override {
    FB_REQUIRE_COLMAP_BINARY(GetParam());
    dir_ = test_dir();
    db_ = fbtest::fresh_sift_database(dir_ + "/database.db", binary());
    original_ = fbtest::all_descriptors(db_);
    typed_ = fb::ColmapDatabase(db_, fb::ColmapDatabase::Mode::kReadOnly).has_descriptor_types();
  }
  const std::string& binary() const { return GetParam().path; }
  std::string colmap_path() const { return " --colmap_path " + binary(); }
  // Every image's descriptors.type, where the schema has the column, is `type`.
  void expect_types(const std::string& db, int type) const {
    for (const auto& [id, blob] : fbtest::all_descriptors(db)) {
      EXPECT_EQ(blob.type.has_value(), typed_) << id;
      if (typed_) {
        EXPECT_EQ(*blob.type, type) << id;
      }
    }
  }
  std::string dir_;
  std::string db_;
  std::map<fb::image_t, fb::DescriptorBlob> original_;
  bool typed_ = false;
};

}  // namespace

TEST_P(Colmap, BoostWritesWhatTheLibraryComputesAndRestoreBringsBackTheBytes) {
  // SIFT+Boost-B512: 64-byte rows, the widest binary descriptor the registry has.
  for (const std::string base : {"SIFT+Boost-F", "SIFT+Boost-B", "SIFT+Boost-B512"}) {
    SCOPED_TRACE(base);
    const std::string model = fbtest::self_made_sift_model(dir_, base);
    const auto r = colmap_boost("boost --database_path " + db_ + " --model " + model);
    ASSERT_EQ(r.status, 0) << r.output;
    EXPECT_NE(r.output.find("boost: 4 / 4 images"), std::string::npos) << r.output;  // progress
    expect_boosted_like_direct_call(db_, original_, fb::Booster::load(model));
    const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
    EXPECT_EQ(db.descriptor_state().kind, base == "SIFT+Boost-F" ? "float32" : "binary");
    EXPECT_EQ(db.descriptor_state().model, base);
    // COLMAP 4's own matchers must refuse the boosted rows rather than read them as SIFT.
    expect_types(db_, fb::kColmapUndefinedDescriptors);

    const auto again = colmap_boost("boost --database_path " + db_ + " --model " + model);
    EXPECT_NE(again.status, 0);
    EXPECT_NE(again.output.find("already boosted"), std::string::npos) << again.output;

    ASSERT_EQ(colmap_boost("restore --database_path " + db_).status, 0);
    const auto restored = fbtest::all_descriptors(db_);
    for (const auto& [id, blob] : original_) EXPECT_TRUE(same_blob(restored.at(id), blob)) << id;
    expect_types(db_, fb::kColmapSiftDescriptors);
    EXPECT_EQ(
        count_rows(db_, "SELECT COUNT(*) FROM sqlite_master WHERE name LIKE 'featurebooster%'"), 0);
  }
}

TEST_P(Colmap, OfficialCheckpointBoostsTheDatabaseLikeTheLibrary) {
  FB_REQUIRE_SHARED("weights/featurebooster-official/SIFT+Boost-F.pth");
  const std::string model =
      fbtest::shared_dir() + "/weights/featurebooster-official/SIFT+Boost-F.pth";
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  expect_boosted_like_direct_call(db_, original_, fb::Booster::load(model));
}

TEST_P(Colmap, OutputDatabaseLeavesTheInputUntouched) {
  const std::string before = fbtest::read_bytes(db_);
  const std::string out = dir_ + "/boosted.db";
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-B");
  const auto r = colmap_boost("boost --database_path " + db_ + " --model " + model +
                              " --output_database_path " + out);
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(fbtest::read_bytes(db_), before);
  EXPECT_TRUE(fb::ColmapDatabase(out, fb::ColmapDatabase::Mode::kReadOnly).is_boosted());
  EXPECT_FALSE(fs::exists(out + ".tmp-featurebooster"));
  const auto exists = colmap_boost("boost --database_path " + db_ + " --model " + model +
                                   " --output_database_path " + out);
  EXPECT_NE(exists.status, 0);
}

TEST_P(Colmap, FailureHalfwayLeavesTheDatabaseAsItWas) {
  fb::BoostDatabaseOptions o;
  o.database_path = db_;
  o.model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  // A progress callback that throws cancels the boost after its writes, before the commit.
  o.progress = [](std::size_t done, std::size_t) {
    if (done >= 2) throw fb::Error("cancelled after " + std::to_string(done) + " images");
  };
  o.num_threads = 1;
  EXPECT_THROW(fb::boost_database(o), fb::Error);
  const auto after = fbtest::all_descriptors(db_);
  for (const auto& [id, blob] : original_) EXPECT_TRUE(same_blob(after.at(id), blob)) << id;
  EXPECT_FALSE(fb::ColmapDatabase(db_, fb::ColmapDatabase::Mode::kReadOnly).is_boosted());
  // With an output path, nothing is left behind either.
  o.output_database_path = dir_ + "/out.db";
  EXPECT_THROW(fb::boost_database(o), fb::Error);
  EXPECT_FALSE(fs::exists(o.output_database_path));
  EXPECT_FALSE(fs::exists(o.output_database_path + ".tmp-featurebooster"));
}

TEST_P(Colmap, KilledBoostLeavesTheDatabaseWholeEitherWay) {
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  // 60 copies of each image, so that the boost's write transaction lasts long enough for a kill
  // to land inside it.
  const std::string master = fbtest::fresh_sift_database(dir_ + "/kill-master.db", binary());
  std::string copies;
  for (const char* name : {"images", "keypoints", "descriptors"}) {
    const std::string table = name;
    copies += "CREATE TEMP TABLE base AS SELECT * FROM " + table + ";";
    for (int k = 1; k < 60; ++k) {
      const std::string n = std::to_string(k);
      copies += "CREATE TEMP TABLE copy AS SELECT * FROM base; UPDATE copy SET image_id = " +
                std::string("image_id + 1000 * ") + n +
                (table == "images" ? ", name = name || '-" + n + "'" : "") + "; INSERT INTO " +
                table + " SELECT * FROM copy; DROP TABLE copy;";
    }
    copies += "DROP TABLE base;";
  }
  fbtest::exec_sql(master, copies);
  const auto originals = fbtest::all_descriptors(master);
  ASSERT_EQ(originals.size(), 240U);
  const std::string boost = " " + fbtest::colmap_boost_path() + " boost --num_threads 1 --model " +
                            model + " --database_path ";
  // How long a whole boost takes here; the kills land at fractions of it.
  const std::string timed = dir_ + "/timed.db";
  fs::copy_file(master, timed);
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(fbtest::run_command(boost.substr(1) + timed).status, 0);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  int killed_inside = 0;  // kills that came after the first batch's writes, before the commit
  for (const double fraction : {0.02, 0.3, 0.5, 0.7, 0.9}) {
    const std::string db = dir_ + "/kill.db";
    fs::remove(db);
    fs::copy_file(master, db);
    const auto r =
        fbtest::run_command("timeout -s KILL " + std::to_string(fraction * seconds) + boost + db);
    EXPECT_EQ(
        count_rows(db, "SELECT COUNT(*) FROM pragma_integrity_check WHERE integrity_check = 'ok'"),
        1);
    const bool boosted = fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly).is_boosted();
    const auto now = fbtest::all_descriptors(db);
    for (const auto& [id, blob] : originals) {
      // Never a mixture: all original, or all boosted (float32 blobs of 512 bytes a row).
      EXPECT_EQ(same_blob(now.at(id), blob), !boosted) << "at " << fraction << " image " << id;
    }
    if (!boosted && r.output.find("boost: ") != std::string::npos) ++killed_inside;
  }
  EXPECT_GT(killed_inside, 0) << "no kill landed inside the write transaction (a whole boost took "
                              << seconds << " s)";
}

TEST_P(Colmap, NewerSchemasAreReadAndPreserved) {
  // Tables and columns a later COLMAP may add, beside those of the binary's own schema.
  fbtest::exec_sql(db_,
                   "CREATE TABLE future_table (id INTEGER PRIMARY KEY, value INTEGER);"
                   "INSERT INTO future_table VALUES (7, 1);"
                   "ALTER TABLE images ADD COLUMN future_id INTEGER DEFAULT 7;"
                   "ALTER TABLE descriptors ADD COLUMN future_flag INTEGER DEFAULT 3;");
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-B");
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  ASSERT_EQ(colmap_boost("restore --database_path " + db_).status, 0);
  EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM future_table WHERE value = 1"), 1);
  EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM images WHERE future_id = 7"), 4);
  EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM descriptors WHERE future_flag = 3"), 4);
  const auto restored = fbtest::all_descriptors(db_);
  for (const auto& [id, blob] : original_) EXPECT_TRUE(same_blob(restored.at(id), blob)) << id;
}

// colmap_boost 0.1.0 kept the originals without a type column (it boosted only databases
// without descriptors.type): restore still puts them back.
TEST_P(Colmap, ADatabaseBoostedByTheFirstReleaseIsRestored) {
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  fbtest::exec_sql(db_, "ALTER TABLE featurebooster_original_descriptors DROP COLUMN type");
  ASSERT_EQ(colmap_boost("restore --database_path " + db_).status, 0);
  const auto restored = fbtest::all_descriptors(db_);
  for (const auto& [id, blob] : original_) {
    EXPECT_EQ(restored.at(id).data, blob.data) << id;
    EXPECT_EQ(restored.at(id).type, blob.type) << id;  // SIFT where the column exists
  }
}

// A COLMAP 3.8 database that COLMAP 4 opened gains descriptors.type (NOT NULL DEFAULT 0).
void add_type_column_as_colmap4_does(const std::string& db) {
  if (!fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly).has_descriptor_types()) {
    fbtest::exec_sql(db, "ALTER TABLE descriptors ADD COLUMN type INTEGER NOT NULL DEFAULT 0");
  }
}

TEST_P(Colmap, NonSiftDescriptorsAreRefusedByName) {
  add_type_column_as_colmap4_does(db_);
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  // COLMAP 4's learned features (ALIKED) on one image.
  fbtest::exec_sql(
      db_, "UPDATE descriptors SET type = " + std::to_string(fb::kColmapAlikedN16RotDescriptors) +
               " WHERE image_id = 2");
  const std::string aliked = fbtest::read_bytes(db_);
  for (const std::string& verb : {"boost --model " + model, std::string("match --verify 0")}) {
    const auto r = colmap_boost(verb + " --database_path " + db_);
    EXPECT_NE(r.status, 0) << verb;
    EXPECT_TRUE(fbtest::contains(r.output, "ALIKED_N16ROT")) << verb;
    EXPECT_TRUE(fbtest::contains(r.output, "SIFT only")) << verb;
    EXPECT_EQ(fbtest::read_bytes(db_), aliked) << verb;  // nothing written
  }
  // Float32 rows (512 bytes) another tool left UNDEFINED, without our state table.
  fbtest::exec_sql(db_,
                   "UPDATE descriptors SET type = -1, rows = rows / 4, cols = 512, "
                   "data = substr(data, 1, (rows / 4) * 512) WHERE image_id = 2");
  const auto r = colmap_boost("boost --model " + model + " --database_path " + db_);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(fbtest::contains(r.output, "UNDEFINED"));
}

TEST_P(Colmap, BoostedDatabaseStillOpensInColmapTools) {
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  ASSERT_EQ(colmap(binary(), "database_creator --database_path " + dir_ + "/empty.db").status, 0);
  const auto merged =
      colmap(binary(), "database_merger --database_path1 " + db_ + " --database_path2 " + dir_ +
                           "/empty.db --merged_database_path " + dir_ + "/merged.db");
  ASSERT_EQ(merged.status, 0) << merged.output;
  const auto after = fbtest::all_descriptors(dir_ + "/merged.db");
  EXPECT_EQ(after.size(), 4U);
  EXPECT_EQ(after.begin()->second.cols, 512);
}

namespace {

// Brute force: nearest and second nearest by double-precision distance.
fb::MatchList reference_matches(const fb::RowMatrixXf& a, const fb::RowMatrixXf& b, double ratio) {
  auto nearest = [](const fb::RowMatrixXf& x, const fb::RowMatrixXf& y, Eigen::Index i,
                    double& best, double& second) {
    Eigen::Index arg = -1;
    best = second = 1e300;
    for (Eigen::Index j = 0; j < y.rows(); ++j) {
      const double d = (x.row(i).cast<double>() - y.row(j).cast<double>()).norm();
      if (d < best) {
        second = best;
        best = d;
        arg = j;
      } else if (d < second) {
        second = d;
      }
    }
    return arg;
  };
  fb::MatchList out;
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    double best = 0, second = 0, back_best = 0, back_second = 0;
    const Eigen::Index j = nearest(a, b, i, best, second);
    if (j < 0 || !(best < ratio * second)) continue;
    if (nearest(b, a, j, back_best, back_second) != i) continue;
    out.push_back({static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)});
  }
  return out;
}

}  // namespace

TEST_P(Colmap, MatchWritesPairIdsAndTheRatioTestResultThenColmapVerifies) {
  const auto r = colmap_boost("match --database_path " + db_ + " --max_ratio 0.8 --cross_check 1" +
                              colmap_path());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("pairs/s"), std::string::npos);
  // The binary's own verification: geometric_verifier from COLMAP 3.13 on.
  EXPECT_TRUE(
      fbtest::contains(r.output, fbtest::colmap_dialect_of(binary()).has_geometric_verifier()
                                     ? "verified with colmap geometric_verifier"
                                     : "verified with colmap matches_importer"));
  const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
  const auto images = db.images();
  EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM matches"), 6);
  int verified = 0;
  for (std::size_t i = 0; i < images.size(); ++i) {
    for (std::size_t j = i + 1; j < images.size(); ++j) {
      const auto id1 = images[i].image_id;
      const auto id2 = images[j].image_id;
      EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM matches WHERE pair_id = " +
                                    std::to_string(2147483647LL * id1 + id2)),
                1);
      const fb::RowMatrixXf d1 = fb::sift_from_uint8(as_u8(original_.at(id1)));
      const fb::RowMatrixXf d2 = fb::sift_from_uint8(as_u8(original_.at(id2)));
      const fb::MatchList got = db.read_matches(id1, id2);
      EXPECT_EQ(got, reference_matches(d1, d2, 0.8)) << id1 << "-" << id2;
      for (const auto& m : got) {
        EXPECT_LT(m[0], d1.rows());
        EXPECT_LT(m[1], d2.rows());
      }
      // COLMAP's inliers are some of our matches, read the same from either side.
      const auto geometry = db.read_two_view_geometry(id1, id2);
      if (!geometry || geometry->inlier_matches.empty()) continue;
      ++verified;
      for (const auto& m : geometry->inlier_matches) {
        EXPECT_NE(std::find(got.begin(), got.end(), m), got.end());
      }
      const auto reversed = db.read_two_view_geometry(id2, id1);
      ASSERT_EQ(reversed->inlier_matches.size(), geometry->inlier_matches.size());
      if (!geometry->inlier_matches.empty()) {
        EXPECT_EQ(reversed->inlier_matches[0][0], geometry->inlier_matches[0][1]);
      }
    }
  }
  // COLMAP's verification found geometry for the warped views (a plane: homographies).
  EXPECT_GE(db.inlier_statistics().first, 3);
  EXPECT_EQ(verified, db.inlier_statistics().first);
}

TEST_P(Colmap, BinaryMatchingUsesTheHammingDistanceTest) {
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-B");
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  const auto r = colmap_boost("match --database_path " + db_ +
                              " --max_distance 60 --max_ratio 1 --cross_check 0 --verify 0");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("binary, Hamming"), std::string::npos) << r.output;
  const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
  const auto images = db.images();
  const fb::RowMatrixXu8 a = as_u8(db.descriptors(images[0].image_id));
  const fb::RowMatrixXu8 b = as_u8(db.descriptors(images[1].image_id));
  const fb::MatchList got = db.read_matches(images[0].image_id, images[1].image_id);
  std::size_t expected = 0;
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    int best = 1 << 20;
    for (Eigen::Index j = 0; j < b.rows(); ++j) {
      int d = 0;
      for (Eigen::Index k = 0; k < 32; ++k)
        d += __builtin_popcount(static_cast<unsigned>(a(i, k) ^ b(j, k)));
      best = std::min(best, d);
    }
    if (best <= 60) ++expected;
  }
  EXPECT_EQ(got.size(), expected);
  // Reversed pair order reads the same matches swapped.
  const fb::MatchList reversed = db.read_matches(images[1].image_id, images[0].image_id);
  ASSERT_EQ(reversed.size(), got.size());
  if (!got.empty()) {
    EXPECT_EQ(reversed[0][0], got[0][1]);
  }
}

fb::RowMatrixXf as_floats(const fb::DescriptorBlob& b) {
  fb::RowMatrixXf out(b.rows, b.cols / 4);
  std::memcpy(out.data(), b.data.data(), b.data.size());
  return out;
}

TEST_P(Colmap, AModelOutsideTheRegistryKeepsItsOwnMatchDefaults) {
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.name = "my-booster";
  c.attentional_layers = 2;
  c.match = {0.7, std::nullopt};
  const std::string model = dir_ + "/my-booster.safetensors";
  fb::save_model(model, c, fb::random_weights(c, 5));
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model).status, 0);
  const auto state =
      fb::ColmapDatabase(db_, fb::ColmapDatabase::Mode::kReadOnly).descriptor_state();
  ASSERT_TRUE(state.match.has_value());
  EXPECT_EQ(state.match->max_ratio, 0.7);
  EXPECT_FALSE(state.match->max_distance.has_value());

  const auto r = colmap_boost("match --database_path " + db_ + " --verify 0");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fbtest::contains(r.output, "ratio 0.7")) << r.output;
  const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
  const auto images = db.images();
  const fb::RowMatrixXf a = as_floats(db.descriptors(images[0].image_id));
  const fb::RowMatrixXf b = as_floats(db.descriptors(images[1].image_id));
  const fb::MatchList got = db.read_matches(images[0].image_id, images[1].image_id);
  EXPECT_EQ(got, reference_matches(a, b, 0.7));
  EXPECT_NE(got, reference_matches(a, b, 1.0));  // what the model's name alone gave

  // A damaged value is refused by name rather than matched with other tests.
  fbtest::exec_sql(db_,
                   "UPDATE featurebooster_state SET value = '{\"max_ratio\": 2}' "
                   "WHERE key = 'match'");
  const auto bad = colmap_boost("match --database_path " + db_ + " --verify 0");
  EXPECT_NE(bad.status, 0);
  EXPECT_TRUE(fbtest::contains(bad.output, "featurebooster_state holds match")) << bad.output;
}

TEST_P(Colmap, PairsListMatchesOnlyThosePairs) {
  const std::string list = dir_ + "/pairs.txt";
  std::ofstream(list) << "view1.png view3.png\n\nview2.png view4.png\n";
  const auto r = colmap_boost("match --database_path " + db_ +
                              " --match_type pairs --match_list_path " + list + " --verify 0");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(count_rows(db_, "SELECT COUNT(*) FROM matches"), 2);
  std::ofstream(list) << "view1.png nosuch.png\n";
  const auto bad = colmap_boost("match --database_path " + db_ +
                                " --match_type pairs --match_list_path " + list + " --verify 0");
  EXPECT_NE(bad.status, 0);
  EXPECT_NE(bad.output.find("nosuch.png"), std::string::npos);
}

TEST_P(Colmap, EthExportImportRoundTrip) {
  const std::string model = fbtest::self_made_sift_model(dir_, "SIFT+Boost-B");
  const std::string boosted = dir_ + "/boosted.db";
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model +
                         " --output_database_path " + boosted)
                .status,
            0);
  for (const std::string& source : {db_, boosted}) {
    SCOPED_TRACE(source);
    const std::string out = dir_ + "/eth-" + fs::path(source).stem().string();
    ASSERT_EQ(colmap_boost("export --database_path " + source + " --output_path " + out).status, 0);
    const fb::RowMatrixXf k = fb::read_feature_matrix(out + "/keypoints/view1.png.bin");
    const fb::RowMatrixXf d = fb::read_feature_matrix(out + "/descriptors/view1.png.bin");
    EXPECT_EQ(k.cols(), 4);
    EXPECT_EQ(d.cols(), source == boosted ? 256 : 128);
    const std::string target = fbtest::fresh_sift_database(dir_ + "/target.db", binary());
    const auto r = colmap_boost("import --database_path " + target + " --input_path " + out);
    ASSERT_EQ(r.status, 0) << r.output;
    const auto want = fbtest::all_descriptors(source);
    const auto got = fbtest::all_descriptors(target);
    for (const auto& [id, blob] : want) EXPECT_TRUE(same_blob(got.at(id), blob)) << id;
    EXPECT_EQ(
        fb::ColmapDatabase(target, fb::ColmapDatabase::Mode::kReadOnly).descriptor_state().kind,
        source == boosted ? "binary" : "sift_uint8");
  }
}

TEST_P(Colmap, BadInputsAreRefused) {
  fbtest::write_bytes(dir_ + "/not.db", "hello");
  EXPECT_NE(colmap_boost("boost --database_path " + dir_ + "/not.db --model SIFT+Boost-F").status,
            0);
  fb::ModelConfig orb = fb::registry_model("ORB+Boost-B");
  orb.attentional_layers = 1;
  fb::save_model(dir_ + "/orb.safetensors", orb, fb::random_weights(orb, 1));
  const auto r =
      colmap_boost("boost --database_path " + db_ + " --model " + dir_ + "/orb.safetensors");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("SIFT"), std::string::npos) << r.output;
  EXPECT_NE(colmap_boost("restore --database_path " + db_).status, 0);  // nothing to restore
}

INSTANTIATE_TEST_SUITE_P(Binaries, Colmap, ::testing::ValuesIn(fbtest::colmap_binaries()),
                         fbtest::colmap_binary_label);

namespace {

std::string scene_dir() { return FEATUREBOOSTER_SOURCE_DIR "/examples/scene"; }

// "Registered images: N" of `colmap model_analyzer` on `model`; -1 when it fails.
int registered_images(const std::string& binary, const std::string& model) {
  const auto r = colmap(binary, "model_analyzer --path " + model);
  std::smatch m;
  if (r.status != 0 ||
      !std::regex_search(r.output, m, std::regex("Registered images: *([0-9]+)"))) {
    return -1;
  }
  return std::stoi(m[1]);
}

}  // namespace

// The bundled scene end to end with each COLMAP binary and the project's own SIFT+Boost-F.
class ColmapScene : public ::testing::TestWithParam<fbtest::ColmapBinary> {
 protected:
  void SetUp() override {
    FB_REQUIRE_COLMAP_BINARY(GetParam());
    dir_ = test_dir();
  }
  std::string dir_;
};

TEST_P(ColmapScene, PipelineRegistersEveryImageWithSiftBoostF) {
  const std::string w = dir_ + "/ws";
  const auto r = colmap_boost(
      "pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR "/examples/scene --workspace_path " + w +
      " --model SIFT+Boost-F --num_threads 2 --colmap_path " + GetParam().path);
  ASSERT_EQ(r.status, 0) << r.output;
  const ColmapDialect dialect = fbtest::colmap_dialect_of(GetParam().path);
  EXPECT_TRUE(fbtest::contains(r.output, "pipeline: COLMAP " + to_string(*dialect.version())));
  const nlohmann::json s = nlohmann::json::parse(std::ifstream(w + "/stats.json"));
  EXPECT_EQ(s["num_images"], 5);
  EXPECT_EQ(s["num_reg_images"], 5);
  EXPECT_GT(s["num_sparse_points"].get<int>(), 500);
  EXPECT_GE(s["num_inlier_pairs"].get<int>(), 8);
}

TEST_P(ColmapScene, ABoostedDatabaseIsMatchedVerifiedMappedAndRestoredByteExact) {
  const std::string& binary = GetParam().path;
  const std::string db = fbtest::fresh_scene_database(dir_ + "/database.db", binary);
  const auto original = fbtest::all_descriptors(db);
  const bool typed =
      fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly).has_descriptor_types();
  ASSERT_EQ(colmap_boost("boost --model SIFT+Boost-F --database_path " + db).status, 0);
  for (const auto& [id, blob] : fbtest::all_descriptors(db)) {
    EXPECT_EQ(blob.cols, 512) << id;
    if (typed) {
      EXPECT_EQ(blob.type, fb::kColmapUndefinedDescriptors) << id;
    }
  }
  const auto matched =
      colmap_boost("match --num_threads 2 --database_path " + db + " --colmap_path " + binary);
  ASSERT_EQ(matched.status, 0) << matched.output;
  const auto [pairs, inliers] =
      fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly).inlier_statistics();
  EXPECT_GE(pairs, 8);
  EXPECT_GT(inliers, 1000);
  fs::create_directories(dir_ + "/sparse");
  const auto mapped = fbtest::run_colmap_binary(
      binary, "mapper",
      {"--database_path", db, "--image_path", scene_dir(), "--output_path", dir_ + "/sparse",
       "--Mapper.min_model_size", "3", "--Mapper.num_threads", "2"});
  ASSERT_EQ(mapped.status, 0) << mapped.output;
  EXPECT_EQ(registered_images(binary, dir_ + "/sparse/0"), 5);
  ASSERT_EQ(colmap_boost("restore --database_path " + db).status, 0);
  const auto restored = fbtest::all_descriptors(db);
  ASSERT_EQ(restored.size(), original.size());
  for (const auto& [id, blob] : original) EXPECT_TRUE(same_blob(restored.at(id), blob)) << id;
}

// COLMAP 4's global mapper, after view_graph_calibrator (the scene's images carry no focal
// length); older binaries refuse it before the workspace is touched. The five views come from
// one camera: with five unknown focal lengths instead of one, the calibrator's estimate varies
// and about one run in twelve loses an image to rotation averaging. The seed fixes image ids and
// verification and seeds the mapper; COLMAP 4.1's calibrator takes no seed, so the points still
// vary by a few (40 of 40 seeded calibrator and mapper runs registered all five).
TEST_P(ColmapScene, GlobalMapperRegistersEveryImageOrIsRefusedBeforeColmap4) {
  const std::string w = dir_ + "/global";
  const auto r = colmap_boost(
      "pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR "/examples/scene --workspace_path " + w +
      " --model SIFT+Boost-F --mapper global --num_threads 2 --random_seed 0" +
      " --feature_extractor_args '--ImageReader.single_camera 1' --colmap_path " + GetParam().path);
  if (!fbtest::colmap_dialect_of(GetParam().path).has_global_mapper()) {
    EXPECT_NE(r.status, 0);
    EXPECT_TRUE(fbtest::contains(r.output, "--mapper global runs COLMAP 4's global_mapper"));
    EXPECT_FALSE(fs::exists(w + "/database.db"));
    EXPECT_FALSE(fs::exists(w + "/sparse"));
    return;
  }
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fbtest::contains(r.output, "pipeline: colmap view_graph_calibrator"));
  const nlohmann::json s = nlohmann::json::parse(std::ifstream(w + "/stats.json"));
  EXPECT_EQ(s["mapper"], "global");
  EXPECT_EQ(s["num_reg_images"], 5) << r.output;
  EXPECT_GT(s["num_sparse_points"].get<int>(), 500) << r.output;
}

// --random_seed on one thread: two runs from the images give the same model, byte for byte (on
// two, COLMAP 4.1's mapper rounds differently from run to run under load).
TEST_P(ColmapScene, ASeededPipelineRepeatsItsModelByteForByte) {
  std::vector<std::map<std::string, std::string>> models;
  for (const char* run : {"/first", "/second"}) {
    const std::string w = dir_ + run;
    const auto r = colmap_boost("pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR
                                "/examples/scene --workspace_path " +
                                w + " --model SIFT+Boost-F --random_seed 3 --num_threads 1" +
                                " --colmap_path " + GetParam().path);
    ASSERT_EQ(r.status, 0) << r.output;
    EXPECT_TRUE(fbtest::contains(r.output, "one thread: --random_seed")) << r.output;
    EXPECT_TRUE(fbtest::contains(fbtest::read_bytes(w + "/colmap.log"), "random_seed 3"));
    std::map<std::string, std::string> files;
    for (const auto& f : fs::directory_iterator(w + "/sparse/0")) {
      if (f.path().extension() == ".bin") files[f.path().filename()] = fbtest::read_bytes(f.path());
    }
    models.push_back(files);
  }
  EXPECT_GE(models[0].size(), 3U);
  EXPECT_TRUE(models[0] == models[1]);
}

INSTANTIATE_TEST_SUITE_P(Binaries, ColmapScene, ::testing::ValuesIn(fbtest::colmap_binaries()),
                         fbtest::colmap_binary_label);

TEST(ColmapPipeline, ReconstructsTheBundledSceneWithSiftAndASelfMadeBooster) {
  FB_REQUIRE_COLMAP();
  const std::string dir = fbtest::temp_dir("pipeline_scene");
  const std::string images = FEATUREBOOSTER_SOURCE_DIR "/examples/scene";
  for (const std::string& model :
       {std::string("sift"), fbtest::self_made_sift_model(dir, "SIFT+Boost-B")}) {
    const std::string w = dir + "/ws-" + fs::path(model).stem().string();
    const auto r =
        colmap_boost("pipeline --image_path " + images + " --workspace_path " + w + " --model " +
                     model + " --num_threads 2 --output_path " + w + "/s.json");
    ASSERT_EQ(r.status, 0) << r.output;
    const nlohmann::json s = nlohmann::json::parse(std::ifstream(w + "/s.json"));
    EXPECT_EQ(s["num_images"], 5);
    EXPECT_GE(s["num_reg_images"].get<int>(), 3) << model;
    // A .safetensors file is named by its stem, as in the evaluations' tables.
    EXPECT_EQ(s["method"], model == "sift" ? "sift" : "SIFT+Boost-B-test");
    EXPECT_NE(r.output.find(" reg "), std::string::npos);  // the table row
  }
}

// The ratio test is the method's own (SIFT 0.8, SIFT+Boost-F 0.85) unless --max_ratio is given,
// and stats.json says which ran: a stricter test keeps fewer matches, 1 switches it off.
TEST(ColmapPipeline, MatchesWithTheMethodsOwnRatioTestUnlessOneIsGiven) {
  FB_REQUIRE_COLMAP();
  const std::string dir = fbtest::temp_dir("pipeline_ratio");
  const auto run = [&](const std::string& name, const std::string& args) {
    const std::string w = dir + "/" + name;
    const auto r = colmap_boost("pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR
                                "/examples/scene --workspace_path " +
                                w + " --random_seed 0 --num_threads 1 " + args);
    EXPECT_EQ(r.status, 0) << r.output;
    return nlohmann::json::parse(std::ifstream(w + "/stats.json"));
  };
  const nlohmann::json sift = run("sift", "--model sift");
  const nlohmann::json strict = run("strict", "--model sift --max_ratio 0.6");
  const nlohmann::json off = run("off", "--model sift --max_ratio 1");
  const nlohmann::json boosted = run("boosted", "--model SIFT+Boost-F");
  EXPECT_DOUBLE_EQ(sift["max_ratio"].get<double>(), 0.8);
  EXPECT_DOUBLE_EQ(strict["max_ratio"].get<double>(), 0.6);
  EXPECT_TRUE(off["max_ratio"].is_null());
  EXPECT_DOUBLE_EQ(boosted["max_ratio"].get<double>(), 0.85);
  EXPECT_LT(strict["num_inlier_matches"].get<int>(), sift["num_inlier_matches"].get<int>());
  EXPECT_GT(off["num_inlier_matches"].get<int>(), sift["num_inlier_matches"].get<int>());

  for (const char* bad : {"0", "-0.5"}) {
    const auto r = colmap_boost("pipeline --image_path " FEATUREBOOSTER_SOURCE_DIR
                                "/examples/scene --workspace_path " +
                                dir + "/bad --model sift --max_ratio " + bad);
    EXPECT_NE(r.status, 0);
    EXPECT_TRUE(fbtest::contains(r.output, "--max_ratio")) << r.output;
    EXPECT_FALSE(fs::exists(dir + "/bad"));
  }
  const auto r = colmap_boost("match --database_path " + dir + "/sift/database.db --max_ratio 0");
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(fbtest::contains(r.output, "--max_ratio must be a number above 0")) << r.output;
}

TEST(ColmapPipeline, ReconstructsTheMultiviewSetsWithSiftAndTheOfficialBooster) {
  FB_REQUIRE_COLMAP();
  FB_REQUIRE_SHARED("data/dev-eval/multiview/st_pauls_cathedral");
  const std::string dir = fbtest::temp_dir("pipeline");
  const std::string images = fbtest::shared_dir() + "/data/dev-eval/multiview/st_pauls_cathedral";
  std::vector<std::string> models = {"sift"};
  if (fbtest::shared_has("weights/featurebooster-official/SIFT+Boost-F.pth")) {
    models.push_back(fbtest::shared_dir() + "/weights/featurebooster-official/SIFT+Boost-F.pth");
  }
  for (std::size_t i = 0; i < models.size(); ++i) {
    const std::string w = dir + "/ws" + std::to_string(i);
    const auto r = colmap_boost("pipeline --image_path " + images + " --workspace_path " + w +
                                " --model " + models[i] + " --num_threads 2");
    ASSERT_EQ(r.status, 0) << r.output;
    const nlohmann::json s = nlohmann::json::parse(std::ifstream(w + "/stats.json"));
    for (const char* key : {"num_images", "num_reg_images", "num_sparse_points", "num_observations",
                            "mean_track_length", "num_observations_per_image", "mean_reproj_error",
                            "num_inlier_pairs", "num_inlier_matches"}) {
      EXPECT_TRUE(s.contains(key)) << key;
    }
    EXPECT_EQ(s["num_images"], 5);
    EXPECT_GE(s["num_reg_images"].get<int>(), 4);
    EXPECT_GT(s["num_sparse_points"].get<int>(), 100);
    std::cout << r.output;
    const auto again = colmap_boost("pipeline --image_path " + images + " --workspace_path " + w +
                                    " --model sift");
    EXPECT_NE(again.status, 0);  // an earlier run is not overwritten silently
  }
}
