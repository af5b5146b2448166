// Nothing lost, nothing written where it should not be (docs/reliability.md): hostile image
// names, two processes on one database, the order of effects, featureless images, damaged
// tables. Databases come from the real `colmap feature_extractor`; concurrent cases run real
// colmap_boost processes, made deterministic by a write lock the test holds.

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "colmap_fixture.hpp"
#include "featurebooster/colmap/eth_feature_matrix.hpp"
#include "featurebooster/colmap/eth_features.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/featurebooster.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

using fbtest::Sql;

// Every row of a table as text (blobs as hex), to compare a table before and after.
std::string dump(const std::string& db, const std::string& table) {
  return Sql(db).text("SELECT group_concat(r, ';') FROM (SELECT quote(pair_id) || ',' || " +
                      std::string("quote(rows) || ',' || hex(data) AS r FROM ") + table +
                      " ORDER BY pair_id)");
}

std::vector<std::string> files_under(const std::string& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) out.push_back(e.path().string());
  std::sort(out.begin(), out.end());
  return out;
}

bool has(const fbtest::CommandResult& r, const std::string& text) {
  return r.output.find(text) != std::string::npos;
}

// Two commands started together while the test holds the database's write lock, released
// once both have had time to reach it.
std::pair<fbtest::CommandResult, fbtest::CommandResult> race(const std::string& db,
                                                             const std::string& a,
                                                             const std::string& b) {
  Sql lock(db);
  lock.exec("BEGIN IMMEDIATE");
  auto first = std::async(std::launch::async, [&] { return colmap_boost(a); });
  auto second = std::async(std::launch::async, [&] { return colmap_boost(b); });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  lock.exec("ROLLBACK");
  return {first.get(), second.get()};
}

class Reliability : public ::testing::Test {
 protected:
  void SetUp() override {
    FB_REQUIRE_COLMAP();
    dir_ = fbtest::temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    db_ = fbtest::fresh_sift_database(dir_ + "/database.db");
    original_ = fbtest::all_descriptors(db_);
    model_ = fbtest::self_made_sift_model(dir_, "SIFT+Boost-F");
  }
  void expect_original_descriptors() {
    const auto now = fbtest::all_descriptors(db_);
    for (const auto& [id, blob] : original_) {
      EXPECT_EQ(now.at(id).cols, blob.cols) << id;
      EXPECT_TRUE(now.at(id).data == blob.data) << id;
    }
  }
  std::string dir_;
  std::string db_;
  std::string model_;
  std::map<fb::image_t, fb::DescriptorBlob> original_;
};

}  // namespace

// 1. Image names are data, not paths.
TEST_F(Reliability, ExportAndImportRefuseNamesThatLeaveTheirFolder) {
  const std::string outside = dir_ + "/outside";
  for (const std::string& name : {std::string("../../x.jpg"), outside + "/abs.jpg"}) {
    SCOPED_TRACE(name);
    Sql(db_).exec("UPDATE images SET name = '" + name + "' WHERE image_id = 1");
    const auto ex =
        colmap_boost("export --database_path " + db_ + " --output_path " + dir_ + "/o/out");
    EXPECT_NE(ex.status, 0);
    EXPECT_TRUE(has(ex, "image name '" + name + "'")) << ex.output;
    EXPECT_EQ(files_under(dir_ + "/o"), std::vector<std::string>{}) << "nothing written";
    EXPECT_FALSE(fs::exists(dir_ + "/o/x.jpg.bin") || fs::exists(dir_ + "/x.jpg.bin"));
    EXPECT_FALSE(fs::exists(outside));
    const auto im = colmap_boost("import --database_path " + db_ + " --input_path " + dir_);
    EXPECT_NE(im.status, 0);
    EXPECT_TRUE(has(im, "image name '" + name + "'")) << im.output;
  }
  // A symbolic link inside the output folder may not lead out of it either.
  Sql(db_).exec("UPDATE images SET name = 'sub/x.jpg' WHERE image_id = 1");
  fs::create_directories(dir_ + "/o2/keypoints");
  fs::create_directories(outside);
  fs::create_directory_symlink(outside, dir_ + "/o2/keypoints/sub");
  const auto link =
      colmap_boost("export --database_path " + db_ + " --output_path " + dir_ + "/o2");
  EXPECT_NE(link.status, 0);
  EXPECT_TRUE(has(link, "resolves to")) << link.output;
  EXPECT_EQ(files_under(outside), std::vector<std::string>{});
  // Relative names with folders are fine and round-trip.
  fs::remove_all(dir_ + "/o2");
  const auto ok = colmap_boost("export --database_path " + db_ + " --output_path " + dir_ + "/o2");
  ASSERT_EQ(ok.status, 0) << ok.output;
  EXPECT_TRUE(fs::exists(dir_ + "/o2/keypoints/sub/x.jpg.bin"));
  EXPECT_EQ(colmap_boost("import --database_path " + db_ + " --input_path " + dir_ + "/o2").status,
            0);
}

