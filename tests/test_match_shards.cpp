// Sharded matching: match_database_shard, the shard files, import_matches and their CLI verbs.

#include <algorithm>
#include <filesystem>

#include "colmap_fixture.hpp"
#include "featurebooster/colmap/match_shards.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/core/error.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// The matches and two-view geometries tables, every byte, in pair order.
std::string matches_tables(const std::string& db) {
  fbtest::Sql sql(db);
  return sql.text(
             "SELECT group_concat(pair_id || ':' || rows || ':' || cols || ':' || hex(data), ';') "
             "FROM (SELECT * FROM matches ORDER BY pair_id)") +
         "|" +
         sql.text(
             "SELECT group_concat(pair_id || ':' || rows || ':' || hex(data), ';') "
             "FROM (SELECT * FROM two_view_geometries ORDER BY pair_id)");
}

class MatchShards : public ::testing::Test {
 protected:
  void SetUp() override {
    FB_REQUIRE_COLMAP();
    dir_ = fbtest::temp_dir(std::string("match-shards-") +
                            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    db_ = fbtest::fresh_scene_database(dir_ + "/database.db", "colmap");
  }
  // Shards 0 .. N-1 of `db` into a fresh folder `name`.
  std::string shard(const std::string& db, int num_shards, const std::string& name,
                    fb::MatchOptions::Product product = fb::MatchOptions::Product::kExact) const {
    const std::string out = dir_ + "/" + name;
    fs::create_directories(out);
    for (int i = 0; i < num_shards; ++i) {
      fb::MatchShardOptions o;
      o.database_path = db;
      o.num_shards = num_shards;
      o.shard_index = i;
      o.float_product = product;
      o.output_path = out + "/shard-" + std::to_string(i) + ".bin";
      fb::match_database_shard(o);
    }
    return out;
  }
  // The database's matches from one unsharded match_database, without verification.
  std::string unsharded(const std::string& name) const {
    const std::string copy = dir_ + "/" + name;
    fs::copy_file(db_, copy);
    fb::MatchDatabaseOptions o;
    o.database_path = copy;
    fb::match_database(o);
    return matches_tables(copy);
  }
  // What import_matches refuses leaves the database (matched once before) as it was.
  void expect_refused(const std::string& input, const std::string& why) const {
    const std::string before = matches_tables(db_);
    EXPECT_TRUE(fbtest::contains(fbtest::error_of([&] {
                                   fb::import_matches({db_, input, {}});
                                 }),
                                 why));
    EXPECT_EQ(matches_tables(db_), before);
  }
  std::string dir_;
  std::string db_;
};

}  // namespace

TEST_F(MatchShards, ImportedShardsEqualOneUnshardedMatch) {
  const std::string want = unsharded("unsharded.db");
  ASSERT_NE(want, "|");
  for (int n = 1; n <= 3; ++n) {
    SCOPED_TRACE(n);
    const std::string target = dir_ + "/target-" + std::to_string(n) + ".db";
    fs::copy_file(db_, target);
    const std::string before = fbtest::read_bytes(db_);
    const std::string shards = shard(db_, n, "shards-" + std::to_string(n));
    EXPECT_EQ(fbtest::read_bytes(db_), before);  // read-only
    const fb::ImportMatchesSummary s = fb::import_matches({target, shards, {}});
    EXPECT_EQ(s.num_shards, n);
    EXPECT_EQ(s.pairs.size(), 10U);  // examples/scene: 5 images
    // Back in the dealt (exhaustive: pair_id) order, whatever shard each pair was in.
    EXPECT_TRUE(std::is_sorted(s.pairs.begin(), s.pairs.end(), [](const auto& x, const auto& y) {
      return fb::pair_id(x.first, x.second) < fb::pair_id(y.first, y.second);
    }));
    EXPECT_EQ(matches_tables(target), want);
  }
}

