#include <featurebooster/featurebooster.hpp>
#include <iostream>
#include <map>

#include "cli_progress.hpp"
#include "colmap_runner.hpp"
#include "commands.hpp"

namespace fb = featurebooster;

MatchStepResult run_match_step(const fb::MatchDatabaseOptions& options, bool verify,
                               const std::string& log_path) {
  MatchStepResult r;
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
  if (verify) {
    const fb::ColmapDatabase db(options.database_path, fb::ColmapDatabase::Mode::kReadOnly);
    std::map<fb::image_t, std::string> names;
    for (const auto& im : db.images()) names[im.image_id] = im.name;
    std::vector<std::pair<std::string, std::string>> pairs;
    for (const auto& [a, b] : r.summary.pairs) pairs.emplace_back(names[a], names[b]);
    verify_matches_with_colmap(colmap_run_logging_to(log_path), options.database_path, pairs,
                               options.num_threads > 0 ? options.num_threads : -1, {});
    const auto [inlier_pairs, inlier_matches] = db.inlier_statistics();
    r.num_inlier_pairs = inlier_pairs;
    r.num_inlier_matches = inlier_matches;
    std::cout << "verified with colmap matches_importer: " << inlier_pairs << " pairs with "
              << inlier_matches << " inlier matches\n";
  }
  return r;
}

void add_match_command(CLI::App& app) {
  auto o = std::make_shared<fb::MatchDatabaseOptions>();
  auto verify = std::make_shared<int>(1);
  auto cross_check = std::make_shared<int>(1);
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
  cmd->add_option("--cross_check", *cross_check, "Keep mutual nearest neighbours only (0 or 1)")
      ->capture_default_str();
  cmd->add_option("--verify", *verify, "Run COLMAP's geometric verification (0 or 1)")
      ->capture_default_str();
  cmd->add_option("--raw_feature", o->raw_feature, "For raw SIFT databases: sift or rootsift")
      ->capture_default_str()
      ->check(CLI::IsMember({"sift", "rootsift"}));
  cmd->add_option("--num_threads", o->num_threads, "Threads (0: one per core)")
      ->capture_default_str();
  cmd->callback([=] {
    if (o->match_type == "pairs" && o->match_list_path.empty()) {
      throw fb::Error("--match_type pairs needs --match_list_path");
    }
    if (cmd->count("--max_ratio") > 0) o->max_ratio = *ratio;
    if (cmd->count("--max_distance") > 0) o->max_distance = *distance;
    o->cross_check = *cross_check != 0;
    o->progress = progress_printer("match", "pairs");
    run_match_step(*o, *verify != 0, o->database_path + ".colmap.log");
  });
}
