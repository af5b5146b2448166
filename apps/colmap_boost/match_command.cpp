#include <featurebooster/featurebooster.hpp>
#include <iostream>
#include <map>

#include "cli_options.hpp"
#include "cli_progress.hpp"
#include "colmap_runner.hpp"
#include "commands.hpp"

namespace fb = featurebooster;

MatchStepResult run_match_step(fb::MatchDatabaseOptions options, bool verify,
                               const std::string& log_path, const std::string& colmap_path) {
  MatchStepResult r;
  const ColmapRun colmap = colmap_run_logging_to(log_path, colmap_path);
  std::string verifier;
  if (verify) {
    colmap_dialect(colmap);  // a binary that cannot run fails before any matching
    // On the staging copy match_database makes: the database changes only if this succeeds.
    options.verify = [&](const std::string& staging,
                         const std::vector<std::pair<fb::image_t, fb::image_t>>& ids) {
      std::map<fb::image_t, std::string> names;
      for (const auto& im :
           fb::ColmapDatabase(staging, fb::ColmapDatabase::Mode::kReadOnly).images()) {
        names[im.image_id] = im.name;
      }
      std::vector<std::pair<std::string, std::string>> pairs;
      pairs.reserve(ids.size());
      for (const auto& [a, b] : ids) pairs.emplace_back(names[a], names[b]);
      verifier = verify_matches_with_colmap(colmap, staging, pairs,
                                            options.num_threads > 0 ? options.num_threads : -1, {});
    };
  }
  r.summary = fb::match_database(options);
  const double pps =
      r.summary.seconds > 0 ? static_cast<double>(r.summary.pairs.size()) / r.summary.seconds : 0.0;
  std::cout << "matched " << r.summary.pairs.size() << " pairs ("
            << (r.summary.binary ? "binary, Hamming" : "float, L2") << ", "
            << (r.summary.options.max_ratio
                    ? "ratio " + std::to_string(*r.summary.options.max_ratio)
                    : std::string("no ratio test"))
            << (r.summary.options.max_distance
                    ? ", distance " + std::to_string(*r.summary.options.max_distance)
                    : std::string())
            << (r.summary.options.cross_check ? ", mutual" : "") << "): " << r.summary.num_matches
            << " matches in " << r.summary.seconds << " s, " << pps << " pairs/s\n";
  if (r.summary.num_featureless_pairs > 0) {
    std::cout << "skipped " << r.summary.num_featureless_pairs
              << " pairs with an image without keypoints\n";
  }
  if (r.summary.num_duplicate_pairs > 0) {
    std::cout << "matched " << r.summary.num_duplicate_pairs
              << " pairs listed more than once only once\n";
  }
  if (verify) {
    const fb::ColmapDatabase db(options.database_path, fb::ColmapDatabase::Mode::kReadOnly);
    const auto [inlier_pairs, inlier_matches] = db.inlier_statistics();
    r.num_inlier_pairs = inlier_pairs;
    r.num_inlier_matches = inlier_matches;
    std::cout << "verified with colmap " << verifier << ": " << inlier_pairs << " pairs with "
              << inlier_matches << " inlier matches\n";
  }
  return r;
}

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
  cmd->add_option("--max_ratio", *ratio,
                  "Lowe's ratio test (default: the model's, from the registry; 1 switches it off)");
  cmd->add_option(
      "--max_distance", *distance,
      "Distance test: Hamming bits or L2 (default: the model's; negative switches it off)");
  add_boolean_option(cmd, "--cross_check", o->cross_check, "Keep mutual nearest neighbours only");
  add_boolean_option(cmd, "--verify", *verify, "Run COLMAP's geometric verification");
  cmd->add_option("--raw_feature", o->raw_feature, "For raw SIFT databases: sift or rootsift")
      ->capture_default_str()
      ->check(CLI::IsMember({"sift", "rootsift"}));
  add_num_threads_option(cmd, o->num_threads);
  auto colmap_path = std::make_shared<std::string>();
  add_colmap_path_option(cmd, *colmap_path);
  cmd->callback([=] {
    if (o->match_type == "pairs" && o->match_list_path.empty()) {
      throw fb::Error("--match_type pairs needs --match_list_path");
    }
    if (cmd->count("--max_ratio") > 0) o->max_ratio = *ratio;
    if (cmd->count("--max_distance") > 0) o->max_distance = *distance;
    o->progress = progress_printer("match", "pairs");
    run_match_step(*o, *verify, o->database_path + ".colmap.log", *colmap_path);
  });
}