// A pairs list's own order comes back too: it is the order COLMAP verifies the pairs in.
TEST_F(MatchShards, ImportKeepsThePairListsOrder) {
  const std::string list = dir_ + "/pairs.txt";
  fbtest::write_bytes(list,
                      "view4.png view5.png\nview1.png view3.png\nview2.png view1.png\n"
                      "view5.png view2.png\nview3.png view4.png\n");
  const std::string shards = dir_ + "/shards";
  fs::create_directories(shards);
  for (int i = 0; i < 2; ++i) {
    fb::MatchShardOptions o;
    o.database_path = db_;
    o.match_type = "pairs";
    o.match_list_path = list;
    o.num_shards = 2;
    o.shard_index = i;
    o.output_path = shards + "/shard-" + std::to_string(i) + ".bin";
    fb::match_database_shard(o);
  }
  const std::string target = dir_ + "/target.db";
  fs::copy_file(db_, target);
  std::vector<std::pair<fb::image_t, fb::image_t>> order;
  fb::import_matches(
      {target, shards, [&](const std::string&, const auto& pairs) { order = pairs; }});
  std::vector<std::string> names;
  fbtest::Sql sql(target);
  for (const auto& [a, b] : order) {
    names.push_back(sql.text("SELECT name FROM images WHERE image_id = " + std::to_string(a)) +
                    " " +
                    sql.text("SELECT name FROM images WHERE image_id = " + std::to_string(b)));
  }
  EXPECT_EQ(names, (std::vector<std::string>{"view4.png view5.png", "view1.png view3.png",
                                             "view2.png view1.png", "view5.png view2.png",
                                             "view3.png view4.png"}));
}

TEST(MatchShardDealing, DeterministicAndBalanced) {
  std::vector<std::uint64_t> costs;
  for (std::uint64_t i = 0; i < 200; ++i) costs.push_back((i * 7919) % 1000 * (i % 13 + 1));
  for (int n = 1; n <= 7; ++n) {
    SCOPED_TRACE(n);
    const std::vector<int> shard_of = fb::deal_pairs(costs, n);
    EXPECT_EQ(shard_of, fb::deal_pairs(costs, n));
    std::vector<std::uint64_t> load(static_cast<std::size_t>(n), 0);
    for (std::size_t p = 0; p < costs.size(); ++p) {
      ASSERT_GE(shard_of[p], 0);
      ASSERT_LT(shard_of[p], n);
      load[static_cast<std::size_t>(shard_of[p])] += costs[p];
    }
    const auto [lo, hi] = std::minmax_element(load.begin(), load.end());
    EXPECT_LE(*hi, *lo + *std::max_element(costs.begin(), costs.end()));
  }
  // Ties go to the lowest shard, larger costs first: four equal pairs over two shards.
  EXPECT_EQ(fb::deal_pairs({5, 5, 5, 5}, 2), (std::vector<int>{0, 1, 0, 1}));
  EXPECT_EQ(fb::deal_pairs({1, 9, 4}, 2), (std::vector<int>{1, 0, 1}));
  EXPECT_TRUE(fbtest::contains(fbtest::error_of([] { fb::deal_pairs({1}, 0); }), "num_shards"));
}

TEST_F(MatchShards, ShardsOfOneDatabaseAreDealtAlikeAndCoverEveryPairOnce) {
  const std::string a = shard(db_, 3, "a");
  const std::string b = shard(db_, 3, "b");
  std::set<std::int64_t> seen;
  for (int i = 0; i < 3; ++i) {
    const std::string name = "/shard-" + std::to_string(i) + ".bin";
    EXPECT_EQ(fbtest::read_bytes(a + name), fbtest::read_bytes(b + name)) << i;
    const fb::MatchShardFile f = fb::read_match_shard(a + name);
    EXPECT_EQ(f.num_dealt_pairs, 10U);
    for (const auto& [x, y] : f.pairs) EXPECT_TRUE(seen.insert(fb::pair_id(x, y)).second);
  }
  EXPECT_EQ(seen.size(), 10U);
}

