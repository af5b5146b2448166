#include "cli_options.hpp"
#include "commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{
      "colmap_boost: boost keypoint descriptors with FeatureBooster networks (CVPR 2023), "
      "COLMAP-style."};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(FEATUREBOOSTER_VERSION));
  add_bench_command(app);
  add_boost_command(app);
  add_boost_image_command(app);
  add_convert_command(app);
  add_draw_matches_command(app);
  add_eval_hpatches_command(app);
  add_eval_multiview_command(app);
  add_eval_pairs_command(app);
  add_eval_sfm_command(app);
  add_export_command(app);
  add_import_command(app);
  add_import_matches_command(app);
  add_match_command(app);
  add_models_command(app);
  add_pipeline_command(app);
  add_restore_command(app);
  return run_command_line(app, argc, argv);
}
