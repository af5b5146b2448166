#include "featurebooster/core/matcher.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>

#include "fast/hamming_scan.hpp"
#include "fast/kernels.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

// 256 rows x 8000 columns of float products is 8 MB; a full 8000 x 8000 would be 256 MB.
constexpr Eigen::Index kTileRows = 256;

using fast::kNoRow;
using fast::Nearest;

std::string format_number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void check_options(const MatchOptions& options, const char* function) {
  // NaN would silently reject everything, a negative value too: both are caller mistakes.
  if (options.max_ratio && !(*options.max_ratio >= 0.0)) {
    throw Error(std::string(function) + ": max_ratio must be a number >= 0, got " +
                format_number(*options.max_ratio));
  }
  if (options.max_distance && !(*options.max_distance >= 0.0)) {
    throw Error(std::string(function) + ": max_distance must be a number >= 0, got " +
                format_number(*options.max_distance));
  }
}

// False when there is nothing to match. An empty set is often a 0 x 0 matrix (an image without
// keypoints), so widths are only compared when both sets have rows.
bool check_shapes(Eigen::Index first_rows, Eigen::Index first_cols, Eigen::Index second_rows,
                  Eigen::Index second_cols, const char* function, const char* unit) {
  if (first_rows == 0 || second_rows == 0) return false;
  if (first_cols != second_cols) {
    throw Error(std::string(function) + ": descriptor widths differ: first set has " +
                std::to_string(first_cols) + " " + unit + " per row, second set has " +
                std::to_string(second_cols));
  }
  constexpr auto kMaxRows = static_cast<Eigen::Index>(kNoRow);
  if (first_rows >= kMaxRows || second_rows >= kMaxRows) {
    throw Error(std::string(function) + ": more rows than 32-bit match indices can hold");
  }
  return true;
}

MatchList select_matches(const std::vector<Nearest>& rows, bool has_second,
                         const std::vector<std::uint32_t>& column_nearest,
                         const MatchOptions& options) {
  MatchList matches;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const Nearest& r = rows[i];
    if (r.index == kNoRow) continue;
    if (options.max_distance && !(r.distance <= *options.max_distance)) continue;
    if (options.max_ratio && has_second && !(r.distance < *options.max_ratio * r.second)) continue;
    if (options.cross_check && column_nearest[r.index] != i) continue;
    matches.push_back({static_cast<std::uint32_t>(i), r.index});
  }
  return matches;
}

// ----- float -----

double exact_distance(const RowMatrixXf& a, Eigen::Index i, const RowMatrixXf& b, Eigen::Index j) {
  double sum = 0.0;
  for (Eigen::Index k = 0; k < a.cols(); ++k) {
    const double d = static_cast<double>(a(i, k)) - static_cast<double>(b(j, k));
    sum += d * d;
  }
  return std::sqrt(sum);
}

// Two float candidates, re-measured in double and reordered if float rounding swapped them.
Nearest refine(const RowMatrixXf& query, Eigen::Index row, const RowMatrixXf& others,
               std::uint32_t best, std::uint32_t second) {
  Nearest n;
  n.index = best;
  if (best == kNoRow) return n;
  n.distance = exact_distance(query, row, others, best);
  if (second == kNoRow) return n;
  n.second = exact_distance(query, row, others, second);
  if (n.second < n.distance || (n.second == n.distance && second < best)) {
    std::swap(n.distance, n.second);
    n.index = second;
  }
  return n;
}

struct Top2 {
  float best = std::numeric_limits<float>::infinity();
  float second = std::numeric_limits<float>::infinity();
  std::uint32_t best_index = kNoRow;
  std::uint32_t second_index = kNoRow;

  // Strict comparisons keep the earliest index among equal values.
  void add(float v, std::uint32_t index) {
    if (v < second) {
      if (v < best) {
        second = best;
        second_index = best_index;
        best = v;
        best_index = index;
      } else {
        second = v;
        second_index = index;
      }
    }
  }
};

}  // namespace

