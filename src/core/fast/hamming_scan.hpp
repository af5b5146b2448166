#pragma once
// Hamming nearest neighbours for the matcher (match_binary): each row of one set of packed bit
// rows against every row of the other, with the popcount this CPU has, picked at run time.
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace featurebooster::fast {

constexpr std::uint32_t kNoRow = std::numeric_limits<std::uint32_t>::max();

// The nearest row of the other set and the two smallest distances to it.
struct Nearest {
  std::uint32_t index = kNoRow;
  double distance = 0.0;
  double second = 0.0;  // meaningless when the other set has a single row
};

// Rows of `words` 64-bit words each (zero-padded); results go to `rows` (one per first row).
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

// AVX-512 VPOPCNTDQ for rows of 4 or 8 words where detect_isa() allows AVX-512 and the CPU has
// it and the second set has at most 2^20 rows (16-bit block numbers in its keys), else POPCNT where
// the CPU has it, else portable code; all give the same result.
void scan_binary(const BinaryScan& s);

}  // namespace featurebooster::fast
