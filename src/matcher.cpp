#include "featurebooster/matcher.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>

#include "fast/kernels.hpp"
#include "featurebooster/error.hpp"

#if defined(__x86_64__) || defined(__i386__)
// Baseline x86-64 has no POPCNT instruction and the build uses no -march flags, so the binary
// kernel is also compiled for POPCNT (and AVX-512 VPOPCNTDQ) and picked at run time.
#define FB_MATCHER_POPCNT_DISPATCH 1
#include <immintrin.h>
#endif

namespace featurebooster {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
// 256 rows x 8000 columns of float products is 8 MB; a full 8000 x 8000 would be 256 MB.
constexpr Eigen::Index kTileRows = 256;

// The nearest row of the other set and the two smallest distances to it.
struct Nearest {
  std::uint32_t index = kNone;
  double distance = 0.0;
  double second = 0.0;  // meaningless when the other set has a single row
};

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
  constexpr auto kMaxRows = static_cast<Eigen::Index>(kNone);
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
    if (r.index == kNone) continue;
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
  if (best == kNone) return n;
  n.distance = exact_distance(query, row, others, best);
  if (second == kNone) return n;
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
  std::uint32_t best_index = kNone;
  std::uint32_t second_index = kNone;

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
  std::vector<std::uint32_t> column_nearest(column_top.size(), kNone);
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

struct BinaryScan {
  const std::uint64_t* first;
  std::size_t first_rows;
  const std::uint64_t* second;
  std::size_t second_rows;
  std::size_t words;
  std::vector<Nearest>* rows;
  // Empty unless cross-checking: per second-set row, the smallest distance and its first row.
  std::vector<std::uint32_t>* column_distance;
  std::vector<std::uint32_t>* column_nearest;
};

#if defined(__GNUC__)
#define FB_MATCHER_INLINE inline __attribute__((always_inline))
#else
#define FB_MATCHER_INLINE inline
#endif

// Always inlined so that __builtin_popcountll expands with the caller's target (POPCNT or not).
template <std::size_t kWords>
FB_MATCHER_INLINE void scan_binary_words(const BinaryScan& s) {
  const std::size_t words = kWords != 0 ? kWords : s.words;
  const bool cross = !s.column_nearest->empty();
  std::uint32_t* column_distance = s.column_distance->data();
  std::uint32_t* column_nearest = s.column_nearest->data();
  for (std::size_t i = 0; i < s.first_rows; ++i) {
    const std::uint64_t* a = s.first + i * words;
    std::uint32_t best = std::numeric_limits<std::uint32_t>::max();
    std::uint32_t second = best;
    std::uint32_t best_index = kNone;
    for (std::size_t j = 0; j < s.second_rows; ++j) {
      const std::uint64_t* b = s.second + j * words;
      std::uint32_t d = 0;
      for (std::size_t k = 0; k < words; ++k) {
        d += static_cast<std::uint32_t>(__builtin_popcountll(a[k] ^ b[k]));
      }
      // Strict comparisons keep the smallest index among ties, for rows and columns alike.
      if (d < second) {
        if (d < best) {
          second = best;
          best = d;
          best_index = static_cast<std::uint32_t>(j);
        } else {
          second = d;
        }
      }
      if (cross && d < column_distance[j]) {
        column_distance[j] = d;
        column_nearest[j] = static_cast<std::uint32_t>(i);
      }
    }
    (*s.rows)[i] = {best_index, static_cast<double>(best), static_cast<double>(second)};
  }
}

// Fixed word counts for the common widths (32 and 64 bytes) let the compiler unroll.
FB_MATCHER_INLINE void scan_binary_any(const BinaryScan& s) {
  switch (s.words) {
    case 4:
      scan_binary_words<4>(s);
      break;
    case 8:
      scan_binary_words<8>(s);
      break;
    default:
      scan_binary_words<0>(s);
      break;
  }
}

void scan_binary_baseline(const BinaryScan& s) { scan_binary_any(s); }

#ifdef FB_MATCHER_POPCNT_DISPATCH
__attribute__((target("popcnt"))) void scan_binary_popcnt(const BinaryScan& s) {
  scan_binary_any(s);
}

// The second set transposed in blocks of 16 rows: 32-bit word k of the block's rows fills one
// 64-byte vector, so a broadcast query word gives 16 distances at once without horizontal sums.
// Rows past the end are zeros and are masked out of every result.
constexpr std::size_t kLanes = 16;
struct alignas(64) LaneBlock {
  std::array<std::uint32_t, kLanes> lane{};
};

// Each 64-bit word splits into its low and high halves, in the same order for the query rows.
std::vector<LaneBlock> transpose_blocks(const std::uint64_t* rows, std::size_t count,
                                        std::size_t words) {
  const std::size_t half_words = 2 * words;
  std::vector<LaneBlock> blocks((count + kLanes - 1) / kLanes * half_words);
  for (std::size_t r = 0; r < count; ++r) {
    LaneBlock* block = &blocks[r / kLanes * half_words];
    for (std::size_t k = 0; k < words; ++k) {
      const std::uint64_t w = rows[r * words + k];
      block[2 * k].lane[r % kLanes] = static_cast<std::uint32_t>(w);
      block[2 * k + 1].lane[r % kLanes] = static_cast<std::uint32_t>(w >> 32);
    }
  }
  return blocks;
}

// Same results as scan_binary_words. Each lane keeps the top two of the columns j = lane mod 16
// (strict comparisons: earliest j among ties); the lanes are merged once per query row.
template <std::size_t kWords>
__attribute__((target("avx512f,avx512bw,avx512vl,avx512vpopcntdq"))) void scan_binary_vpopcnt(
    const BinaryScan& s) {
  constexpr std::size_t kHalfWords = 2 * kWords;
  const std::vector<LaneBlock> blocks = transpose_blocks(s.second, s.second_rows, kWords);
  const std::size_t block_count = blocks.size() / kHalfWords;
  const std::size_t tail = s.second_rows % kLanes;
  const auto last_valid = static_cast<__mmask16>(tail == 0 ? 0xFFFFU : (1U << tail) - 1);
  const bool cross = !s.column_nearest->empty();
  std::uint32_t* column_distance = s.column_distance->data();
  std::uint32_t* column_nearest = s.column_nearest->data();
  const __m512i none = _mm512_set1_epi32(-1);
  const __m512i step = _mm512_set1_epi32(static_cast<int>(kLanes));
  const __m512i first_index =
      _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (std::size_t i = 0; i < s.first_rows; ++i) {
    const std::uint64_t* a = s.first + i * kWords;
    __m512i query[kHalfWords];
    for (std::size_t k = 0; k < kWords; ++k) {
      query[2 * k] = _mm512_set1_epi32(static_cast<int>(static_cast<std::uint32_t>(a[k])));
      query[2 * k + 1] =
          _mm512_set1_epi32(static_cast<int>(static_cast<std::uint32_t>(a[k] >> 32)));
    }
    const __m512i row = _mm512_set1_epi32(static_cast<int>(i));
    __m512i best = none;
    __m512i second = none;
    __m512i best_index = none;
    __m512i index = first_index;
    for (std::size_t b = 0; b < block_count; ++b) {
      const LaneBlock* block = &blocks[b * kHalfWords];
      __m512i d = _mm512_setzero_si512();
      for (std::size_t k = 0; k < kHalfWords; ++k) {
        const __m512i x = _mm512_xor_si512(query[k], _mm512_load_si512(block[k].lane.data()));
        d = _mm512_add_epi32(d, _mm512_popcnt_epi32(x));
      }
      // Padding lanes get the largest distance, which no strict comparison below accepts.
      const __mmask16 valid = b + 1 == block_count ? last_valid : static_cast<__mmask16>(0xFFFF);
      d = _mm512_mask_mov_epi32(none, valid, d);
      const __mmask16 below_second = _mm512_cmplt_epu32_mask(d, second);
      const __mmask16 below_best = _mm512_cmplt_epu32_mask(d, best);
      second = _mm512_mask_mov_epi32(second, below_second, d);
      second = _mm512_mask_mov_epi32(second, below_best, best);
      best = _mm512_mask_mov_epi32(best, below_best, d);
      best_index = _mm512_mask_mov_epi32(best_index, below_best, index);
      index = _mm512_add_epi32(index, step);
      if (cross) {
        // Rows run in increasing i, so column ties keep the smallest i.
        const std::size_t j = b * kLanes;
        const __m512i current = _mm512_maskz_loadu_epi32(valid, column_distance + j);
        const __mmask16 closer = _mm512_cmplt_epu32_mask(d, current);
        _mm512_mask_storeu_epi32(column_distance + j, closer, d);
        _mm512_mask_storeu_epi32(column_nearest + j, closer, row);
      }
    }
    alignas(64) std::array<std::uint32_t, kLanes> lane_best;
    alignas(64) std::array<std::uint32_t, kLanes> lane_second;
    alignas(64) std::array<std::uint32_t, kLanes> lane_index;
    _mm512_store_si512(lane_best.data(), best);
    _mm512_store_si512(lane_second.data(), second);
    _mm512_store_si512(lane_index.data(), best_index);
    // The winner has the smallest best, then the smallest index; the runner-up distance is the
    // winner's second or another lane's best. (A scalar merge: GCC 12's vector reductions trip
    // -Wuninitialized inside its own headers.)
    std::size_t w = 0;
    for (std::size_t l = 1; l < kLanes; ++l) {
      if (lane_best[l] < lane_best[w] ||
          (lane_best[l] == lane_best[w] && lane_index[l] < lane_index[w])) {
        w = l;
      }
    }
    std::uint32_t runner_up = lane_second[w];
    for (std::size_t l = 0; l < kLanes; ++l) {
      if (l != w) runner_up = std::min(runner_up, lane_best[l]);
    }
    const std::uint32_t nearest = lane_index[w];
    const std::uint32_t distance = lane_best[w];
    (*s.rows)[i] = {nearest, static_cast<double>(distance), static_cast<double>(runner_up)};
  }
}

// Asked once per match_binary call, since FEATUREBOOSTER_ISA may change between calls.
bool use_vpopcnt(std::size_t words) {
  if (words != 4 && words != 8) return false;
  return fast::detect_isa() == fast::Isa::kAvx512 && __builtin_cpu_supports("avx512vpopcntdq") != 0;
}
#endif

void scan_binary(const BinaryScan& s) {
#ifdef FB_MATCHER_POPCNT_DISPATCH
  if (use_vpopcnt(s.words)) {
    if (s.words == 4) {
      scan_binary_vpopcnt<4>(s);
    } else {
      scan_binary_vpopcnt<8>(s);
    }
    return;
  }
  static const bool has_popcnt = __builtin_cpu_supports("popcnt") != 0;
  if (has_popcnt) {
    scan_binary_popcnt(s);
    return;
  }
#endif
  scan_binary_baseline(s);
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
  std::vector<std::uint32_t> column_nearest(options.cross_check ? m : 0, kNone);
  scan_binary({a.data(), n, b.data(), m, words, &rows, &column_distance, &column_nearest});
  return select_matches(rows, m >= 2, column_nearest, options);
}

}  // namespace featurebooster
