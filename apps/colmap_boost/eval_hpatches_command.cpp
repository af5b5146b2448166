#include <chrono>
#include <featurebooster/core/error.hpp>
#include <featurebooster/eval/evaluation.hpp>
#include <featurebooster/eval/plots.hpp>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli_options.hpp"
#include "commands.hpp"
#include "eval_features.hpp"
#include "json_output.hpp"
#include "results_table.hpp"

namespace {

namespace fb = featurebooster;

struct HpatchesOptions {
  std::string dataset_path;
  std::vector<std::string> methods;
  std::string output_path;
  std::string plot_path;
  ExtractionCli extraction;
};

struct Tally {
  std::vector<double> sums = std::vector<double>(10, 0.0);
  int pairs = 0;
  nlohmann::json mean() const {
    if (pairs == 0) return nlohmann::json::array();
    nlohmann::json a = nlohmann::json::array();
    for (double s : sums) a.push_back(s / pairs);
    return a;
  }
  void add(const std::vector<double>& acc) {
    for (std::size_t i = 0; i < sums.size(); ++i) sums[i] += acc[i];
    ++pairs;
  }
};

std::vector<double> as_vector(const nlohmann::json& a) {
  std::vector<double> v;
  for (const auto& x : a) v.push_back(x.get<double>());
  return v;
}

void run_hpatches(const HpatchesOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  const std::vector<fb::HpatchesSequence> sequences = fb::read_hpatches_sequences(o.dataset_path);
  std::vector<EvalMethod> methods;
  for (const auto& m : o.methods) methods.emplace_back(m);  // bad names fail before extracting
  SiftCache sift(extraction_options(o.extraction));
  const std::vector<double> thresholds = fb::mma_thresholds();

  nlohmann::json results = {{"thresholds", {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}},
                            {"methods", nlohmann::json::object()}};
  std::vector<fb::MmaCurves> curves;
  for (const EvalMethod& method : methods) {
    Tally all, illumination, viewpoint;
    double features = 0, matches = 0;
    int images = 0;
    for (std::size_t s = 0; s < sequences.size(); ++s) {
      const fb::HpatchesSequence& seq = sequences[s];
      if (method.feature() != "orb") sift.extract(seq.path, seq.images);
      const EvalFeatures reference = method.features(seq.path, seq.images[0], sift);
      features += static_cast<double>(reference.keypoints.rows());
      ++images;
      for (std::size_t k = 1; k < seq.images.size(); ++k) {
        const EvalFeatures other = method.features(seq.path, seq.images[k], sift);
        features += static_cast<double>(other.keypoints.rows());
        ++images;
        const fb::HpatchesPairAccuracy pair =
            fb::hpatches_pair_accuracy(reference.keypoints, reference.descriptors, other.keypoints,
                                       other.descriptors, seq.homographies[k - 1], thresholds);
        matches += static_cast<double>(pair.num_matches);
        all.add(pair.accuracy);
        (seq.illumination ? illumination : viewpoint).add(pair.accuracy);
      }
      std::cerr << "eval_hpatches: " << method.name() << ": " << s + 1 << " / " << sequences.size()
                << " sequences\n";
    }
    nlohmann::json r = {{"num_features", features / images},
                        {"num_matches", matches / all.pairs},
                        {"mma",
                         {{"all", all.mean()},
                          {"illumination", illumination.mean()},
                          {"viewpoint", viewpoint.mean()}}}};
    results["methods"][method.name()] = r;
    curves.push_back({method.label(), as_vector(r["mma"]["all"]),
                      as_vector(r["mma"]["illumination"]), as_vector(r["mma"]["viewpoint"])});
  }
  write_json_file(o.output_path, results);
  if (!o.plot_path.empty()) fb::write_png(o.plot_path, fb::plot_mma_curves(thresholds, curves));

  const std::vector<TableColumn> columns = {{"features", 10, 1}, {"matches", 10, 1}, {"MMA@1"},
                                            {"MMA@3"},           {"MMA@5"},          {"MMA@10"}};
  print_table_header(columns);
  for (std::size_t i = 0; i < curves.size(); ++i) {
    const fb::MmaCurves& c = curves[i];
    const auto& r = results["methods"][methods[i].name()];
    std::vector<double> row = {r["num_features"].get<double>(), r["num_matches"].get<double>()};
    for (int t : {0, 2, 4, 9}) row.push_back(c.all[static_cast<std::size_t>(t)]);
    print_table_row(c.method, columns, row);
  }
  print_results_written(o.output_path, start);
}

}  // namespace

void add_eval_hpatches_command(CLI::App& app) {
  auto o = std::make_shared<HpatchesOptions>();
  CLI::App* cmd = app.add_subcommand(
      "eval_hpatches",
      "Mean matching accuracy at 1..10 px on HPatches-layout sequences (D2-Net protocol)");
  add_renamed_option(cmd, "--dataset_path", "--root", o->dataset_path,
                     "Folder of sequences i_* and v_* (images 1..N, H_1_k)", true)
      ->check(CLI::ExistingDirectory);
  add_methods_and_results_options(cmd, o->methods, o->output_path);
  cmd->add_option("--plot_path", o->plot_path, "MMA curves as PNG");
  add_extraction_options(cmd, o->extraction);
  cmd->callback([o] { run_hpatches(*o); });
}