// 2. Two boosts of one database: the second waits, then sees the first's work.
TEST_F(Reliability, TwoBoostsOfOneDatabaseOneWinsTheOtherIsRefused) {
  const std::string boost = "boost --num_threads 1 --database_path " + db_ + " --model " + model_;
  const auto [a, b] = race(db_, boost, boost);
  EXPECT_EQ((a.status == 0 ? 1 : 0) + (b.status == 0 ? 1 : 0), 1) << a.output << "\n" << b.output;
  const auto& loser = a.status == 0 ? b : a;
  EXPECT_TRUE(has(loser, "already boosted")) << loser.output;
  ASSERT_EQ(colmap_boost("restore --database_path " + db_).status, 0);
  expect_original_descriptors();
}

// 3. Two boosts to one output database: one publishes, the other fails clearly.
TEST_F(Reliability, TwoBoostsToOneOutputNeverShareATemporaryFile) {
  for (int attempt = 0; attempt < 3; ++attempt) {
    const std::string out = dir_ + "/out" + std::to_string(attempt) + ".db";
    const std::string boost = "boost --num_threads 1 --database_path " + db_ + " --model " +
                              model_ + " --output_database_path " + out;
    auto a = std::async(std::launch::async, [&] { return colmap_boost(boost); });
    auto b = std::async(std::launch::async, [&] { return colmap_boost(boost); });
    const auto ra = a.get();
    const auto rb = b.get();
    EXPECT_EQ((ra.status == 0 ? 1 : 0) + (rb.status == 0 ? 1 : 0), 1) << ra.output << rb.output;
    const auto& loser = ra.status == 0 ? rb : ra;
    EXPECT_TRUE(has(loser, out)) << loser.output;
    const fb::ColmapDatabase result(out, fb::ColmapDatabase::Mode::kReadOnly);
    ASSERT_TRUE(result.is_boosted());
    const fb::Booster booster = fb::Booster::load(model_);
    for (const auto& im : result.images()) {
      const fb::RowMatrixXf want = booster.boost(
          fb::geometry_from_colmap(result.keypoints(im.image_id), im.width, im.height),
          fb::sift_from_uint8(Eigen::Map<const fb::RowMatrixXu8>(
              original_.at(im.image_id).data.data(), original_.at(im.image_id).rows, 128)));
      const fb::DescriptorBlob got = result.descriptors(im.image_id);
      ASSERT_EQ(got.data.size(), static_cast<std::size_t>(want.size()) * 4);
      EXPECT_EQ(0, std::memcmp(got.data.data(), want.data(), got.data.size())) << im.name;
    }
  }
  for (const auto& f : files_under(dir_)) EXPECT_EQ(f.find(".tmp-"), std::string::npos) << f;
}

// 4. match reads one snapshot; a commit between its reads and its write is detected.
TEST_F(Reliability, MatchNeverWritesMatchesOfDescriptorsThatChangedMeanwhile) {
  ASSERT_EQ(colmap_boost("match --verify 0 --database_path " + db_).status, 0);
  const std::string before = dump(db_, "matches");
  std::future<fbtest::CommandResult> match;
  {
    // The test boosts the database in a transaction of its own, left open while match runs.
    Sql writer(db_);
    writer.exec("BEGIN IMMEDIATE");
    writer.exec(
        "CREATE TABLE featurebooster_state (key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL)");
    writer.exec(
        "INSERT INTO featurebooster_state VALUES ('descriptor_kind', 'binary'), ('model', 'x'), "
        "('width', '256')");
    writer.exec("UPDATE descriptors SET cols = 32, data = substr(data, 1, rows * 32)");
    match = std::async(std::launch::async,
                       [&] { return colmap_boost("match --verify 0 --database_path " + db_); });
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    writer.exec("COMMIT");
  }
  const auto r = match.get();
  if (r.status != 0) {
    EXPECT_TRUE(has(r, "changed by another process while matching")) << r.output;
    EXPECT_TRUE(dump(db_, "matches") == before) << "matches were written";
  } else {  // it started late and read the committed state: its matches are of that state
    EXPECT_TRUE(has(r, "binary, Hamming")) << r.output;
  }
  // Without our state table, 32-byte blobs are not taken for SIFT.
  Sql(db_).exec("DROP TABLE featurebooster_state");
  const auto raw = colmap_boost("match --verify 0 --database_path " + db_);
  EXPECT_NE(raw.status, 0);
  EXPECT_TRUE(has(raw, "32-byte descriptors")) << raw.output;
  EXPECT_TRUE(has(raw, "128-byte COLMAP SIFT")) << raw.output;
}

