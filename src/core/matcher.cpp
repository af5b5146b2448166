#include "featurebooster/core/matcher.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <utility>

#include "fast/distance_scan.hpp"
#include "fast/hamming_scan.hpp"
#include "fast/kernels.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster {
namespace {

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

// A float set: rows, each times its scale when there are scales.
struct FloatRows {
  const RowMatrixXf& values;
  const Eigen::VectorXf* scale = nullptr;

  double scale_of(Eigen::Index i) const {
    return scale == nullptr ? 1.0 : static_cast<double>((*scale)[i]);
  }
};

double exact_distance(const FloatRows& a, Eigen::Index i, const FloatRows& b, Eigen::Index j) {
  const double sa = a.scale_of(i);
  const double sb = b.scale_of(j);
  const float* x = a.values.row(i).data();
  const float* y = b.values.row(j).data();
  const auto width = static_cast<std::size_t>(a.values.cols());
  // Four partial sums in a fixed order: the compiler vectorises them (one sum would be a
  // dependency chain), and every call still rounds the same way.
  std::array<double, 4> sum{};
  std::size_t k = 0;
  for (; k + 4 <= width; k += 4) {
    for (std::size_t l = 0; l < 4; ++l) {
      const double d = sa * static_cast<double>(x[k + l]) - sb * static_cast<double>(y[k + l]);
      sum[l] += d * d;
    }
  }
  for (; k < width; ++k) {
    const double d = sa * static_cast<double>(x[k]) - sb * static_cast<double>(y[k]);
    sum[0] += d * d;
  }
  return std::sqrt((sum[0] + sum[1]) + (sum[2] + sum[3]));
}

void check_scale(const RowMatrixXf& rows, const Eigen::VectorXf& scale, const char* which) {
  if (scale.size() != rows.rows()) {
    throw Error(std::string("match_float: ") + std::to_string(scale.size()) + " scales for " +
                std::to_string(rows.rows()) + " rows of the " + which + " set");
  }
  if (!scale.allFinite() || (scale.array() < 0.0F).any()) {
    throw Error(std::string("match_float: the ") + which + " set's scales must be finite and >= 0");
  }
}

// Tiles of 64 rows of the first set by 512 columns of the second: the products (128 KB) and
// the columns' packed chunk stay in L2 while they are scanned.
constexpr int kTileRows = 64;
constexpr int kChunkCols = 512;

// bf16 holds every integer of magnitude <= 256 exactly, and float32 sums of their products
// stay exact below 2^24, so such sets get the exact float32 products at the bf16 rate; sets of
// bytes (integers in [0, 255], as SIFT) at the int8 rate where AVX512-VNNI has them.
fast::IntegerKind integer_kind(const RowMatrixXf& m) {
  return fast::integer_kind(m.data(), static_cast<std::size_t>(m.size()));
}

// The product kernel for one match: exact bytes, or the fast engine's float32 / bf16 linear.
struct Products {
  fast::Isa isa = fast::Isa::kGeneric;
  bool bytes = false;
  std::vector<fast::PackedLinear> chunks;  // the second set, kChunkCols rows each

