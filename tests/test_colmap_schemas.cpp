// Every COLMAP database schema from 3.8 to 4.1: databases in each layout (written from COLMAP's
// database.cc of each release) are boosted, matched, exported, imported and restored.

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "colmap_fixture.hpp"
#include "featurebooster/colmap/database.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// The CREATE statements of each release, from tests/colmap_schemas.sql: blocks headed
// "-- versions FROM UNTIL" (FROM included, UNTIL excluded, "-" for no bound).
struct TableSql {
  ColmapVersion from;
  ColmapVersion until;
  std::string sql;
};

ColmapVersion bound(const std::string& text, const ColmapVersion& none) {
  if (text == "-") return none;
  const auto v = parse_colmap_version("COLMAP " + text);
  if (!v) throw std::runtime_error("colmap_schemas.sql: bad version '" + text + "'");
  return *v;
}

std::vector<TableSql> read_tables() {
  std::ifstream in(FEATUREBOOSTER_SOURCE_DIR "/tests/colmap_schemas.sql");
  std::vector<TableSql> tables;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("-- versions ", 0) == 0) {
      std::istringstream words(line.substr(12));
      std::string from;
      std::string until;
      words >> from >> until;
      tables.push_back({bound(from, {0, 0, 0}), bound(until, {99, 0, 0}), ""});
    } else if (line.rfind("--", 0) != 0 && !tables.empty()) {
      tables.back().sql += line + "\n";
    }
  }
  return tables;
}

std::string schema_of(const ColmapVersion& v) {
  static const std::vector<TableSql> tables = read_tables();
  std::string sql;
  for (const TableSql& t : tables) {
    if (!(v < t.from) && v < t.until) sql += t.sql;
  }
  return sql;
}

std::vector<std::string> columns(const std::string& db, const std::string& table) {
  return fbtest::Sql(db).columns(table);
}

std::int64_t count(const std::string& db, const std::string& sql) {
  return fbtest::Sql(db).integer(sql);
}

// Every table's and index's CREATE statement, ours left out.
std::string layout(const std::string& db) {
  return fbtest::Sql(db).text(
      "SELECT group_concat(sql, ';') FROM (SELECT sql FROM sqlite_master WHERE name NOT "
      "LIKE 'featurebooster%' ORDER BY name)");
}

// A database in `v`'s layout holding the features COLMAP 3.8 extracted into `source`, with a
// rig, frames and pose priors where the layout has them.
std::string database_in_layout(const ColmapVersion& v, const std::string& source,
                               const std::string& path) {
  fs::remove(path);
  const bool typed = !(v < ColmapVersion{4, 0, 0});
  std::string sql = schema_of(v) + "ATTACH DATABASE '" + source +
                    "' AS src;"
                    "INSERT INTO cameras SELECT * FROM src.cameras;"
                    "INSERT INTO images (image_id, name, camera_id) SELECT image_id, name, "
                    "camera_id FROM src.images;"
                    "INSERT INTO keypoints SELECT * FROM src.keypoints;" +
                    (typed ? "INSERT INTO descriptors (image_id, type, rows, cols, data) SELECT "
                             "image_id, 0, rows, cols, data FROM src.descriptors;"
                           : "INSERT INTO descriptors SELECT * FROM src.descriptors;");
  if (!(v < ColmapVersion{3, 12, 0})) {
    sql +=
        "INSERT INTO rigs VALUES (1, 1, 0);"
        "INSERT INTO frames SELECT image_id, 1 FROM images;"
        "INSERT INTO frame_data SELECT image_id, image_id, camera_id, 0 FROM images;";
  }
  if (!(v < ColmapVersion{3, 10, 0})) {
    sql += typed ? "INSERT INTO pose_priors VALUES (1, 1, 1, 0, NULL, NULL, NULL, -1);"
                 : "INSERT INTO pose_priors (image_id, position, coordinate_system) VALUES (1, "
                   "NULL, -1);";
  }
  fbtest::exec_sql(path, sql + "DETACH DATABASE src;");
  return path;
}

}  // namespace

// gtest prints the version, not its bytes.
void PrintTo(const ColmapVersion& v, std::ostream* out) { *out << to_string(v); }

namespace {

const ColmapVersion kLayouts[] = {{3, 8, 0},  {3, 9, 0}, {3, 10, 0}, {3, 11, 0},
                                  {3, 12, 0}, {4, 0, 0}, {4, 1, 1}};

}  // namespace

// The layout written here for 4.1 is the one COLMAP 4.1.1's feature_extractor writes.
TEST(ColmapSchemas, TheNewestLayoutIsTheOneColmap411Writes) {
  FB_REQUIRE_SHARED("colmap-4.1.1/database-schema-4.1.1.sql");
  const std::string dir = fbtest::temp_dir("schemas_411");
  std::ifstream in(fbtest::shared_dir() + "/colmap-4.1.1/database-schema-4.1.1.sql");
  std::stringstream real;
  real << in.rdbuf();
  // sqlite3's .schema lists sqlite_sequence, which SQLite makes itself.
  std::string text = real.str();
  const std::string sequence = "CREATE TABLE sqlite_sequence(name,seq);";
  text.erase(text.find(sequence), sequence.size());
  fbtest::exec_sql(dir + "/real.db", text);
  fbtest::exec_sql(dir + "/ours.db", schema_of({4, 1, 1}));
  for (const char* table :
       {"cameras", "images", "pose_priors", "rigs", "rig_sensors", "frames", "frame_data",
        "keypoints", "descriptors", "matches", "two_view_geometries"}) {
    EXPECT_EQ(columns(dir + "/ours.db", table), columns(dir + "/real.db", table)) << table;
    EXPECT_FALSE(columns(dir + "/real.db", table).empty()) << table;
  }
}