MatchList match_float(const RowMatrixXf& first, const RowMatrixXf& second,
                      const MatchOptions& options) {
  check_options(options, "match_float");
  if (!check_shapes(first.rows(), first.cols(), second.rows(), second.cols(), "match_float",
                    "floats")) {
    return {};
  }
  const Eigen::VectorXf first_norms = first.rowwise().squaredNorm();
  const Eigen::VectorXf second_norms = second.rowwise().squaredNorm();
  // Also catches values so large that the squared norms overflow the float products.
  if (!first_norms.allFinite() || !second_norms.allFinite()) {
    throw Error("match_float: descriptors must be finite (NaN, infinite or overflowing values)");
  }

  const Eigen::Index n = first.rows();
  const Eigen::Index m = second.rows();
  std::vector<Top2> row_top(static_cast<std::size_t>(n));
  std::vector<Top2> column_top(options.cross_check ? static_cast<std::size_t>(m) : 0);
  // The products through the engine's SIMD kernels (second set packed once as a "layer");
  // Eigen's own product is compiled for baseline x86-64 only.
  const bool simd = first.cols() > 0;
  const fast::Isa isa = fast::detect_isa();
  const fast::PackedLinear others =
      simd ? fast::pack_linear(second.data(), nullptr, static_cast<int>(m),
                               static_cast<int>(second.cols()), fast::Precision::kFloat32)
           : fast::PackedLinear{};
  RowMatrixXf products(std::min(kTileRows, n), m);
  for (Eigen::Index start = 0; start < n; start += kTileRows) {
    const Eigen::Index rows = std::min(kTileRows, n - start);
    if (simd) {
      fast::linear(isa, others, first.row(start).data(), static_cast<int>(rows),
                   static_cast<int>(first.cols()), products.data(), static_cast<int>(m),
                   fast::Activation::kNone);
    } else {
      products.setZero();
    }
    for (Eigen::Index r = 0; r < rows; ++r) {
      const Eigen::Index i = start + r;
      const float* dots = products.row(r).data();
      const float norm = first_norms[i];
      Top2& top = row_top[static_cast<std::size_t>(i)];
      for (Eigen::Index j = 0; j < m; ++j) {
        const float squared = std::max(norm + second_norms[j] - 2.0F * dots[j], 0.0F);
        top.add(squared, static_cast<std::uint32_t>(j));
        // Tiles run in increasing i, so column ties also keep the smallest i.
        if (options.cross_check) {
          column_top[static_cast<std::size_t>(j)].add(squared, static_cast<std::uint32_t>(i));
        }
      }
    }
  }

  std::vector<Nearest> rows(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const Top2& t = row_top[static_cast<std::size_t>(i)];
    rows[static_cast<std::size_t>(i)] = refine(first, i, second, t.best_index, t.second_index);
  }
  std::vector<std::uint32_t> column_nearest(column_top.size(), kNoRow);
  for (std::size_t j = 0; j < column_top.size(); ++j) {
    const Top2& t = column_top[j];
    column_nearest[j] =
        refine(second, static_cast<Eigen::Index>(j), first, t.best_index, t.second_index).index;
  }
  return select_matches(rows, m >= 2, column_nearest, options);
}

// ----- binary -----

namespace {

// Rows copied into whole 64-bit words; the zero padding adds nothing to XOR popcounts.
std::vector<std::uint64_t> pack_words(const RowMatrixXu8& m, std::size_t words) {
  std::vector<std::uint64_t> packed(static_cast<std::size_t>(m.rows()) * words, 0);
  const auto bytes = static_cast<std::size_t>(m.cols());
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    if (bytes != 0) {
      std::memcpy(&packed[static_cast<std::size_t>(r) * words], m.row(r).data(), bytes);
    }
  }
  return packed;
}

}  // namespace

MatchList match_binary(const RowMatrixXu8& first, const RowMatrixXu8& second,
                       const MatchOptions& options) {
  check_options(options, "match_binary");
  if (!check_shapes(first.rows(), first.cols(), second.rows(), second.cols(), "match_binary",
                    "bytes")) {
    return {};
  }
  const std::size_t words = (static_cast<std::size_t>(first.cols()) + 7) / 8;
  const std::vector<std::uint64_t> a = pack_words(first, words);
  const std::vector<std::uint64_t> b = pack_words(second, words);
  const auto n = static_cast<std::size_t>(first.rows());
  const auto m = static_cast<std::size_t>(second.rows());

  std::vector<Nearest> rows(n);
  std::vector<std::uint32_t> column_distance(options.cross_check ? m : 0,
                                             std::numeric_limits<std::uint32_t>::max());
  std::vector<std::uint32_t> column_nearest(options.cross_check ? m : 0, kNoRow);
  fast::scan_binary({a.data(), n, b.data(), m, words, &rows, &column_distance, &column_nearest});
  return select_matches(rows, m >= 2, column_nearest, options);
}

MatchList match_descriptors(const MatchableDescriptors& first, const MatchableDescriptors& second,
                            const MatchOptions& options) {
  if (first.binary != second.binary) {
    throw Error("match_descriptors: binary descriptors cannot be matched with float ones");
  }
  return first.binary ? match_binary(first.bits, second.bits, options)
                      : match_float(first.floats, second.floats, options);
}

std::vector<double> match_distances(const MatchableDescriptors& first,
                                    const MatchableDescriptors& second, const MatchList& matches) {
  if (first.binary != second.binary) {
    throw Error("match_distances: binary descriptors cannot be compared with float ones");
  }
  const Eigen::Index first_rows = first.binary ? first.bits.rows() : first.floats.rows();
  const Eigen::Index second_rows = first.binary ? second.bits.rows() : second.floats.rows();
  const Eigen::Index first_cols = first.binary ? first.bits.cols() : first.floats.cols();
  const Eigen::Index second_cols = first.binary ? second.bits.cols() : second.floats.cols();
  if (!matches.empty() && first_cols != second_cols) {
    throw Error("match_distances: rows of " + std::to_string(first_cols) + " and " +
                std::to_string(second_cols) + " columns");
  }
  std::vector<double> distances;
  distances.reserve(matches.size());
  for (const auto& [i, j] : matches) {
    if (i >= first_rows || j >= second_rows) {
      throw Error("match_distances: match (" + std::to_string(i) + ", " + std::to_string(j) +
                  ") outside sets of " + std::to_string(first_rows) + " and " +
                  std::to_string(second_rows) + " rows");
    }
    if (!first.binary) {
      distances.push_back(exact_distance(first.floats, i, second.floats, j));
      continue;
    }
    int bits = 0;
    for (Eigen::Index k = 0; k < first.bits.cols(); ++k) {
      bits += __builtin_popcount(static_cast<unsigned>(first.bits(i, k) ^ second.bits(j, k)));
    }
    distances.push_back(bits);
  }
  return distances;
}

}  // namespace featurebooster
