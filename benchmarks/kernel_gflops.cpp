// kernel_gflops: GFLOP/s of the fast engine's dense kernels on every ISA and precision this CPU
// supports, for the layer shapes of the published models, on one thread. Rows are fed in
// 256-row tiles as the network does. A tuning aid: compare it with fma_peak's floor.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "fast/kernels.hpp"

namespace fast = featurebooster::fast;

namespace {

constexpr int kRows = 2000;
constexpr int kTile = 256;
constexpr fast::Isa kIsas[] = {fast::Isa::kGeneric, fast::Isa::kAvx2, fast::Isa::kAvx512};
constexpr fast::Precision kPrecisions[] = {fast::Precision::kFloat32, fast::Precision::kBFloat16,
                                           fast::Precision::kInt8};

std::vector<float> uniform_values(std::size_t n, std::mt19937& rng) {
  std::uniform_real_distribution<float> uniform(-1.0F, 1.0F);
  std::vector<float> v(n);
  for (float& x : v) x = uniform(rng);
  return v;
}

// The best of several timed passes over all rows (the first pass warms the caches).
double gflops(fast::Isa isa, fast::Precision precision, int in, int out) {
  std::mt19937 rng(7);
  const std::vector<float> weight = uniform_values(static_cast<std::size_t>(out) * in, rng);
  const std::vector<float> bias = uniform_values(out, rng);
  const std::vector<float> x = uniform_values(static_cast<std::size_t>(kRows) * in, rng);
  std::vector<float> y(static_cast<std::size_t>(kRows) * out);
  const fast::PackedLinear w = fast::pack_linear(weight.data(), bias.data(), out, in, precision);
  double best = 1e30;
  double total = 0.0;
  for (int pass = 0; pass < 20 && (pass < 3 || total < 0.2); ++pass) {
    const auto start = std::chrono::steady_clock::now();
    for (int r = 0; r < kRows; r += kTile) {
      fast::linear(isa, w, x.data() + static_cast<std::size_t>(r) * in, std::min(kTile, kRows - r),
                   in, y.data() + static_cast<std::size_t>(r) * out, out, fast::Activation::kReLU);
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (pass > 0) best = std::min(best, seconds);
    total += seconds;
  }
  return 2.0 * kRows * in * out / best * 1e-9;
}

}  // namespace

int main() {
  const int shapes[][2] = {{128, 128}, {256, 256}, {256, 512}, {512, 256}};
  std::printf("%-8s %-5s", "isa", "prec");
  for (const auto& s : shapes) std::printf("  %4d->%-4d", s[0], s[1]);
  std::printf("   GFLOP/s, 1 thread, %d rows\n", kRows);
  for (const fast::Isa isa : kIsas) {
    if (!fast::isa_supported(isa)) continue;
    for (const fast::Precision p : kPrecisions) {
      if (!fast::precision_supported(isa, p)) continue;
      std::printf("%-8s %-5s", fast::isa_name(isa).c_str(), fast::precision_name(p).c_str());
      for (const auto& s : shapes) std::printf("  %10.1f", gflops(isa, p, s[0], s[1]));
      std::printf("\n");
    }
  }
  return 0;
}
