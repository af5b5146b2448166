#include <algorithm>
#include <chrono>
#include <featurebooster/featurebooster.hpp>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <random>
#include <sstream>
#include <thread>

#include "cli_options.hpp"
#include "commands.hpp"
#include "json_output.hpp"
#include "torch_baseline.hpp"

namespace {

namespace fb = featurebooster;

struct BenchOptions {
  std::string model = "SIFT+Boost-F";
  std::string model_config;
  std::vector<int> num_keypoints = {500, 1000, 2000, 4000, 8000};
  int repeats = 10;
  int num_threads = 1;
  std::vector<std::string> backends = {"reference", "fast", "int8", "bf16", "libtorch"};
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

double median_ms(const std::function<fb::RowMatrixXf()>& boost, int repeats, Eigen::Index rows) {
  boost();  // warm-up: first-touch allocations, thread start, caches
  std::vector<double> ms;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    const fb::RowMatrixXf out = boost();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                     .count());
    if (out.rows() != rows) throw fb::Error("benchmark produced the wrong number of rows");
  }
  std::nth_element(ms.begin(), ms.begin() + static_cast<std::ptrdiff_t>(ms.size() / 2), ms.end());
  return ms[ms.size() / 2];
}

// One backend's boost function, or empty with `why` when this build or CPU lacks it.
std::function<fb::RowMatrixXf(const fb::RowMatrixXf&, const fb::RowMatrixXf&)> backend_runner(
    const std::string& name, const fb::Booster& booster, const BenchOptions& o, std::string& why,
    std::string& engine) {
  if (name == "libtorch") {
    std::shared_ptr<TorchBaseline> torch =
        load_torch_baseline(booster.config(), booster.tensors(), o.num_threads, why);
    if (!torch) return {};
    engine = "LibTorch";
    return
        [torch](const fb::RowMatrixXf& g, const fb::RowMatrixXf& d) { return torch->boost(g, d); };
  }
  try {
    auto b = std::make_shared<fb::Booster>(
        booster.with_engine({fb::parse_backend(name), o.num_threads, /*force_precision=*/true}));
    engine = b->engine_description();
    return [b](const fb::RowMatrixXf& g, const fb::RowMatrixXf& d) { return b->boost(g, d); };
  } catch (const fb::Error& e) {
    why = e.what();
    return {};
  }
}

void run_bench(const BenchOptions& o) {
  std::string weights;
  const fb::Booster booster = load_for_bench(o, weights);
  const fb::Booster reference = booster.with_engine({fb::Backend::kReference, 1});
  const bool binary = booster.config().binary;
  std::cout << "model " << booster.config().name << ", weights " << weights << ", " << o.num_threads
            << " thread(s)\n";
  struct Runner {
    std::string name, engine;
    std::function<fb::RowMatrixXf(const fb::RowMatrixXf&, const fb::RowMatrixXf&)> boost;
  };
  std::vector<Runner> runners;
  for (const std::string& name : o.backends) {
    Runner r;
    r.name = name;
    std::string why;
    r.boost = backend_runner(name, booster, o, why, r.engine);
    if (!r.boost) {
      std::cout << "  skipping " << name << ": " << why << '\n';
      continue;
    }
    runners.push_back(std::move(r));
  }
  nlohmann::json results = nlohmann::json::array();
  for (int n : o.num_keypoints) {
    fb::RowMatrixXf g, d;
    make_inputs(booster.config(), n, g, d);
    const fb::RowMatrixXf want = reference.boost(g, d);
    for (const Runner& r : runners) {
      const fb::RowMatrixXf got = r.boost(g, d);
      nlohmann::json diff, bits;
      if (n > 0 && binary) {
        bits = static_cast<double>(((got.array() >= 0.0F) == (want.array() >= 0.0F)).count()) /
               static_cast<double>(want.size());
      } else if (n > 0) {
        diff = static_cast<double>((got - want).cwiseAbs().maxCoeff());
      }
      const double ms = median_ms([&] { return r.boost(g, d); }, o.repeats, n);
      std::cout << "  " << r.name << " (" << r.engine << ")  " << n << " keypoints: median " << ms
                << " ms over " << o.repeats << " runs";
      if (!diff.is_null()) std::cout << ", max |diff| " << diff.get<double>();
      if (!bits.is_null()) std::cout << ", identical bits " << bits.get<double>();
      std::cout << '\n';
      results.push_back({{"backend", r.name},
                         {"engine", r.engine},
                         {"num_keypoints", n},
                         {"median_ms", ms},
                         {"max_abs_diff", diff},
                         {"bit_agreement", bits}});
    }
  }
  if (!o.output_path.empty()) {
    write_json_file(o.output_path, nlohmann::json{{"model", booster.config().name},
                                                  {"threads", o.num_threads},
                                                  {"weights", weights},
                                                  {"isa", fb::cpu_isa_name()},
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
  add_num_threads_option(cmd, opts->num_threads, "Threads for one boost (0: one per core)");
  cmd->add_option("--backend", opts->backends,
                  "Backends, comma-separated: reference, fast, int8, bf16, libtorch")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--output_path", opts->output_path, "Write the results as JSON");
  cmd->callback([opts] {
    // 0 is one per core, as everywhere; the reports and LibTorch want the count.
    if (opts->num_threads == 0) {
      opts->num_threads = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    }
    run_bench(*opts);
  });
}
