#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include "parallel.hpp"

namespace {

using featurebooster::detail::parallel_for;

std::vector<int> counts_of(std::size_t n, int threads) {
  std::vector<std::atomic<int>> hits(n);
  parallel_for(n, threads, [&](std::size_t i) { ++hits[i]; });
  std::vector<int> out;
  out.reserve(n);
  for (auto& h : hits) out.push_back(h.load());
  return out;
}

TEST(ParallelFor, RunsEveryIndexOnceForAnyThreadCount) {
  for (int threads : {1, 2, 3, 8}) {
    for (std::size_t n : {0U, 1U, 2U, 7U, 1000U}) {
      EXPECT_EQ(counts_of(n, threads), std::vector<int>(n, 1)) << n << " on " << threads;
    }
  }
}

TEST(ParallelFor, UsesMoreThanTheCallingThread) {
  std::atomic<int> others{0};
  const auto caller = std::this_thread::get_id();
  // Indices wait a little so that the helper gets some before the caller takes them all.
  parallel_for(64, 2, [&](std::size_t) {
    if (std::this_thread::get_id() != caller) ++others;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  });
  EXPECT_GT(others.load(), 0);
}

TEST(ParallelFor, NestedAndConcurrentCallsFinish) {
  std::atomic<long> total{0};
  std::vector<std::thread> callers;
  callers.reserve(3);
  for (int c = 0; c < 3; ++c) {
    callers.emplace_back([&] {
      parallel_for(20, 2, [&](std::size_t i) {
        parallel_for(50, 2, [&](std::size_t j) { total += static_cast<long>(i * j); });
      });
    });
  }
  for (auto& t : callers) t.join();
  EXPECT_EQ(total.load(), 3L * (19 * 20 / 2) * (49 * 50 / 2));
}

TEST(ParallelFor, RethrowsTheFirstErrorAndStopsHandingOutWork) {
  // Every other index takes a while: a process's first throw can take longer than running
  // thousands of empty indices, so without the wait the helper may finish them all first.
  constexpr int kIndices = 10000;
  std::atomic<int> calls{0};
  EXPECT_THROW(parallel_for(kIndices, 2,
                            [&](std::size_t i) {
                              ++calls;
                              if (i == 3) throw std::runtime_error("index 3");
                              std::this_thread::sleep_for(std::chrono::microseconds(100));
                            }),
               std::runtime_error);
  EXPECT_LT(calls.load(), kIndices / 2);
  // The pool still works afterwards.
  EXPECT_EQ(counts_of(10, 2), std::vector<int>(10, 1));
}

}  // namespace
