#include <featurebooster/colmap/database.hpp>
#include <featurebooster/featurebooster.hpp>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <optional>
#include <regex>

#include "cli_options.hpp"
#include "cli_progress.hpp"
#include "colmap_runner.hpp"
#include "commands.hpp"
#include "eval_features.hpp"
#include "json_output.hpp"

namespace {

namespace fb = featurebooster;
namespace fs = std::filesystem;

struct PipelineOptions {
  std::string image_path;
  std::string workspace_path;
  std::string model;
  std::string model_config;
  std::string input_database_path;  // start from this database instead of extracting
  std::string output_path;          // statistics JSON (default: WORKSPACE/stats.json)
  std::string match_type = "exhaustive";
  std::string match_list_path;
  std::string feature_extractor_args;
  std::string mapper = "incremental";  // or "global": COLMAP 4's global_mapper
  std::string mapper_args;
  int num_threads = 0;
  int random_seed = -1;             // seeds verification and the mapper; -1: COLMAP's own
  std::optional<double> max_ratio;  // unset: the booster's (or SIFT's) own ratio test
  std::string backend = "fast";
  std::string colmap_path;
  bool overwrite = false;
};

// model_analyzer's report, under the ETH benchmark's names.
nlohmann::json parse_model_analyzer(const std::string& text) {
  const std::pair<const char*, const char*> fields[] = {
      {"num_reg_images", "Registered images:\\s*([0-9.]+)"},
      {"num_sparse_points", "Points:\\s*([0-9.]+)"},
      {"num_observations", "Observations:\\s*([0-9.]+)"},
      {"mean_track_length", "Mean track length:\\s*([0-9.]+)"},
      {"num_observations_per_image", "Mean observations per image:\\s*([0-9.]+)"},
      {"mean_reproj_error", "Mean reprojection error:\\s*([0-9.]+)"}};
  nlohmann::json j;
  for (const auto& [key, pattern] : fields) {
    std::smatch m;
    if (!std::regex_search(text, m, std::regex(pattern))) {
      throw fb::Error(std::string("cannot find '") + key + "' in colmap model_analyzer's output");
    }
    j[key] = std::stod(m[1]);
  }
  for (const char* key : {"num_reg_images", "num_sparse_points", "num_observations"}) {
    j[key] = static_cast<std::int64_t>(j[key].get<double>());
  }
  return j;
}

void print_row(const std::string& method, const nlohmann::json& s) {
  std::cout << std::left << std::setw(16) << "method" << std::right << std::setw(8) << "images"
            << std::setw(8) << "reg" << std::setw(10) << "points" << std::setw(12) << "obs"
            << std::setw(8) << "track" << std::setw(10) << "reproj" << std::setw(12) << "inl.pairs"
            << std::setw(14) << "inl.matches" << '\n';
  std::cout << std::left << std::setw(16) << method << std::right << std::setw(8)
            << s["num_images"].get<std::int64_t>() << std::setw(8)
            << s["num_reg_images"].get<std::int64_t>() << std::setw(10)
            << s["num_sparse_points"].get<std::int64_t>() << std::setw(12)
            << s["num_observations"].get<std::int64_t>() << std::setw(8) << std::fixed
            << std::setprecision(2) << s["mean_track_length"].get<double>() << std::setw(10)
            << std::setprecision(3) << s["mean_reproj_error"].get<double>() << std::setw(12)
            << s["num_inlier_pairs"].get<std::int64_t>() << std::setw(14)
            << s["num_inlier_matches"].get<std::int64_t>() << '\n';
}

// COLMAP's incremental `mapper`, or its global one, which needs focal-length priors:
// view_graph_calibrator estimates them from the verified pairs where no camera has one.
void run_mapper(const ColmapRun& colmap, const PipelineOptions& o, const std::string& db,
                const fs::path& sparse, const std::string& threads) {
  const ColmapDialect& dialect = colmap_dialect(colmap);
  const std::string command = o.mapper == "global" ? "global_mapper" : "mapper";
  std::vector<std::string> args = {
      "--database_path", db, "--image_path", o.image_path, "--output_path", sparse.string()};
  if (o.mapper == "global") {
    if (fb::ColmapDatabase(db, fb::ColmapDatabase::Mode::kReadOnly)
            .num_cameras_without_prior_focal_length() > 0) {
      std::cerr << "pipeline: colmap view_graph_calibrator (cameras without focal-length priors)\n";
      std::vector<std::string> calibrator_args = {"--database_path", db};
      for (auto& a : dialect.random_seed_args("view_graph_calibrator", o.random_seed)) {
        calibrator_args.push_back(a);
      }
      run_colmap(colmap, "view_graph_calibrator", calibrator_args);
    }
    std::cerr << "pipeline: colmap global_mapper\n";
    args.insert(args.end(), {"--GlobalMapper.num_threads", threads});
  } else {
    std::cerr << "pipeline: colmap mapper\n";
    args.insert(args.end(), {"--Mapper.num_threads", threads});
    // COLMAP drops models under 10 images unless they hold every image; small sets would then
    // fail on one unregistered image. The statistics use the largest model either way.
    if (o.mapper_args.find("--Mapper.min_model_size") == std::string::npos) {
      args.insert(args.end(), {"--Mapper.min_model_size", "3"});
    }
  }
  for (auto& a : dialect.random_seed_args(command, o.random_seed)) args.push_back(a);
  for (const auto& a : split_args(o.mapper_args)) args.push_back(a);
  run_colmap(colmap, command, args);
}

void run_pipeline(const PipelineOptions& o) {
  const fs::path w = o.workspace_path;
  const std::string db = (w / "database.db").string();
  const fs::path sparse = w / "sparse";
  if ((fs::exists(db) || fs::exists(sparse)) && !o.overwrite) {
    throw fb::Error("workspace '" + o.workspace_path +
                    "' already holds a database or sparse models; pass --overwrite 1");
  }
  // The binary is asked first: one that cannot run, or lacks the mapper, changes nothing.
  fs::create_directories(w);
  const ColmapRun colmap = colmap_run_logging_to((w / "colmap.log").string(), o.colmap_path);
  const ColmapDialect& dialect = colmap_dialect(colmap);
  const std::string version =
      dialect.version() ? to_string(*dialect.version()) : std::string("(version unknown)");
  std::cerr << "pipeline: COLMAP " << version << " (" << colmap.executable << ")\n";
  if (o.mapper == "global" && !dialect.has_global_mapper()) {
    throw fb::Error("--mapper global runs COLMAP 4's global_mapper, which COLMAP " + version +
                    " ('" + colmap.executable +
                    "') lacks; use --mapper incremental or a COLMAP 4 (--colmap_path)");
  }
  fs::remove(db);
  fs::remove_all(sparse);
  fs::create_directories(sparse);
  const std::string threads = std::to_string(o.num_threads > 0 ? o.num_threads : -1);
  const bool raw = o.model == "sift" || o.model == "rootsift";
  // Fail on a bad model before minutes of extraction; rows name our models and the authors' apart.
  const std::string method =
      raw ? o.model
          : model_label(o.model, fb::Booster::load(o.model, o.model_config).config().name);

  if (!o.input_database_path.empty()) {
    fb::copy_database(o.input_database_path, db);
    std::cerr << "pipeline: using features of " << o.input_database_path << '\n';
  } else {
    // COLMAP numbers images as its extraction threads finish them; one thread numbers them in
    // name order, which a seeded run needs to repeat (matching depends on which image is first).
    const bool seeded = o.random_seed >= 0;
    std::cerr << "pipeline: colmap feature_extractor"
              << (seeded ? " (one thread: --random_seed numbers images in name order)" : "")
              << '\n';
    std::vector<std::string> args = {"--database_path",
                                     db,
                                     "--image_path",
                                     o.image_path,
                                     "--SiftExtraction.use_gpu",
                                     "0",
                                     "--SiftExtraction.num_threads",
                                     seeded ? "1" : threads};
    for (const auto& a : split_args(o.feature_extractor_args)) args.push_back(a);
    run_colmap(colmap, "feature_extractor", args);
  }
  if (!raw) {
    fb::BoostDatabaseOptions b;
    b.database_path = db;
    b.model = o.model;
    b.model_config = o.model_config;
    b.num_threads = o.num_threads;
    b.backend = o.backend;
    b.progress = progress_printer("boost", "images");
    const auto s = fb::boost_database(b);
    std::cout << "boosted " << s.num_images << " images with " << s.state.model << " in "
              << s.seconds << " s\n";
  }
  fb::MatchDatabaseOptions m;
  m.database_path = db;
  m.match_type = o.match_type;
  m.match_list_path = o.match_list_path;
  m.raw_feature = raw ? o.model : "sift";
  m.num_threads = o.num_threads;
  m.max_ratio = o.max_ratio;
  m.progress = progress_printer("match", "pairs");
  const MatchStepResult matched =
      run_match_step(m, true, colmap.log_path, o.colmap_path, o.random_seed);

  run_mapper(colmap, o, db, sparse, threads);

  nlohmann::json best;
  for (const auto& entry : fs::directory_iterator(sparse)) {
    if (!entry.is_directory()) continue;
    const nlohmann::json s = parse_model_analyzer(
        run_colmap(colmap, "model_analyzer", {"--path", entry.path().string()}));
    if (best.is_null() || s["num_reg_images"] > best["num_reg_images"]) best = s;
  }
  if (best.is_null())
    throw fb::Error("colmap " + o.mapper + " mapper reconstructed no model; see " +
                    colmap.log_path);
  const fb::ColmapDatabase database(db, fb::ColmapDatabase::Mode::kReadOnly);
  best["num_images"] = static_cast<std::int64_t>(database.images().size());
  best["num_inlier_pairs"] = matched.num_inlier_pairs;
  best["num_inlier_matches"] = matched.num_inlier_matches;
  best["method"] = method;
  // The ratio test changes the points more than most boosters do: say which one ran.
  const auto& ratio = matched.summary.options.max_ratio;
  best["max_ratio"] = ratio ? nlohmann::json(*ratio) : nlohmann::json(nullptr);
  best["mapper"] = o.mapper;
  best["colmap_version"] = version;

  const std::string stats = o.output_path.empty() ? (w / "stats.json").string() : o.output_path;
  write_json_file(stats, best);
  print_row(method, best);
  std::cout << "statistics: " << stats << '\n';
}

}  // namespace