TEST_F(MatchShards, ImportRefusesIncompleteMixedOrForeignShards) {
  {
    fb::MatchDatabaseOptions o;
    o.database_path = db_;
    fb::match_database(o);
  }
  const std::string shards = shard(db_, 3, "three");
  const std::string two = shard(db_, 2, "two");

  const std::string missing = dir_ + "/missing";
  fs::create_directories(missing);
  fs::copy_file(shards + "/shard-0.bin", missing + "/shard-0.bin");
  fs::copy_file(shards + "/shard-2.bin", missing + "/shard-2.bin");
  expect_refused(missing, "shard 1 of 3 is missing");

  fs::copy_file(shards + "/shard-1.bin", missing + "/shard-1.bin");
  fs::copy_file(shards + "/shard-1.bin", missing + "/shard-1-again.bin");
  expect_refused(missing, "shard 1 twice");

  const std::string mixed = dir_ + "/mixed";
  fs::create_directories(mixed);
  fs::copy_file(shards + "/shard-0.bin", mixed + "/a.bin");
  fs::copy_file(two + "/shard-1.bin", mixed + "/b.bin");
  expect_refused(mixed, "differ in their num_shards");

  // The same shards, but one matched with bf16 products.
  const std::string bf16 = shard(db_, 3, "bf16", fb::MatchOptions::Product::kBFloat16);
  const std::string products = dir_ + "/products";
  fs::create_directories(products);
  fs::copy_file(shards + "/shard-0.bin", products + "/shard-0.bin");
  fs::copy_file(shards + "/shard-1.bin", products + "/shard-1.bin");
  fs::copy_file(bf16 + "/shard-2.bin", products + "/shard-2.bin");
  expect_refused(products, "differ in their match options");
  // Each product reads back as written (int8 among them), so such a mix is always seen.
  const std::string int8 = shard(db_, 3, "int8", fb::MatchOptions::Product::kInt8);
  EXPECT_EQ(fb::read_match_shard(int8 + "/shard-0.bin").options.product,
            fb::MatchOptions::Product::kInt8);
  EXPECT_EQ(fb::read_match_shard(bf16 + "/shard-0.bin").options.product,
            fb::MatchOptions::Product::kBFloat16);
  fs::remove(products + "/shard-2.bin");
  fs::copy_file(int8 + "/shard-2.bin", products + "/shard-2.bin");
  expect_refused(products, "differ in their match options");

  // Another database: the same images with one renamed.
  const std::string other = dir_ + "/other.db";
  fs::copy_file(db_, other);
  fbtest::exec_sql(other, "UPDATE images SET name = 'renamed.png' WHERE image_id = 1");
  expect_refused(shard(other, 1, "other"), "made from another database");

  const std::string truncated = dir_ + "/truncated";
  fs::create_directories(truncated);
  const std::string bytes = fbtest::read_bytes(shards + "/shard-0.bin");
  fbtest::write_bytes(truncated + "/shard-0.bin", bytes.substr(0, bytes.size() - 3));
  expect_refused(truncated, "truncated");

  // Version 1 files (without the pairs' positions) are refused by name.
  const std::string old = dir_ + "/old";
  fs::create_directories(old);
  std::string v1 = bytes;
  v1[8] = 1;
  fbtest::write_bytes(old + "/shard-0.bin", v1);
  expect_refused(old, "version 1, this build reads version 2");

  // Two pairs of one shard swapped (their positions kept): not the dealt list.
  const std::string swapped = dir_ + "/swapped";
  fs::create_directories(swapped);
  for (int i = 0; i < 3; ++i) {
    const std::string name = "/shard-" + std::to_string(i) + ".bin";
    fb::MatchShardFile f = fb::read_match_shard(shards + name);
    if (i == 0) {
      ASSERT_GE(f.pairs.size(), 2U);
      std::swap(f.pairs[0], f.pairs[1]);
      std::swap(f.matches[0], f.matches[1]);
    }
    fb::write_match_shard(swapped + name, f);
  }
  expect_refused(swapped, "not the list they were dealt from");

  expect_refused(dir_, "no shard files");
}

