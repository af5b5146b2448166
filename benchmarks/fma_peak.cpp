// fma_peak: the float32 multiply-add rate this CPU sustains, and what it means for a boost.
// A float32 boost is dominated by its products; dividing their multiply-adds by the measured
// peak gives the time no float32 engine can beat on this machine (see benchmarks/README.md).
#include <immintrin.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <featurebooster/core/config.hpp>
#include <thread>
#include <vector>

#include "network.hpp"

namespace fb = featurebooster;

namespace {

constexpr long kIterations = 100'000'000;

// 12 independent chains (two FMA pipes x 4-cycle latency, with room to spare) in named
// registers: an array would be kept in memory, and with a and b they fit AVX2's 16 registers.
// A lane of their sum is returned so that they cannot be dropped.
#define FB_FMA12(set1, fmadd, add, store, type)                                             \
  /* distinct starts: equal chains would be merged into one */                              \
  type c0 = set1(0.10F), c1 = set1(0.11F), c2 = set1(0.12F), c3 = set1(0.13F);              \
  type c4 = set1(0.14F), c5 = set1(0.15F), c6 = set1(0.16F), c7 = set1(0.17F);              \
  type c8 = set1(0.18F), c9 = set1(0.19F), c10 = set1(0.20F), c11 = set1(0.21F);            \
  const type a = set1(0.999999F), b = set1(1e-7F);                                          \
  for (long k = 0; k < kIterations; ++k) {                                                  \
    c0 = fmadd(c0, a, b), c1 = fmadd(c1, a, b), c2 = fmadd(c2, a, b), c3 = fmadd(c3, a, b); \
    c4 = fmadd(c4, a, b), c5 = fmadd(c5, a, b), c6 = fmadd(c6, a, b), c7 = fmadd(c7, a, b); \
    c8 = fmadd(c8, a, b), c9 = fmadd(c9, a, b), c10 = fmadd(c10, a, b);                     \
    c11 = fmadd(c11, a, b);                                                                 \
  }                                                                                         \
  alignas(64) float lanes[sizeof(type) / sizeof(float)];                                    \
  store(lanes, add(add(add(add(c0, c1), add(c2, c3)), add(add(c4, c5), add(c6, c7))),       \
                   add(add(c8, c9), add(c10, c11))));                                       \
  return lanes[0]

__attribute__((target("avx512f"))) float chains_avx512() {
  FB_FMA12(_mm512_set1_ps, _mm512_fmadd_ps, _mm512_add_ps, _mm512_store_ps, __m512);
}
__attribute__((target("avx2,fma"))) float chains_avx2() {
  FB_FMA12(_mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps, _mm256_store_ps, __m256);
}

// Multiply-adds per second of `threads` threads running the chains at once.
template <typename F>
double rate(int threads, int lanes, F chains) {
  std::atomic<int> sink{0};
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(threads));
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] { sink += chains() > 0.0F ? 1 : 0; });
  }
  for (auto& t : pool) t.join();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return sink.load() >= 0 ? 12.0 * lanes * kIterations * threads / seconds : 0.0;
}

// Multiply-adds of one keypoint: every weight matrix is used once per keypoint.
long multiply_adds_per_keypoint(const fb::ModelConfig& c) {
  long total = 0;
  for (const auto& [name, shape] : fb::Network::parameter_shapes(c)) {
    if (shape.size() == 2) total += shape[0] * shape[1];
  }
  return total;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fma_peak: this CPU's float32 multiply-add peak, and the float32 boost floor"};
  int threads = 2;
  int keypoints = 2000;
  app.add_option("--num_threads", threads, "Threads at once")->capture_default_str();
  app.add_option("--num_keypoints", keypoints, "Keypoints of the boost")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  __builtin_cpu_init();
  double peak = 0.0;
  if (__builtin_cpu_supports("avx512f")) {
    peak = rate(threads, 16, chains_avx512);
    std::printf("avx512: %.1f G multiply-adds/s on %d thread(s)\n", peak / 1e9, threads);
  }
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    const double avx2 = rate(threads, 8, chains_avx2);
    std::printf("avx2:   %.1f G multiply-adds/s on %d thread(s)\n", avx2 / 1e9, threads);
    if (peak == 0.0) peak = avx2;
  }
  if (peak == 0.0) {
    std::printf("neither AVX-512 nor AVX2+FMA: no SIMD peak to measure\n");
    return 0;
  }
  for (const char* model : {"ORB+Boost-B", "SIFT+Boost-F", "SIFT+Boost-B"}) {
    const long macs = multiply_adds_per_keypoint(fb::registry_model(model));
    std::printf("%-13s %ld multiply-adds per keypoint: at least %.2f ms for %d keypoints\n", model,
                macs, 1e3 * static_cast<double>(macs) * keypoints / peak, keypoints);
  }
  return 0;
}