  void run(std::size_t chunk, const float* x, int rows, int width, float* y) const {
    if (bytes) {
      fast::linear_bytes(isa, chunks[chunk], x, rows, width, y, kChunkCols);
    } else {
      fast::linear(isa, chunks[chunk], x, rows, width, y, kChunkCols, fast::Activation::kNone);
    }
  }
};

// The two nearest of candidates (kNoRow ends the list), re-measured in double; ties: smaller
// index, as the scan's own order.
Nearest nearest_of(const FloatRows& query, Eigen::Index row, const FloatRows& others,
                   const std::uint32_t* candidates, int count) {
  std::array<std::pair<double, std::uint32_t>, 4> measured{};
  int found = 0;
  for (int c = 0; c < count && candidates[c] != kNoRow; ++c) {
    measured[found++] = {exact_distance(query, row, others, candidates[c]), candidates[c]};
  }
  std::sort(measured.begin(), measured.begin() + found);
  Nearest n;
  if (found == 0) return n;
  n.index = measured[0].second;
  n.distance = measured[0].first;
  if (found > 1) n.second = measured[1].first;
  return n;
}

int round_up_16(Eigen::Index v) { return static_cast<int>((v + 15) / 16 * 16); }

Eigen::VectorXf squared_norms(const FloatRows& rows) {
  Eigen::VectorXf norms = rows.values.rowwise().squaredNorm();
  if (rows.scale != nullptr) norms.array() *= rows.scale->array().square();
  return norms;
}

// Both sets as bytes q + 128 with q = round(s v) in [-127, 127], one scale s for both sets and
// every row, so that (q_a + 128) / s - (q_b + 128) / s = (q_a - q_b) / s: the distances of
// the quantised rows, whose products linear_bytes() gives exactly at the int8 rate.
struct ShiftedBytes {
  RowMatrixXf first;
  RowMatrixXf second;
  Eigen::VectorXf first_scale;
  Eigen::VectorXf second_scale;
};

std::optional<ShiftedBytes> shifted_bytes(const FloatRows& a, const FloatRows& b) {
  const auto largest = [](const FloatRows& r) {
    float m = 0.0F;
    for (Eigen::Index i = 0; i < r.values.rows(); ++i) {
      m = std::max(m, r.values.row(i).cwiseAbs().maxCoeff() * static_cast<float>(r.scale_of(i)));
    }
    return m;
  };
  if (a.values.cols() == 0 || a.values.cols() > 256) return std::nullopt;
  const float max_abs = std::max(largest(a), largest(b));
  if (!(max_abs > 0.0F)) return std::nullopt;  // all zeros: the exact path is as fast
  const float scale = 127.0F / max_abs;
  const auto shift = [scale](const FloatRows& r) {
    // Adding and taking away 1.5 * 2^23 rounds to an integer without a libm call per value.
    constexpr float kRound = 12582912.0F;
    RowMatrixXf out(r.values.rows(), r.values.cols());
    for (Eigen::Index i = 0; i < r.values.rows(); ++i) {
      const float row_scale = scale * static_cast<float>(r.scale_of(i));
      for (Eigen::Index k = 0; k < r.values.cols(); ++k) {
        const float v = std::clamp(r.values(i, k) * row_scale, -127.0F, 127.0F);
        out(i, k) = ((v + kRound) - kRound) + 128.0F;
      }
    }
    return out;
  };
  ShiftedBytes q{shift(a), shift(b), Eigen::VectorXf::Constant(a.values.rows(), 1.0F / scale),
                 Eigen::VectorXf::Constant(b.values.rows(), 1.0F / scale)};
  return q;
}

// A set to scan with what the scan needs of it, found once per set.
struct ScanSet {
  const FloatRows& rows;
  Eigen::VectorXf norms;
  fast::IntegerKind kind;
};
ScanSet scan_set(const FloatRows& rows) {
  return {rows, squared_norms(rows), integer_kind(rows.values)};
}

// Candidates from the products of `scan_a` and `scan_b`, re-measured on `a` and `b` (the same
// sets, or what they were quantised from when `quantised`).
MatchList scan_and_measure(const ScanSet& set_a, const ScanSet& set_b, const FloatRows& a,
                           const FloatRows& b, bool quantised, const MatchOptions& options) {
  const FloatRows& scan_a = set_a.rows;
  const FloatRows& scan_b = set_b.rows;
  const RowMatrixXf& first = scan_a.values;
  const RowMatrixXf& second = scan_b.values;
  const Eigen::VectorXf& first_norms = set_a.norms;
  const Eigen::VectorXf& second_norms = set_b.norms;

  const auto n = static_cast<int>(first.rows());
  const auto m = static_cast<int>(second.rows());
  const int width = static_cast<int>(first.cols());
  const fast::Isa isa = fast::detect_isa();
  const bool bf16 =
      isa == fast::Isa::kAvx512 && fast::precision_supported(isa, fast::Precision::kBFloat16);
  const fast::IntegerKind& first_kind = set_a.kind;
  const fast::IntegerKind& second_kind = set_b.kind;
  const bool lossless = bf16 && first_kind.exact_in_bf16 && second_kind.exact_in_bf16;
  const bool bf16_products =
      bf16 && !lossless && options.product == MatchOptions::Product::kBFloat16;
  const bool approximate = bf16_products || quantised;
  const fast::Precision precision =
      lossless || bf16_products ? fast::Precision::kBFloat16 : fast::Precision::kFloat32;

  // The second set packed once per chunk as a "layer" for the engine's SIMD product kernels.
  Products products_of;
  products_of.isa = isa;
  products_of.bytes =
      fast::bytes_supported(isa) && width <= 256 && first_kind.bytes && second_kind.bytes;
  if (width > 0) {
    for (int c0 = 0; c0 < m; c0 += kChunkCols) {
      const int rows = std::min(kChunkCols, m - c0);
      products_of.chunks.push_back(
          products_of.bytes
              ? fast::pack_bytes(second.row(c0).data(), rows, width)
              : fast::pack_linear(second.row(c0).data(), nullptr, rows, width, precision));
    }
  }
  const int padded = round_up_16(m);
  std::vector<float> column_norms(static_cast<std::size_t>(padded),
                                  std::numeric_limits<float>::infinity());
  std::copy(second_norms.data(), second_norms.data() + m, column_norms.begin());
  std::vector<float> column_scales;
  if (scan_b.scale != nullptr) {
    column_scales.assign(static_cast<std::size_t>(padded), 0.0F);
    std::copy(scan_b.scale->data(), scan_b.scale->data() + m, column_scales.begin());
  }
  std::vector<fast::LaneTop2> row_top(static_cast<std::size_t>(n), fast::make_lane_top2());
  const std::size_t column_count = options.cross_check ? static_cast<std::size_t>(padded) : 0;
  std::vector<float> column_best(column_count, std::numeric_limits<float>::infinity());
  std::vector<float> column_second(column_count, std::numeric_limits<float>::infinity());
  std::vector<std::uint32_t> column_best_index(column_count, kNoRow);
  std::vector<std::uint32_t> column_second_index(column_count, kNoRow);
  // Zeros where a product is never written (width 0, the padding past m).
  std::vector<float> products(static_cast<std::size_t>(kTileRows) * kChunkCols, 0.0F);

  for (int r0 = 0; r0 < n; r0 += kTileRows) {
    const int rows = std::min(kTileRows, n - r0);
    for (int c0 = 0; c0 < m; c0 += kChunkCols) {
      if (width > 0) {
        products_of.run(static_cast<std::size_t>(c0 / kChunkCols), first.row(r0).data(), rows,
                        width, products.data());
      }
      fast::DistanceTile tile;
      tile.products = products.data();
      tile.stride = kChunkCols;
      tile.rows = rows;
      tile.cols = round_up_16(std::min(kChunkCols, m - c0));
      tile.row_norms = first_norms.data() + r0;
      tile.col_norms = column_norms.data() + c0;
      if (scan_a.scale != nullptr) {
        tile.row_scales = scan_a.scale->data() + r0;
        tile.col_scales = column_scales.data() + c0;
      }
      tile.first_row = static_cast<std::uint32_t>(r0);
      tile.first_col = static_cast<std::uint32_t>(c0);
      tile.row_top = row_top.data() + r0;
      if (options.cross_check) {
        tile.columns = {column_best.data() + c0, column_second.data() + c0,
                        column_best_index.data() + c0, column_second_index.data() + c0};
      }
      fast::scan_distances(isa, tile);
    }
  }

  // bf16 or int8 rounding may reorder close candidates: more of them are re-measured.
  const int row_candidates = approximate ? 4 : 2;
  std::vector<Nearest> nearest(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    std::array<std::uint32_t, 4> candidates{};
    fast::lane_candidates(row_top[static_cast<std::size_t>(i)], row_candidates, candidates.data());
    nearest[static_cast<std::size_t>(i)] = nearest_of(a, i, b, candidates.data(), row_candidates);
  }
  std::vector<std::uint32_t> column_nearest(options.cross_check ? static_cast<std::size_t>(m) : 0,
                                            kNoRow);
  for (std::size_t j = 0; j < column_nearest.size(); ++j) {
    const std::array<std::uint32_t, 2> candidates = {column_best_index[j], column_second_index[j]};
    column_nearest[j] = nearest_of(b, static_cast<Eigen::Index>(j), a, candidates.data(), 2).index;
  }
  return select_matches(nearest, m >= 2, column_nearest, options);
}

MatchList match_float_rows(const FloatRows& a, const FloatRows& b, const MatchOptions& options) {
  const ScanSet set_a = scan_set(a);
  const ScanSet set_b = scan_set(b);
  // Also catches values so large that the squared norms overflow the float products.
  if (!set_a.norms.allFinite() || !set_b.norms.allFinite()) {
    throw Error("match_float: descriptors must be finite (NaN, infinite or overflowing values)");
  }
  const fast::Isa isa = fast::detect_isa();
  // Sets of bytes already get exact byte products.
  if (options.product == MatchOptions::Product::kInt8 && fast::bytes_supported(isa) &&
      !(set_a.kind.bytes && set_b.kind.bytes)) {
    if (const std::optional<ShiftedBytes> q = shifted_bytes(a, b)) {
      const FloatRows first{q->first, &q->first_scale};
      const FloatRows second{q->second, &q->second_scale};
      return scan_and_measure(scan_set(first), scan_set(second), a, b, true, options);
    }
  }
  return scan_and_measure(set_a, set_b, a, b, false, options);
}

// The names of --float_product and Python's float_product.
constexpr std::array<std::pair<MatchOptions::Product, const char*>, 3> kProductNames = {{
    {MatchOptions::Product::kExact, "exact"},
    {MatchOptions::Product::kBFloat16, "bf16"},
    {MatchOptions::Product::kInt8, "int8"},
}};

}  // namespace