// 5. Featureless images, as the real COLMAP writes them for a blank image.
TEST(ReliabilityFeatureless, BlankImagesAreBoostedMatchedExportedAndRestored) {
  FB_REQUIRE_COLMAP();
  const std::string dir = fbtest::temp_dir("featureless");
  fs::create_directories(dir + "/images");
  for (const char* view : {"view1.png", "view2.png"}) {
    fs::copy_file(fbtest::synthetic_image_dir() + "/" + view, dir + "/images/" + view);
  }
  cv::imwrite(dir + "/images/blank.png", cv::Mat(240, 320, CV_8UC1, cv::Scalar(128)));
  const std::string db = dir + "/database.db";
  ASSERT_EQ(fbtest::run_command("QT_QPA_PLATFORM=offscreen colmap feature_extractor "
                                "--database_path " +
                                db + " --image_path " + dir +
                                "/images --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads 1")
                .status,
            0);
  const auto original = fbtest::all_descriptors(db);
  const fb::image_t blank =
      std::stoll(Sql(db).text("SELECT image_id FROM images WHERE name = 'blank.png'"));
  ASSERT_EQ(original.at(blank).rows, 0);
  for (const std::string& base : {std::string("SIFT+Boost-F"), std::string("SIFT+Boost-B")}) {
    SCOPED_TRACE(base);
    const std::string model = fbtest::self_made_sift_model(dir, base);
    const auto boosted = colmap_boost("boost --database_path " + db + " --model " + model);
    ASSERT_EQ(boosted.status, 0) << boosted.output;
    EXPECT_TRUE(has(boosted, "1 images without keypoints")) << boosted.output;
    const fb::DescriptorBlob empty = fbtest::all_descriptors(db).at(blank);
    EXPECT_EQ(empty.rows, 0);
    const fb::ModelConfig c = fb::registry_model(base);
    EXPECT_EQ(empty.cols, c.binary ? c.output_dim / 8 : c.output_dim * 4);
    const auto matched = colmap_boost("match --database_path " + db);
    ASSERT_EQ(matched.status, 0) << matched.output;
    EXPECT_TRUE(has(matched, "matched 1 pairs")) << matched.output;
    EXPECT_TRUE(has(matched, "skipped 2 pairs with an image without keypoints")) << matched.output;
    fs::remove_all(dir + "/eth");
    const auto exported =
        colmap_boost("export --database_path " + db + " --output_path " + dir + "/eth");
    ASSERT_EQ(exported.status, 0) << exported.output;
    const fb::RowMatrixXf d = fb::read_feature_matrix(dir + "/eth/descriptors/blank.png.bin");
    EXPECT_EQ(d.rows(), 0);
    EXPECT_EQ(d.cols(), c.output_dim);
    ASSERT_EQ(colmap_boost("restore --database_path " + db).status, 0);
    const auto restored = fbtest::all_descriptors(db);
    for (const auto& [id, blob] : original) {
      EXPECT_EQ(restored.at(id).cols, blob.cols);
      EXPECT_TRUE(restored.at(id).data == blob.data);
    }
  }
  // Raw SIFT too, and an ETH round trip of the featureless image.
  ASSERT_EQ(colmap_boost("match --verify 0 --database_path " + db).status, 0);
  fs::remove_all(dir + "/eth");
  ASSERT_EQ(colmap_boost("export --database_path " + db + " --output_path " + dir + "/eth").status,
            0);
  const auto imported =
      colmap_boost("import --database_path " + db + " --input_path " + dir + "/eth");
  ASSERT_EQ(imported.status, 0) << imported.output;
  EXPECT_TRUE(has(imported, "(sift_uint8)")) << imported.output;
}

