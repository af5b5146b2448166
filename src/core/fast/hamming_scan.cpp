#include "fast/hamming_scan.hpp"

#include <algorithm>
#include <array>

#include "fast/kernels.hpp"

#if defined(__x86_64__) || defined(__i386__)
// Baseline x86-64 has no POPCNT instruction and the build uses no -march flags, so the scan is
// also compiled for POPCNT (and AVX-512 VPOPCNTDQ) per function and picked at run time.
#define FB_MATCHER_POPCNT_DISPATCH 1
#include <immintrin.h>
#endif

namespace featurebooster::fast {
namespace {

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
    std::uint32_t best_index = kNoRow;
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

// Same results as scan_binary_words. A distance and its block number (or row) share one 32-bit
// key, distance high, so that min and max alone keep the top two: the smaller key is the
// smaller distance, then the earlier column (or row), as the strict comparisons above. Each
// lane keeps the top two of the columns j = lane mod 16; the lanes are merged once per row.
constexpr std::size_t kKeyShift = 16;
constexpr std::size_t kKeyRange = std::size_t{1} << kKeyShift;  // blocks, or rows per range
constexpr std::uint32_t kNoKey = std::numeric_limits<std::uint32_t>::max();
// GCC 12's unmasked forms start from _mm512_undefined_*(), which trips -Wmaybe-uninitialized
// (GCC PR 105593); the zero-masked forms with every lane on are the same instructions.
constexpr __mmask16 kAll = 0xFFFF;

template <std::size_t kWords>
__attribute__((target("avx512f,avx512bw,avx512vl,avx512vpopcntdq"))) void scan_binary_vpopcnt(
    const BinaryScan& s) {
  constexpr std::size_t kHalfWords = 2 * kWords;
  const std::vector<LaneBlock> blocks = transpose_blocks(s.second, s.second_rows, kWords);
  const std::size_t block_count = blocks.size() / kHalfWords;
  const std::size_t tail = s.second_rows % kLanes;
  const auto last_valid = static_cast<__mmask16>(tail == 0 ? 0xFFFFU : (1U << tail) - 1);
  const bool cross = !s.column_nearest->empty();
  // Per column, the key of its nearest row within the current range of kKeyRange rows.
  LaneBlock no_keys;
  no_keys.lane.fill(kNoKey);
  std::vector<LaneBlock> column_key(cross ? block_count : 0, no_keys);
  const __m512i none = _mm512_set1_epi32(-1);
  const __m512i one = _mm512_set1_epi32(1);
  for (std::size_t range = 0; range < s.first_rows; range += kKeyRange) {
    const std::size_t range_end = std::min(s.first_rows, range + kKeyRange);
    for (std::size_t i = range; i < range_end; ++i) {
      const std::uint64_t* a = s.first + i * kWords;
      __m512i query[kHalfWords];
      for (std::size_t k = 0; k < kWords; ++k) {
        query[2 * k] = _mm512_set1_epi32(static_cast<int>(static_cast<std::uint32_t>(a[k])));
        query[2 * k + 1] =
            _mm512_set1_epi32(static_cast<int>(static_cast<std::uint32_t>(a[k] >> 32)));
      }
      const __m512i row = _mm512_set1_epi32(static_cast<int>(i - range));
      __m512i best = none;
      __m512i second = none;
      __m512i block_number = _mm512_setzero_si512();
      for (std::size_t b = 0; b < block_count; ++b) {
        const LaneBlock* block = &blocks[b * kHalfWords];
        __m512i d = _mm512_popcnt_epi32(
            _mm512_xor_si512(query[0], _mm512_load_si512(block[0].lane.data())));
        for (std::size_t k = 1; k < kHalfWords; ++k) {
          const __m512i x = _mm512_xor_si512(query[k], _mm512_load_si512(block[k].lane.data()));
          d = _mm512_add_epi32(d, _mm512_popcnt_epi32(x));
        }
        // Padding lanes get the largest key, which no minimum below takes.
        const __mmask16 valid = b + 1 == block_count ? last_valid : kAll;
        const __m512i shifted = _mm512_maskz_slli_epi32(kAll, d, kKeyShift);
        const __m512i key = _mm512_mask_or_epi32(none, valid, shifted, block_number);
        second = _mm512_maskz_min_epu32(kAll, second, _mm512_maskz_max_epu32(kAll, best, key));
        best = _mm512_maskz_min_epu32(kAll, best, key);
        block_number = _mm512_add_epi32(block_number, one);
        if (cross) {
          // Rows run in increasing i, so column ties keep the smallest i.
          std::uint32_t* current = column_key[b].lane.data();
          const __m512i candidate = _mm512_or_si512(shifted, row);
          _mm512_store_si512(current,
                             _mm512_maskz_min_epu32(kAll, _mm512_load_si512(current), candidate));
        }
      }
      alignas(64) std::array<std::uint32_t, kLanes> lane_best;
      alignas(64) std::array<std::uint32_t, kLanes> lane_second;
      _mm512_store_si512(lane_best.data(), best);
      _mm512_store_si512(lane_second.data(), second);
      // The winner has the smallest distance, then the smallest column (block, then lane); the
      // runner-up distance is the winner's second or another lane's best. (A scalar merge: GCC
      // 12's vector reductions trip -Wuninitialized inside its own headers.)
      std::size_t w = 0;
      for (std::size_t l = 1; l < kLanes; ++l) {
        if (lane_best[l] < lane_best[w]) w = l;
      }
      std::uint32_t runner_up = lane_second[w];
      for (std::size_t l = 0; l < kLanes; ++l) {
        if (l != w) runner_up = std::min(runner_up, lane_best[l]);
      }
      const std::uint32_t block_of_best = lane_best[w] & (kKeyRange - 1);
      const std::uint32_t nearest =
          lane_best[w] == kNoKey ? kNoRow : static_cast<std::uint32_t>(block_of_best * kLanes + w);
      (*s.rows)[i] = {nearest, static_cast<double>(lane_best[w] >> kKeyShift),
                      static_cast<double>(runner_up >> kKeyShift)};
    }
    if (!cross) continue;
    // Strictly closer rows of a later range replace the earlier ones; ties keep the earlier.
    for (std::size_t j = 0; j < s.second_rows; ++j) {
      std::uint32_t& key = column_key[j / kLanes].lane[j % kLanes];
      if (key == kNoKey) continue;
      const std::uint32_t distance = key >> kKeyShift;
      if (distance < (*s.column_distance)[j]) {
        (*s.column_distance)[j] = distance;
        (*s.column_nearest)[j] = static_cast<std::uint32_t>(range + (key & (kKeyRange - 1)));
      }
      key = kNoKey;
    }
  }
}

// Asked once per match_binary call, since FEATUREBOOSTER_ISA may change between calls.
bool use_vpopcnt(std::size_t words, std::size_t second_rows) {
  if (words != 4 && words != 8) return false;
  // The keys hold block numbers in 16 bits.
  if (second_rows > kKeyRange * kLanes) return false;
  return detect_isa() == Isa::kAvx512 && __builtin_cpu_supports("avx512vpopcntdq") != 0;
}
#endif

}  // namespace

void scan_binary(const BinaryScan& s) {
#ifdef FB_MATCHER_POPCNT_DISPATCH
  if (use_vpopcnt(s.words, s.second_rows)) {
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

}  // namespace featurebooster::fast
