#include <featurebooster/featurebooster.hpp>
#include <iostream>
#include <map>

#include "cli_options.hpp"
#include "cli_progress.hpp"
#include "colmap_runner.hpp"
#include "commands.hpp"

namespace fb = featurebooster;

namespace {

// COLMAP's verification of the staging copy match_database / import_matches make: the database
// changes only if it succeeds. `verifier` gets the version of the COLMAP that ran.
fb::VerifyMatches colmap_verifier(const ColmapRun& colmap, int num_threads, int random_seed,
                                  std::string& verifier) {
  colmap_dialect(colmap);  // a binary that cannot run fails before any matching
  return
      [&colmap, num_threads, random_seed, &verifier](
          const std::string& staging, const std::vector<std::pair<fb::image_t, fb::image_t>>& ids) {
        std::map<fb::image_t, std::string> names;
        for (const auto& im :
             fb::ColmapDatabase(staging, fb::ColmapDatabase::Mode::kReadOnly).images()) {
          names[im.image_id] = im.name;
        }
        std::vector<std::pair<std::string, std::string>> pairs;
        pairs.reserve(ids.size());
        for (const auto& [a, b] : ids) pairs.emplace_back(names[a], names[b]);
        verifier = verify_matches_with_colmap(colmap, staging, pairs,
                                              num_threads > 0 ? num_threads : -1, random_seed);
      };
}

void print_verified(const std::string& database_path, const std::string& verifier,
                    MatchStepResult& r) {
  const fb::ColmapDatabase db(database_path, fb::ColmapDatabase::Mode::kReadOnly);
  const auto [inlier_pairs, inlier_matches] = db.inlier_statistics();
  r.num_inlier_pairs = inlier_pairs;
  r.num_inlier_matches = inlier_matches;
  std::cout << "verified with colmap " << verifier << ": " << inlier_pairs << " pairs with "
            << inlier_matches << " inlier matches\n";
}

void print_matched(const fb::MatchDatabaseSummary& s) {
  const double pps = s.seconds > 0 ? static_cast<double>(s.pairs.size()) / s.seconds : 0.0;
  std::cout << "matched " << s.pairs.size() << " pairs ("
            << (s.binary ? "binary, Hamming" : "float, L2") << ", "
            << (s.options.max_ratio ? "ratio " + std::to_string(*s.options.max_ratio)
                                    : std::string("no ratio test"))
            << (s.options.max_distance ? ", distance " + std::to_string(*s.options.max_distance)
                                       : std::string())
            << (s.options.cross_check ? ", mutual" : "")
            << (!s.binary && s.options.product != fb::MatchOptions::Product::kExact
                    ? std::string(", ") + fb::float_product_name(s.options.product) + " products"
                    : std::string())
            << "): " << s.num_matches << " matches in " << s.seconds << " s, " << pps
            << " pairs/s\n";
  if (s.num_featureless_pairs > 0) {
    std::cout << "skipped " << s.num_featureless_pairs
              << " pairs with an image without keypoints\n";
  }
  if (s.num_duplicate_pairs > 0) {
    std::cout << "matched " << s.num_duplicate_pairs << " pairs listed more than once only once\n";
  }
}

}  // namespace

MatchStepResult run_match_step(fb::MatchDatabaseOptions options, bool verify,
                               const std::string& log_path, const std::string& colmap_path,
                               int random_seed) {
  MatchStepResult r;
  const ColmapRun colmap = colmap_run_logging_to(log_path, colmap_path);
  std::string verifier;
  if (verify) options.verify = colmap_verifier(colmap, options.num_threads, random_seed, verifier);
  r.summary = fb::match_database(options);
  print_matched(r.summary);
  if (verify) print_verified(options.database_path, verifier, r);
  return r;
}

namespace {

// Shard options of `match`: with --num_shards, one share of the pairs goes to --output_path.
struct ShardArguments {
  int num_shards = 0;
  int shard_index = 0;
  std::string output_path;
};

void add_shard_options(CLI::App* cmd, ShardArguments& a) {
  cmd->add_option("--num_shards", a.num_shards,
                  "Match one of N shards of the pairs from the read-only database into "
                  "--output_path, without verification (see import_matches)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--shard_index", a.shard_index, "With --num_shards: which shard, 0 to N - 1");
  cmd->add_option("--output_path", a.output_path, "With --num_shards: the shard file to write");
}

void run_match_shard(const fb::MatchPairsOptions& options, const ShardArguments& a) {
  fb::MatchShardOptions o;
  static_cast<fb::MatchPairsOptions&>(o) = options;
  o.num_shards = a.num_shards;
  o.shard_index = a.shard_index;
  o.output_path = a.output_path;
  const fb::MatchShardSummary s = fb::match_database_shard(o);
  print_matched(s);
  std::cout << "wrote shard " << a.shard_index << " of " << a.num_shards << " (" << s.pairs.size()
            << " of " << s.num_dealt_pairs << " pairs) to " << a.output_path << '\n';
}

}  // namespace

