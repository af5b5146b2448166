#pragma once

#include <chrono>
#include <featurebooster/colmap/steps.hpp>
#include <iostream>
#include <string>

// Progress lines on stderr, at most one a second (and the last one), so logs stay short.
inline featurebooster::Progress progress_printer(const std::string& label,
                                                 const std::string& unit) {
  auto last = std::make_shared<std::chrono::steady_clock::time_point>();
  return [label, unit, last](std::size_t done, std::size_t total) {
    const auto now = std::chrono::steady_clock::now();
    if (done != total && now - *last < std::chrono::seconds(1)) return;
    *last = now;
    std::cerr << label << ": " << done << " / " << total << ' ' << unit << '\n';
  };
}
