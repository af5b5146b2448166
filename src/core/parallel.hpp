#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <thread>

#include "featurebooster/core/error.hpp"

namespace featurebooster::detail {

// 0 means one thread per core; more threads than cores only slow a run down (and a typo such
// as 100000 would start thousands), so requests are capped at the core count.
inline int resolve_threads(int requested) {
  const unsigned hw = std::thread::hardware_concurrency();
  const int cores = hw > 0 ? static_cast<int>(hw) : 1;
  if (requested < 0) throw Error("thread count " + std::to_string(requested) + " is negative");
  return requested > 0 && requested < cores ? requested : cores;
}

// Runs f(0) ... f(n - 1) on up to `threads` threads: the caller and helpers from one
// process-wide pool that lives as long as the process (a boost runs several short phases, and
// starting threads for each cost more than the phase's work on small images). The first
// exception is rethrown after every started call has returned. Nested calls are safe: a
// caller never waits for a helper that has not started, it does the work itself.
void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t)>& f);

}  // namespace featurebooster::detail