void add_pipeline_command(CLI::App& app) {
  auto o = std::make_shared<PipelineOptions>();
  CLI::App* cmd = app.add_subcommand(
      "pipeline",
      "COLMAP SIFT extraction, boosting, matching, verification, mapper and model statistics");
  cmd->add_option("--image_path", o->image_path, "Folder of images")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--workspace_path", o->workspace_path,
                  "Folder for database.db, sparse/, colmap.log, stats.json")
      ->required();
  add_model_options(cmd, o->model, o->model_config, "sift, rootsift, ");
  add_backend_option(cmd, o->backend);
  add_renamed_option(cmd, "--input_database_path", "--database_path", o->input_database_path,
                     "Start from this database's features (copied) instead of extracting", false);
  cmd->add_option("--output_path", o->output_path,
                  "Statistics JSON (default WORKSPACE/stats.json)");
  cmd->add_option("--match_type", o->match_type, "exhaustive or pairs")
      ->capture_default_str()
      ->check(CLI::IsMember({"exhaustive", "pairs"}));
  cmd->add_option("--match_list_path", o->match_list_path, "For --match_type pairs");
  cmd->add_option(
      "--feature_extractor_args", o->feature_extractor_args,
      "Options passed to colmap feature_extractor, e.g. \"--ImageReader.single_camera 1\"");
  cmd->add_option("--mapper", o->mapper,
                  "incremental (colmap mapper) or global (COLMAP 4's global_mapper)")
      ->capture_default_str()
      ->check(CLI::IsMember({"incremental", "global"}));
  cmd->add_option("--mapper_args", o->mapper_args,
                  "Options passed to colmap mapper or global_mapper");
  add_num_threads_option(cmd, o->num_threads);
  add_colmap_path_option(cmd, o->colmap_path);
  add_random_seed_option(cmd, o->random_seed);
  auto ratio = std::make_shared<double>(0.0);
  add_max_ratio_option(
      cmd, *ratio,
      "Lowe's ratio test for matching (default: the booster's own, SIFT's 0.8; 1 switches it off)");
  add_boolean_option(cmd, "--overwrite", o->overwrite, "Replace an earlier run in the workspace");
  cmd->callback([o, cmd, ratio] {
    if (cmd->count("--max_ratio") > 0) o->max_ratio = *ratio;
    run_pipeline(*o);
  });
}