TEST_F(MatchShards, ShardIndexOutsideTheShardsIsRefused) {
  fb::MatchShardOptions o;
  o.database_path = db_;
  o.num_shards = 2;
  o.shard_index = 2;
  o.output_path = dir_ + "/shard.bin";
  EXPECT_TRUE(
      fbtest::contains(fbtest::error_of([&] { fb::match_database_shard(o); }), "outside [0, 2)"));
  EXPECT_FALSE(fs::exists(o.output_path));
}

TEST_F(MatchShards, CommandLineShardsThenImportsAndVerifiesWithColmap) {
  const std::string cli = fbtest::colmap_boost_path();
  const std::string target = dir_ + "/target.db";
  fs::copy_file(db_, target);
  const std::string shards = dir_ + "/shards";
  fs::create_directories(shards);
  for (int i = 0; i < 2; ++i) {
    const auto r = fbtest::run_command(
        cli + " match --database_path " + db_ + " --num_shards 2 --shard_index " +
        std::to_string(i) + " --output_path " + shards + "/shard-" + std::to_string(i) + ".bin");
    ASSERT_EQ(r.status, 0) << r.output;
    EXPECT_TRUE(fbtest::contains(r.output, "wrote shard " + std::to_string(i) + " of 2"));
  }
  const auto bad =
      fbtest::run_command(cli + " match --database_path " + db_ +
                          " --num_shards 2 --shard_index 5 --output_path " + shards + "/x.bin");
  EXPECT_NE(bad.status, 0);
  EXPECT_TRUE(fbtest::contains(bad.output, "--shard_index 5 is outside [0, 2)"));
  const auto no_output =
      fbtest::run_command(cli + " match --database_path " + db_ + " --num_shards 2");
  EXPECT_NE(no_output.status, 0);
  EXPECT_TRUE(fbtest::contains(no_output.output, "--output_path"));

  const auto r = fbtest::run_command(cli + " import_matches --database_path " + target +
                                     " --input_path " + shards + " --num_threads 2");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fbtest::contains(r.output, "imported 10 pairs"));
  EXPECT_TRUE(fbtest::contains(r.output, "verified with colmap"));
  EXPECT_GT(fbtest::Sql(target).integer("SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0"),
            0);

  // With one verification thread the two-view geometries are those of one `match` run too:
  // COLMAP verifies the pairs in the same order, from the same random seed.
  const std::string one = dir_ + "/one-thread.db";
  fs::copy_file(db_, one);
  const auto r1 = fbtest::run_command(cli + " import_matches --database_path " + one +
                                      " --input_path " + shards + " --num_threads 1");
  ASSERT_EQ(r1.status, 0) << r1.output;
  const std::string single_one = dir_ + "/single-one-thread.db";
  fs::copy_file(db_, single_one);
  const auto m1 =
      fbtest::run_command(cli + " match --database_path " + single_one + " --num_threads 1");
  ASSERT_EQ(m1.status, 0) << m1.output;
  const std::string geometries =
      "SELECT group_concat(pair_id || ':' || rows || ':' || cols || ':' || hex(data) || ':' || "
      "config || ':' || hex(F) || ':' || hex(E) || ':' || hex(H), ';') FROM (SELECT * FROM "
      "two_view_geometries ORDER BY pair_id)";
  EXPECT_EQ(fbtest::Sql(one).text(geometries), fbtest::Sql(single_one).text(geometries));
  EXPECT_EQ(matches_tables(one), matches_tables(single_one));

  // The matches equal those of one verified `match` run.
  const std::string single = dir_ + "/single.db";
  fs::copy_file(db_, single);
  const auto m = fbtest::run_command(cli + " match --database_path " + single + " --num_threads 2");
  ASSERT_EQ(m.status, 0) << m.output;
  EXPECT_EQ(fbtest::Sql(target).text("SELECT group_concat(hex(data)) FROM (SELECT data FROM "
                                     "matches ORDER BY pair_id)"),
            fbtest::Sql(single).text("SELECT group_concat(hex(data)) FROM (SELECT data FROM "
                                     "matches ORDER BY pair_id)"));
}
