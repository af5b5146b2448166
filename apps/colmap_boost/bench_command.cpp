#include <algorithm>
#include <chrono>
#include <featurebooster/featurebooster.hpp>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>

#include "commands.hpp"
#include "json_output.hpp"

namespace {

namespace fb = featurebooster;

struct BenchOptions {
  std::string model = "SIFT+Boost-F";
  std::string model_config;
  std::vector<int> num_keypoints = {500, 1000, 2000, 4000, 8000};
  int repeats = 10;
  std::string output_path;
};

// Random but realistic inputs: positions across the image, SIFT-like scales, any angle, and
// descriptors in the model's input recipe.
void make_inputs(const fb::ModelConfig& c, int n, fb::RowMatrixXf& g, fb::RowMatrixXf& d) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> pos(-0.7F, 0.7F);
  std::uniform_real_distribution<float> angle(-3.14159F, 3.14159F);
  std::lognormal_distribution<float> scale(1.0F, 0.6F);
  std::uniform_int_distribution<int> byte(0, 255);
  g.resize(n, c.keypoint_dim);
  for (int i = 0; i < n; ++i) {
    g(i, 0) = pos(rng);
    g(i, 1) = pos(rng);
    g(i, 2) = c.geometry == fb::GeometryInput::kXYScore ? 0.5F : scale(rng);
    if (c.keypoint_dim > 3) g(i, 3) = angle(rng);
  }
  if (c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne) {
    fb::RowMatrixXu8 bits(n, c.descriptor_dim / 8);
    for (Eigen::Index i = 0; i < bits.size(); ++i)
      bits.data()[i] = static_cast<unsigned char>(byte(rng));
    d = fb::unpack_bits_pm1(bits);
  } else {
    fb::RowMatrixXu8 sift(n, c.descriptor_dim);
    for (Eigen::Index i = 0; i < sift.size(); ++i)
      sift.data()[i] = static_cast<unsigned char>(byte(rng) / 4);
    d = fb::sift_from_uint8(sift);
  }
}

// The model's weights if installed; otherwise random weights of the same shapes (the cost of
// a dense network does not depend on the values).
fb::Booster load_for_bench(const BenchOptions& o, std::string& weights) {
  try {
    weights = "installed";
    return fb::Booster::load(o.model, o.model_config);
  } catch (const fb::Error&) {
    if (!fb::is_registry_model(o.model)) throw;
    weights = "random (no installed weights)";
    const fb::ModelConfig c = fb::registry_model(o.model);
    return fb::Booster::from_tensors(c, fb::random_weights(c, 0));
  }
}

void run_bench(const BenchOptions& o) {
  std::string weights;
  const fb::Booster booster = load_for_bench(o, weights);
  nlohmann::json results = nlohmann::json::array();
  std::cout << "model " << booster.config().name << ", weights " << weights << ", 1 thread\n";
  for (int n : o.num_keypoints) {
    fb::RowMatrixXf g, d;
    make_inputs(booster.config(), n, g, d);
    booster.boost(g, d);  // warm-up
    std::vector<double> ms;
    for (int r = 0; r < o.repeats; ++r) {
      const auto start = std::chrono::steady_clock::now();
      const fb::RowMatrixXf out = booster.boost(g, d);
      ms.push_back(
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
              .count());
      if (out.rows() != n) throw fb::Error("benchmark produced the wrong number of rows");
    }
    std::nth_element(ms.begin(), ms.begin() + static_cast<std::ptrdiff_t>(ms.size() / 2), ms.end());
    const double median = ms[ms.size() / 2];
    std::cout << "  reference  " << n << " keypoints: median " << median << " ms over " << o.repeats
              << " runs\n";
    results.push_back(
        {{"backend", "reference"},
         {"num_keypoints", n},
         {"median_ms", median},
         {"max_abs_diff", 0.0},
         {"bit_agreement", booster.config().binary ? nlohmann::json(1.0) : nlohmann::json()}});
  }
  if (!o.output_path.empty()) {
    write_json_file(o.output_path, nlohmann::json{{"model", booster.config().name},
                                                  {"threads", 1},
                                                  {"weights", weights},
                                                  {"results", results}});
  }
}

}  // namespace

void add_bench_command(CLI::App& app) {
  auto opts = std::make_shared<BenchOptions>();
  CLI::App* cmd = app.add_subcommand(
      "bench", "Time one boost of an image with N keypoints (median of repeats)");
  cmd->add_option("--model", opts->model, "Registry name, .safetensors, .pth or JSON configuration")
      ->capture_default_str();
  cmd->add_option("--model_config", opts->model_config,
                  "Configuration for a .pth not named after a registry model");
  cmd->add_option("--num_keypoints", opts->num_keypoints, "Keypoint counts, comma-separated")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--repeats", opts->repeats, "Timed runs per count")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_option("--output_path", opts->output_path, "Write the results as JSON");
  cmd->callback([opts] { run_bench(*opts); });
}