MatchOptions::Product parse_float_product(const std::string& name) {
  for (const auto& [product, product_name] : kProductNames) {
    if (name == product_name) return product;
  }
  throw Error("float product '" + name + "': exact, bf16 or int8");
}

const char* float_product_name(MatchOptions::Product product) {
  for (const auto& [p, name] : kProductNames) {
    if (p == product) return name;
  }
  return "exact";
}

MatchList match_float(const RowMatrixXf& first, const RowMatrixXf& second,
                      const MatchOptions& options) {
  check_options(options, "match_float");
  if (!check_shapes(first.rows(), first.cols(), second.rows(), second.cols(), "match_float",
                    "floats")) {
    return {};
  }
  return match_float_rows({first}, {second}, options);
}

MatchList match_float(const RowMatrixXf& first, const Eigen::VectorXf& first_scale,
                      const RowMatrixXf& second, const Eigen::VectorXf& second_scale,
                      const MatchOptions& options) {
  check_options(options, "match_float");
  check_scale(first, first_scale, "first");
  check_scale(second, second_scale, "second");
  if (!check_shapes(first.rows(), first.cols(), second.rows(), second.cols(), "match_float",
                    "floats")) {
    return {};
  }
  return match_float_rows({first, &first_scale}, {second, &second_scale}, options);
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

namespace {

// A set's row scales, ones where it has none.
Eigen::VectorXf scales_of(const MatchableDescriptors& d) {
  return d.row_scale.size() == 0 ? Eigen::VectorXf::Ones(d.floats.rows()) : d.row_scale;
}

}  // namespace

MatchList match_descriptors(const MatchableDescriptors& first, const MatchableDescriptors& second,
                            const MatchOptions& options) {
  if (first.binary != second.binary) {
    throw Error("match_descriptors: binary descriptors cannot be matched with float ones");
  }
  if (first.binary) return match_binary(first.bits, second.bits, options);
  if (first.row_scale.size() == 0 && second.row_scale.size() == 0) {
    return match_float(first.floats, second.floats, options);
  }
  return match_float(first.floats, scales_of(first), second.floats, scales_of(second), options);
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
  const Eigen::VectorXf first_scale = first.binary ? Eigen::VectorXf() : scales_of(first);
  const Eigen::VectorXf second_scale = first.binary ? Eigen::VectorXf() : scales_of(second);
  const FloatRows first_rows_of{first.floats, &first_scale};
  const FloatRows second_rows_of{second.floats, &second_scale};
  std::vector<double> distances;
  distances.reserve(matches.size());
  for (const auto& [i, j] : matches) {
    if (i >= first_rows || j >= second_rows) {
      throw Error("match_distances: match (" + std::to_string(i) + ", " + std::to_string(j) +
                  ") outside sets of " + std::to_string(first_rows) + " and " +
                  std::to_string(second_rows) + " rows");
    }
    if (!first.binary) {
      distances.push_back(exact_distance(first_rows_of, i, second_rows_of, j));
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