// 7. The order of effects: a failed verification leaves matches and geometries as they were.
TEST_F(Reliability, FailedVerificationLeavesTheDatabaseAsItWas) {
  ASSERT_EQ(colmap_boost("match --database_path " + db_).status, 0);
  const std::string matches = dump(db_, "matches");
  const std::string geometries = dump(db_, "two_view_geometries");
  ASSERT_FALSE(geometries.empty());
  const auto r = fbtest::run_command("COLMAP_EXE=/nonexistent " + fbtest::colmap_boost_path() +
                                     " match --max_ratio 0.6 --database_path " + db_);
  EXPECT_NE(r.status, 0);
  EXPECT_TRUE(has(r, "cannot run COLMAP '/nonexistent'")) << r.output;
  EXPECT_TRUE(dump(db_, "matches") == matches) << "matches changed";
  EXPECT_TRUE(dump(db_, "two_view_geometries") == geometries) << "geometries changed";
  for (const auto& f : files_under(dir_)) EXPECT_EQ(f.find(".tmp-"), std::string::npos) << f;
  // And a successful one replaces both.
  ASSERT_EQ(colmap_boost("match --max_ratio 0.6 --database_path " + db_).status, 0);
  EXPECT_FALSE(dump(db_, "matches") == matches) << "verified matches were not written";
}

TEST_F(Reliability, FailedExportLeavesNoFilesBehind) {
  // A malformed second image: the first image's files must not stay behind.
  {
    Sql damage(db_);
    damage.exec("UPDATE descriptors SET rows = rows + 1 WHERE image_id = 2");
  }
  const std::string out = dir_ + "/eth";
  const auto bad = colmap_boost("export --database_path " + db_ + " --output_path " + out);
  EXPECT_NE(bad.status, 0);
  EXPECT_TRUE(has(bad, "malformed")) << bad.output;
  EXPECT_EQ(files_under(out), std::vector<std::string>{});
  EXPECT_FALSE(fs::exists(out));
  Sql(db_).exec("UPDATE descriptors SET rows = rows - 1 WHERE image_id = 2");
  // A full disk (files limited to 100 KB: a keypoints file fits, a descriptors file does not).
  const auto full =
      fbtest::run_command("bash -c \"ulimit -f 100; trap '' XFSZ; " + fbtest::colmap_boost_path() +
                          " export --database_path " + db_ + " --output_path " + out + "\"");
  EXPECT_NE(full.status, 0);
  EXPECT_EQ(files_under(out), std::vector<std::string>{});
}

// 8. An image whose camera row is missing is an error, not a silent skip.
TEST_F(Reliability, ImageWithoutCameraIsNamedNotSkipped) {
  Sql(db_).exec("UPDATE images SET camera_id = 99 WHERE image_id = 2");
  const std::string name = Sql(db_).text("SELECT name FROM images WHERE image_id = 2");
  for (const std::string& verb : {"boost --model " + model_, std::string("match --verify 0"),
                                  "export --output_path " + dir_ + "/eth"}) {
    const auto r = colmap_boost(verb + " --database_path " + db_);
    EXPECT_NE(r.status, 0) << verb;
    EXPECT_TRUE(has(r, "image '" + name + "' (id 2) refers to camera 99")) << r.output;
  }
}

// 9. Clear messages for damaged tables and failed commands.
TEST_F(Reliability, DamagedTablesGiveMessagesNamingWhatIsWrong) {
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model_).status, 0);
  Sql(db_).exec("UPDATE featurebooster_state SET value = 'abc' WHERE key = 'width'");
  const auto width = colmap_boost("match --verify 0 --database_path " + db_);
  EXPECT_NE(width.status, 0);
  EXPECT_TRUE(has(width, "featurebooster_state holds width 'abc'")) << width.output;
  ASSERT_EQ(colmap_boost("restore --database_path " + db_).status, 0);

  Sql(db_).exec("UPDATE keypoints SET rows = 1152921504606846976 WHERE image_id = 1");  // 2^60
  const auto rows = colmap_boost("export --database_path " + db_ + " --output_path " + dir_ + "/e");
  EXPECT_NE(rows.status, 0);
  EXPECT_TRUE(has(rows, "keypoints of image 1 are malformed (1152921504606846976 x 6"))
      << rows.output;

  const auto restore = colmap_boost("restore --database_path " + db_);  // not boosted
  EXPECT_NE(restore.status, 0);
  EXPECT_TRUE(has(restore, "holds no original descriptors")) << restore.output;
  EXPECT_FALSE(has(restore, "restored the original descriptors")) << restore.output;
}

