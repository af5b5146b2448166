#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "featurebooster/core/types.hpp"

namespace featurebooster {

// The project's one descriptor matcher (COLMAP tool, evaluations). For each row i of the first
// set it finds the nearest row j of the second set (ties: smallest j) and the second-nearest
// distance, then applies the enabled tests. Either set having no rows gives an empty list;
// otherwise different widths, non-finite float values, or a NaN or negative option throw
// featurebooster::Error.
struct MatchOptions {
  // Lowe: keep when best < max_ratio * second best. With a single row in the second set there is
  // no second best, so the ratio test cannot reject (only max_distance then filters).
  std::optional<double> max_ratio;
  std::optional<double>
      max_distance;          // keep when best <= max_distance (L2 for float, bits for binary)
  bool cross_check = false;  // keep only mutual nearest neighbours (ties: smallest i)
  // Float sets only. kExact: float32 products (bf16 ones where that is lossless: every value
  // an integer of magnitude <= 256, as SIFT bytes are, on a CPU with AVX512-BF16). kBFloat16:
  // bf16 products on such a CPU for any values, twice the rate; the four nearest candidates
  // per row and two per column are re-measured exactly, so nearly all matches are the exact
  // ones (benchmarks/match_throughput.py measures how many). kInt8: on a CPU with AVX512-VNNI,
  // both sets rounded to int8 with one scale (127 / their largest magnitude) and multiplied as
  // bytes, four times the float32 rate, candidates re-measured as for kBFloat16; elsewhere as
  // kExact.
  enum class Product { kExact, kBFloat16, kInt8 };
  Product product = Product::kExact;
};

// The products' names on the command line and in Python: "exact", "bf16", "int8" (Error for
// any other).
MatchOptions::Product parse_float_product(const std::string& name);
const char* float_product_name(MatchOptions::Product product);

// (index into the first set, index into the second set), ordered by the first index.
using MatchList = std::vector<std::array<std::uint32_t, 2>>;

// Float descriptors (rows), Euclidean distance. Candidates come from blocked dense products
// (||a||^2 + ||b||^2 - 2 a.b) over tiles of both sets, so memory stays bounded, scanned in SIMD
// for the nearest per row and column; the candidates are then re-measured exactly in double,
// so thresholds see true distances.
MatchList match_float(const RowMatrixXf& first, const RowMatrixXf& second,
                      const MatchOptions& options);
// The same for scaled rows: row i of the first set is first_scale[i] * first.row(i) (scales
// finite and >= 0, one per row, else Error). COLMAP's SIFT bytes with 1 / their norm as scales
// are the L2-normalised SIFT vectors, and their integer products are exact at the bf16 rate.
MatchList match_float(const RowMatrixXf& first, const Eigen::VectorXf& first_scale,
                      const RowMatrixXf& second, const Eigen::VectorXf& second_scale,
                      const MatchOptions& options);

// Binary descriptors packed in bytes (e.g. 32 bytes = 256 bits), Hamming distance; any byte width
// works (the tail of a row that is not a whole number of 64-bit words is zero-padded).
MatchList match_binary(const RowMatrixXu8& first, const RowMatrixXu8& second,
                       const MatchOptions& options);

// The descriptors of one image in a form the matcher takes: float rows or packed bits.
struct MatchableDescriptors {
  bool binary = false;
  RowMatrixXf floats;
  Eigen::VectorXf row_scale;  // empty, or floats.row(i) * row_scale[i] is descriptor i
  RowMatrixXu8 bits;
};
// match_binary() of the bits or match_float() of the floats; both sets must be of one kind.
MatchList match_descriptors(const MatchableDescriptors& first, const MatchableDescriptors& second,
                            const MatchOptions& options);

// The distance of each match as the matcher measures it (L2 in double for float rows, bits for
// binary ones). Throws Error for an index outside either set.
std::vector<double> match_distances(const MatchableDescriptors& first,
                                    const MatchableDescriptors& second, const MatchList& matches);

}  // namespace featurebooster