void add_match_command(CLI::App& app) {
  auto o = std::make_shared<fb::MatchDatabaseOptions>();
  auto verify = std::make_shared<bool>(true);
  auto ratio = std::make_shared<double>(0.0);
  auto distance = std::make_shared<double>(0.0);
  CLI::App* cmd = app.add_subcommand(
      "match", "Match a database's (boosted or raw SIFT) descriptors, then verify with COLMAP");
  cmd->add_option("--database_path", o->database_path, "COLMAP database")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--match_type", o->match_type, "exhaustive or pairs")
      ->capture_default_str()
      ->check(CLI::IsMember({"exhaustive", "pairs"}));
  cmd->add_option("--match_list_path", o->match_list_path,
                  "For --match_type pairs: lines of 'NAME1 NAME2'");
  add_max_ratio_option(cmd, *ratio,
                       "Lowe's ratio test (default: the booster's own; 1 switches it off)");
  cmd->add_option(
      "--max_distance", *distance,
      "Distance test: Hamming bits or L2 (default: the model's; negative switches it off)");
  add_boolean_option(cmd, "--cross_check", o->cross_check, "Keep mutual nearest neighbours only");
  add_boolean_option(cmd, "--verify", *verify, "Run COLMAP's geometric verification");
  auto product = std::make_shared<std::string>("exact");
  cmd->add_option("--float_product", *product,
                  "Float descriptors: exact, or bf16 products (about twice the rate on CPUs with "
                  "AVX512-BF16), or int8 ones (about 2.5 times, AVX512-VNNI); candidates "
                  "re-measured exactly, nearly all matches the same")
      ->capture_default_str()
      ->check(CLI::IsMember({"exact", "bf16", "int8"}));
  cmd->add_option("--raw_feature", o->raw_feature, "For raw SIFT databases: sift or rootsift")
      ->capture_default_str()
      ->check(CLI::IsMember({"sift", "rootsift"}));
  add_num_threads_option(cmd, o->num_threads);
  auto colmap_path = std::make_shared<std::string>();
  add_colmap_path_option(cmd, *colmap_path);
  auto random_seed = std::make_shared<int>(-1);
  add_random_seed_option(cmd, *random_seed);
  auto shard = std::make_shared<ShardArguments>();
  add_shard_options(cmd, *shard);
  cmd->callback([=] {
    if (o->match_type == "pairs" && o->match_list_path.empty()) {
      throw fb::Error("--match_type pairs needs --match_list_path");
    }
    if (cmd->count("--max_ratio") > 0) o->max_ratio = *ratio;
    if (cmd->count("--max_distance") > 0) o->max_distance = *distance;
    o->float_product = fb::parse_float_product(*product);
    o->progress = progress_printer("match", "pairs");
    if (cmd->count("--num_shards") > 0) {
      if (cmd->count("--verify") > 0 && *verify) {
        throw fb::Error("--num_shards does not verify; import_matches --verify does");
      }
      run_match_shard(*o, *shard);
      return;
    }
    if (cmd->count("--shard_index") > 0 || cmd->count("--output_path") > 0) {
      throw fb::Error("--shard_index and --output_path go with --num_shards");
    }
    run_match_step(*o, *verify, o->database_path + ".colmap.log", *colmap_path, *random_seed);
  });
}

namespace {

struct ImportMatchesArguments {
  fb::ImportMatchesOptions options;
  bool verify = true;
  int num_threads = 0;
  int random_seed = -1;
  std::string colmap_path;
};

void run_import_matches(const ImportMatchesArguments& a) {
  const std::string& db = a.options.database_path;
  const ColmapRun colmap = colmap_run_logging_to(db + ".colmap.log", a.colmap_path);
  std::string verifier;
  fb::ImportMatchesOptions options = a.options;
  if (a.verify) options.verify = colmap_verifier(colmap, a.num_threads, a.random_seed, verifier);
  const fb::ImportMatchesSummary s = fb::import_matches(options);
  std::cout << "imported " << s.pairs.size() << " pairs (" << s.num_matches << " matches) from "
            << s.num_shards << " shards into " << db << '\n';
  MatchStepResult r;
  if (a.verify) print_verified(db, verifier, r);
}

}  // namespace

void add_import_matches_command(CLI::App& app) {
  auto a = std::make_shared<ImportMatchesArguments>();
  const std::string about =
      "Merge the shard files of `match --num_shards` into a database, then verify with COLMAP";
  CLI::App* cmd = app.add_subcommand("import_matches", about);
  cmd->add_option("--database_path", a->options.database_path,
                  "COLMAP database the shards were made from")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--input_path", a->options.input_path,
                  "Folder of shard files (every *.bin in it)")
      ->required()
      ->check(CLI::ExistingDirectory);
  add_boolean_option(cmd, "--verify", a->verify, "Run COLMAP's geometric verification");
  add_num_threads_option(cmd, a->num_threads,
                         "Threads for COLMAP's verification (0: one per core)");
  add_colmap_path_option(cmd, a->colmap_path);
  add_random_seed_option(cmd, a->random_seed);
  cmd->callback([a] { run_import_matches(*a); });
}