// 10. Values that must be refused rather than read as something else.
TEST_F(Reliability, OutOfRangeOptionsAndInputsAreRefused) {
  const std::string pairs = dir_ + "/pairs.txt";
  std::ofstream(pairs) << "view1.png view2.png\nview3.png view3.png\n";
  const auto self = colmap_boost("match --verify 0 --match_type pairs --match_list_path " + pairs +
                                 " --database_path " + db_);
  EXPECT_NE(self.status, 0);
  EXPECT_TRUE(has(self, ":2: image 'view3.png' paired with itself")) << self.output;
  std::ofstream(pairs) << "view1.png view2.png\nview2.png view1.png\n";
  const auto twice = colmap_boost("match --verify 0 --match_type pairs --match_list_path " + pairs +
                                  " --database_path " + db_);
  ASSERT_EQ(twice.status, 0) << twice.output;
  EXPECT_TRUE(has(twice, "matched 1 pairs")) << twice.output;

  for (const std::string& bad : {std::string("--cross_check 2"), std::string("--verify 5"),
                                 std::string("--num_threads -1"), std::string("--num_threads x")}) {
    const auto r = colmap_boost("match " + bad + " --database_path " + db_);
    EXPECT_NE(r.status, 0) << bad << ": " << r.output;
  }
  const auto capped = colmap_boost("match --verify 0 --num_threads 100000 --database_path " + db_);
  ASSERT_EQ(capped.status, 0) << capped.output;
  EXPECT_TRUE(has(capped, "capped at this machine's")) << capped.output;
  EXPECT_EQ(colmap_boost("match --verify false --cross_check true --database_path " + db_).status,
            0);

  // ETH import with descriptors of 0 columns.
  const std::string eth = dir_ + "/eth";
  ASSERT_EQ(colmap_boost("export --database_path " + db_ + " --output_path " + eth).status, 0);
  const fb::RowMatrixXf k = fb::read_feature_matrix(eth + "/keypoints/view1.png.bin");
  fb::write_feature_matrix(eth + "/descriptors/view1.png.bin", fb::RowMatrixXf(k.rows(), 0));
  const auto zero = colmap_boost("import --database_path " + db_ + " --input_path " + eth);
  EXPECT_NE(zero.status, 0);
  EXPECT_TRUE(has(zero, "descriptors of 0 columns")) << zero.output;
}

// 11. No side effects: the journal mode found is kept, no -wal / -shm files left beside a
// database only read, COLMAP's 6-column keypoints kept through an ETH round trip.
TEST_F(Reliability, JournalModeAndKeypointLayoutAreKept) {
  ASSERT_EQ(Sql(db_).text("PRAGMA journal_mode"), "wal");  // as COLMAP 3.8 leaves it
  const auto sidecars = [&] { return fs::exists(db_ + "-wal") || fs::exists(db_ + "-shm"); };
  ASSERT_EQ(
      colmap_boost("export --database_path " + db_ + " --output_path " + dir_ + "/eth").status, 0);
  EXPECT_FALSE(sidecars());
  ASSERT_EQ(colmap_boost("boost --database_path " + db_ + " --model " + model_ +
                         " --output_database_path " + dir_ + "/b.db")
                .status,
            0);
  EXPECT_FALSE(sidecars());

  const std::string keypoints = Sql(db_).text("SELECT group_concat(hex(data)) FROM keypoints");
  ASSERT_EQ(Sql(db_).text("SELECT DISTINCT cols FROM keypoints"), "6");
  ASSERT_EQ(colmap_boost("import --database_path " + db_ + " --input_path " + dir_ + "/eth").status,
            0);
  EXPECT_TRUE(Sql(db_).text("SELECT group_concat(hex(data)) FROM keypoints") == keypoints)
      << "the 6-column keypoints changed";

  Sql(db_).exec("PRAGMA journal_mode = DELETE");
  for (const std::string& verb :
       {"boost --model " + model_, std::string("match"), std::string("restore"),
        "import --input_path " + dir_ + "/eth", std::string("match --verify 1")}) {
    const auto r = colmap_boost(verb + " --database_path " + db_);
    ASSERT_EQ(r.status, 0) << verb << ": " << r.output;
    EXPECT_EQ(Sql(db_).text("PRAGMA journal_mode"), "delete") << verb;
  }
}