// What COLMAP leaves NULL in two_view_geometries (a pair it could not verify) reads as absent.
TEST(ColmapSchemas, NullsInTwoViewGeometriesReadAsAbsent) {
  const std::string dir = fbtest::temp_dir("schemas_nulls");
  const std::string db = dir + "/database.db";
  const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  std::string h_blob = "X'";
  for (const double v : identity) {
    const auto* bytes = reinterpret_cast<const unsigned char*>(&v);
    for (std::size_t i = 0; i < sizeof v; ++i) {
      static const char* const kHex = "0123456789ABCDEF";
      h_blob += kHex[bytes[i] >> 4];
      h_blob += kHex[bytes[i] & 15];
    }
  }
  h_blob += "'";
  fbtest::exec_sql(db, schema_of({4, 1, 1}) +
                           "INSERT INTO two_view_geometries VALUES (2147483649, 0, 2, NULL, 0, "
                           "NULL, NULL, NULL, NULL, NULL);"
                           "INSERT INTO two_view_geometries VALUES (2147483650, 0, 0, X'', 4, "
                           "NULL, NULL, " +
                           h_blob + ", NULL, NULL);");
  const fb::ColmapDatabase database(db, fb::ColmapDatabase::Mode::kReadOnly);
  const auto unverified = database.read_two_view_geometry(2, 1);
  ASSERT_TRUE(unverified);
  EXPECT_EQ(unverified->config, 0);
  EXPECT_TRUE(unverified->inlier_matches.empty());
  EXPECT_FALSE(unverified->F || unverified->E || unverified->H);
  const auto planar = database.read_two_view_geometry(1, 3);
  ASSERT_TRUE(planar && planar->H);
  EXPECT_TRUE(planar->H->isIdentity());
  EXPECT_FALSE(planar->F || planar->E);
  EXPECT_FALSE(database.read_two_view_geometry(2, 3));
}

class ColmapSchemas : public ::testing::TestWithParam<ColmapVersion> {};

TEST_P(ColmapSchemas, BoostMatchExportImportAndRestoreKeepTheLayout) {
  FB_REQUIRE_COLMAP();
  const ColmapVersion v = GetParam();
  const std::string dir = fbtest::temp_dir("schemas_" + to_string(v));
  const std::string db = database_in_layout(
      v, fbtest::fresh_sift_database(dir + "/source.db", "colmap"), dir + "/database.db");
  const std::string layout_before = layout(db);
  ASSERT_FALSE(layout_before.empty());
  const auto original = fbtest::all_descriptors(db);
  ASSERT_EQ(original.size(), 4U);
  const bool typed = !(v < ColmapVersion{4, 0, 0});
  EXPECT_EQ(fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly).has_descriptor_types(),
            typed);
  const auto run = [&](const std::string& args) {
    const auto r = fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
    EXPECT_EQ(r.status, 0) << args << ": " << r.output;
  };
  const std::string model = fbtest::self_made_sift_model(dir, "SIFT+Boost-B");
  run("boost --database_path " + db + " --model " + model);
  if (typed) {
    EXPECT_EQ(count(db, "SELECT COUNT(*) FROM descriptors WHERE type = -1"), 4);
  }
  run("match --verify 0 --database_path " + db);
  EXPECT_EQ(count(db, "SELECT COUNT(*) FROM matches"), 6);
  run("export --database_path " + db + " --output_path " + dir + "/eth");
  run("restore --database_path " + db);
  for (const auto& [id, blob] : fbtest::all_descriptors(db)) {
    const auto& want = original.at(id);
    EXPECT_TRUE(blob.data == want.data && blob.type == want.type) << id;
  }
  // Importing the boosted (binary) features marks them UNDEFINED too.
  run("import --database_path " + db + " --input_path " + dir + "/eth");
  if (typed) {
    EXPECT_EQ(count(db, "SELECT COUNT(*) FROM descriptors WHERE type = -1"), 4);
  }
  EXPECT_EQ(count(db, "SELECT COUNT(*) FROM matches"), 0);  // they indexed the old keypoints
  // Nothing of the layout changed; rigs, frames and priors are kept.
  EXPECT_EQ(layout(db), layout_before);
  if (!(v < ColmapVersion{3, 12, 0})) {
    EXPECT_EQ(count(db, "SELECT COUNT(*) FROM frames"), 4);
  }
  if (!(v < ColmapVersion{3, 10, 0})) {
    EXPECT_EQ(count(db, "SELECT COUNT(*) FROM pose_priors"), 1);
  }
}

std::string layout_label(const ::testing::TestParamInfo<ColmapVersion>& param) {
  std::string name = "colmap_" + to_string(param.param);
  std::replace(name.begin(), name.end(), '.', '_');
  return name;
}

INSTANTIATE_TEST_SUITE_P(Layouts, ColmapSchemas, ::testing::ValuesIn(kLayouts), layout_label);
