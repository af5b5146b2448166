// The descriptor matcher against a brute-force reference (plain loops, double precision), plus
// constructed cases whose answers are known by hand.
#include <algorithm>
#include <bitset>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <memory>
#include <numeric>
#include <optional>
#include <random>
#include <string>

#include "fast/kernels.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/matcher.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;

namespace {

// Mirror kTileRows and kChunkCols in src/core/matcher.cpp, to test sizes around the tiles.
constexpr Eigen::Index kTile = 64;
constexpr Eigen::Index kChunk = 512;

using Distance = std::function<double(Eigen::Index, Eigen::Index)>;

double float_distance(const fb::RowMatrixXf& a, Eigen::Index i, const fb::RowMatrixXf& b,
                      Eigen::Index j) {
  double s = 0.0;
  for (Eigen::Index k = 0; k < a.cols(); ++k) {
    const double d = static_cast<double>(a(i, k)) - static_cast<double>(b(j, k));
    s += d * d;
  }
  return std::sqrt(s);
}

double hamming_distance(const fb::RowMatrixXu8& a, Eigen::Index i, const fb::RowMatrixXu8& b,
                        Eigen::Index j) {
  std::size_t bits = 0;
  for (Eigen::Index k = 0; k < a.cols(); ++k) {
    bits += std::bitset<8>(static_cast<unsigned>(a(i, k) ^ b(j, k))).count();
  }
  return static_cast<double>(bits);
}

struct Expected {
  bool ambiguous = false;  // a near-tie or a value within eps of a threshold
  std::optional<std::uint32_t> match;
};

// Nearest (ties: smallest index), second-nearest distance and the gap between them.
struct Nearest {
  Eigen::Index index = -1;
  double best = 0.0;
  double second = 0.0;
  double gap = std::numeric_limits<double>::infinity();
};
Nearest nearest(Eigen::Index count, const std::function<double(Eigen::Index)>& distance) {
  Nearest n;
  n.best = std::numeric_limits<double>::infinity();
  n.second = n.best;
  for (Eigen::Index k = 0; k < count; ++k) {
    const double d = distance(k);
    if (d < n.best) {
      n.second = n.best;
      n.best = d;
      n.index = k;
    } else if (d < n.second) {
      n.second = d;
    }
  }
  n.gap = n.second - n.best;
  return n;
}

// What row i of the first set should give. eps 0 (binary) makes every decision exact.
Expected expect_row(Eigen::Index i, Eigen::Index n, Eigen::Index m, const Distance& distance,
                    const fb::MatchOptions& options, double eps) {
  Expected e;
  const Nearest row = nearest(m, [&](Eigen::Index j) { return distance(i, j); });
  if (m >= 2 && row.gap < eps) e.ambiguous = true;
  bool keep = true;
  if (options.max_distance) {
    if (std::abs(row.best - *options.max_distance) < eps) e.ambiguous = true;
    keep = keep && row.best <= *options.max_distance;
  }
  if (options.max_ratio && m >= 2) {
    if (std::abs(row.best - *options.max_ratio * row.second) < eps) e.ambiguous = true;
    keep = keep && row.best < *options.max_ratio * row.second;
  }
  if (options.cross_check) {
    const Nearest column = nearest(n, [&](Eigen::Index k) { return distance(k, row.index); });
    if (n >= 2 && column.gap < eps) e.ambiguous = true;
    keep = keep && column.index == i;
  }
  if (keep) e.match = static_cast<std::uint32_t>(row.index);
  return e;
}

// Checks the list's form, then every row in `rows` against the reference; returns how many of
// those rows were matched. Ambiguous rows (float near-ties) are skipped but must stay rare.
std::size_t expect_reference(const fb::MatchList& got, Eigen::Index n, Eigen::Index m,
                             const std::vector<Eigen::Index>& rows, const Distance& distance,
                             const fb::MatchOptions& options, double eps) {
  std::vector<std::optional<std::uint32_t>> by_row(static_cast<std::size_t>(n));
  for (std::size_t k = 0; k < got.size(); ++k) {
    EXPECT_LT(got[k][0], n);
    EXPECT_LT(got[k][1], m);
    if (k > 0) {
      EXPECT_LT(got[k - 1][0], got[k][0]) << "not ordered by the first index";
    }
    if (got[k][0] < n) by_row[got[k][0]] = got[k][1];
  }
  std::size_t ambiguous = 0;
  std::size_t matched = 0;
  for (Eigen::Index i : rows) {
    const Expected e = expect_row(i, n, m, distance, options, eps);
    if (e.ambiguous) {
      ++ambiguous;
      continue;
    }
    EXPECT_EQ(by_row[static_cast<std::size_t>(i)], e.match) << "row " << i;
    if (e.match) ++matched;
  }
  EXPECT_LE(ambiguous, rows.size() / 50 + 1) << "too many near-ties to be a meaningful test";
  return matched;
}

// The whole n x m table once, for the small sets that are checked under every option.
Distance tabulated(Eigen::Index n, Eigen::Index m, const Distance& distance) {
  auto table = std::make_shared<Eigen::MatrixXd>(n, m);
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index j = 0; j < m; ++j) (*table)(i, j) = distance(i, j);
  }
  return [table](Eigen::Index i, Eigen::Index j) { return (*table)(i, j); };
}

std::vector<Eigen::Index> all_rows(Eigen::Index n) {
  std::vector<Eigen::Index> rows(static_cast<std::size_t>(n));
  std::iota(rows.begin(), rows.end(), Eigen::Index{0});
  return rows;
}

void normalize_rows(fb::RowMatrixXf& m) {
  for (Eigen::Index r = 0; r < m.rows(); ++r) m.row(r).normalize();
}

fb::RowMatrixXf random_unit_rows(Eigen::Index rows, Eigen::Index cols, std::mt19937& rng) {
  std::normal_distribution<float> normal(0.0F, 1.0F);
  fb::RowMatrixXf m(rows, cols);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = normal(rng);
  normalize_rows(m);
  return m;
}

fb::RowMatrixXu8 random_bytes(Eigen::Index rows, Eigen::Index cols, std::mt19937& rng) {
  std::uniform_int_distribution<int> byte(0, 255);
  fb::RowMatrixXu8 m(rows, cols);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = static_cast<unsigned char>(byte(rng));
  return m;
}

std::vector<Eigen::Index> shuffled(Eigen::Index count, std::mt19937& rng) {
  std::vector<Eigen::Index> order = all_rows(count);
  std::shuffle(order.begin(), order.end(), rng);
  return order;
}

// `copies` rows of `first` with varying noise plus random rows, shuffled: a spread of good,
// ambiguous and hopeless matches so that every test has something to keep and to reject.
fb::RowMatrixXf noisy_float_set(const fb::RowMatrixXf& first, Eigen::Index copies,
                                Eigen::Index extra, std::mt19937& rng) {
  copies = std::min(copies, first.rows());
  const fb::RowMatrixXf random = random_unit_rows(extra, first.cols(), rng);
  std::normal_distribution<float> normal(0.0F, 1.0F);
  std::uniform_real_distribution<float> sigma(0.0F, 0.15F);
  const std::vector<Eigen::Index> source = shuffled(first.rows(), rng);
  const std::vector<Eigen::Index> place = shuffled(copies + extra, rng);
  fb::RowMatrixXf second(copies + extra, first.cols());
  for (Eigen::Index k = 0; k < copies + extra; ++k) {
    auto out = second.row(place[static_cast<std::size_t>(k)]);
    if (k < copies) {
      const float s = sigma(rng);
      out = first.row(source[static_cast<std::size_t>(k)]);
      for (Eigen::Index c = 0; c < out.size(); ++c) out[c] += s * normal(rng);
      out.normalize();
    } else {
      out = random.row(k - copies);
    }
  }
  return second;
}

fb::RowMatrixXu8 noisy_binary_set(const fb::RowMatrixXu8& first, Eigen::Index copies,
                                  Eigen::Index extra, std::mt19937& rng) {
  copies = std::min(copies, first.rows());
  const fb::RowMatrixXu8 random = random_bytes(extra, first.cols(), rng);
  const int bits = static_cast<int>(first.cols()) * 8;
  std::uniform_int_distribution<int> flips(0, bits * 45 / 100);
  std::uniform_int_distribution<int> bit(0, bits - 1);
  const std::vector<Eigen::Index> source = shuffled(first.rows(), rng);
  const std::vector<Eigen::Index> place = shuffled(copies + extra, rng);
  fb::RowMatrixXu8 second(copies + extra, first.cols());
  for (Eigen::Index k = 0; k < copies + extra; ++k) {
    auto out = second.row(place[static_cast<std::size_t>(k)]);
    if (k < copies) {
      out = first.row(source[static_cast<std::size_t>(k)]);
      for (int f = flips(rng); f > 0; --f) {
        const int b = bit(rng);
        out[b / 8] = static_cast<unsigned char>(out[b / 8] ^ (1U << (b % 8)));
      }
    } else {
      out = random.row(k - copies);
    }
  }
  return second;
}

fb::MatchOptions options(std::optional<double> ratio, std::optional<double> distance, bool cross) {
  fb::MatchOptions o;
  o.max_ratio = ratio;
  o.max_distance = distance;
  o.cross_check = cross;
  return o;
}

std::string describe(const fb::MatchOptions& o) {
  std::string s = "ratio=" + (o.max_ratio ? std::to_string(*o.max_ratio) : std::string("-"));
  s += " distance=" + (o.max_distance ? std::to_string(*o.max_distance) : std::string("-"));
  return s + (o.cross_check ? " cross_check" : "");
}

// No test, each test alone, and their combinations.
std::vector<fb::MatchOptions> option_grid(double ratio, double distance) {
  std::vector<fb::MatchOptions> grid;
  grid.reserve(8);
  for (int mask = 0; mask < 8; ++mask) {
    grid.push_back(options((mask & 1) ? std::optional<double>(ratio) : std::nullopt,
                           (mask & 2) ? std::optional<double>(distance) : std::nullopt,
                           (mask & 4) != 0));
  }
  return grid;
}

fb::MatchList identity(std::uint32_t n) {
  fb::MatchList l;
  for (std::uint32_t i = 0; i < n; ++i) l.push_back({i, i});
  return l;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const fb::Error& e) {
    return e.what();
  }
  return "";
}

double seconds_of(const std::function<void()>& f) {
  const auto start = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Rows copied from a few bit patterns with 0 to 2 bits flipped: many exact ties, for rows and
// for cross-check columns, and small distances that ratio tests can still separate.
fb::RowMatrixXu8 tied_bytes(Eigen::Index rows, const fb::RowMatrixXu8& patterns,
                            std::mt19937& rng) {
  std::uniform_int_distribution<Eigen::Index> pattern(0, patterns.rows() - 1);
  std::uniform_int_distribution<int> flips(0, 2);
  std::uniform_int_distribution<int> bit(0, static_cast<int>(patterns.cols()) * 8 - 1);
  fb::RowMatrixXu8 m(rows, patterns.cols());
  for (Eigen::Index r = 0; r < rows; ++r) {
    m.row(r) = patterns.row(pattern(rng));
    for (int f = flips(rng); f > 0; --f) {
      const int b = bit(rng);
      m(r, b / 8) = static_cast<unsigned char>(m(r, b / 8) ^ (1U << (b % 8)));
    }
  }
  return m;
}

// FEATUREBOOSTER_ISA for one scope (the matcher reads it on every call), then what was there.
class ScopedIsa {
 public:
  explicit ScopedIsa(const char* value) {
    if (const char* old = std::getenv(kName)) previous_ = old;
    setenv(kName, value, 1);
  }
  ~ScopedIsa() {
    if (previous_) {
      setenv(kName, previous_->c_str(), 1);
    } else {
      unsetenv(kName);
    }
  }
  ScopedIsa(const ScopedIsa&) = delete;
  ScopedIsa& operator=(const ScopedIsa&) = delete;

 private:
  static constexpr const char* kName = "FEATUREBOOSTER_ISA";
  std::optional<std::string> previous_;
};

bool has_vpopcntdq() {
#if defined(__x86_64__) || defined(__i386__)
  return fb::fast::isa_supported(fb::fast::Isa::kAvx512) &&
         __builtin_cpu_supports("avx512vpopcntdq") != 0;
#else
  return false;
#endif
}

// match_binary under FEATUREBOOSTER_ISA=`isa` on tie-heavy 32- and 64-byte sets (the widths with
// an AVX-512 kernel) at sizes around its 16-row blocks and the tile size, for every option
// combination, against the brute-force reference; returns every list, in order.
std::vector<fb::MatchList> tied_binary_lists(const char* isa) {
  const ScopedIsa scoped(isa);
  const std::vector<Eigen::Index> sizes = {0, 1, 7, 255, 256, 257, 1000};
  std::vector<std::pair<Eigen::Index, Eigen::Index>> shapes = {{1000, 1000}};
  for (const Eigen::Index s : sizes) {
    shapes.emplace_back(s, 257);
    shapes.emplace_back(255, s);
  }
  std::vector<fb::MatchList> lists;
  for (const Eigen::Index width : {32, 64}) {
    std::mt19937 rng(static_cast<unsigned>(width));
    const fb::RowMatrixXu8 patterns = random_bytes(6, width, rng);
    for (const auto& [n, m] : shapes) {
      SCOPED_TRACE("width " + std::to_string(width) + ", " + std::to_string(n) + " x " +
                   std::to_string(m));
      const fb::RowMatrixXu8 a = tied_bytes(n, patterns, rng);
      const fb::RowMatrixXu8 b = tied_bytes(m, patterns, rng);
      const Distance d = tabulated(
          n, m, [&](Eigen::Index i, Eigen::Index j) { return hamming_distance(a, i, b, j); });
      // 0.5 and 0.8 tell a second-nearest distance of 1 from 2, and 2 from 3.
      for (const double ratio : {0.5, 0.8}) {
        for (const fb::MatchOptions& o : option_grid(ratio, 2.0)) {
          SCOPED_TRACE(describe(o));
          lists.push_back(fb::match_binary(a, b, o));
          if (n == 0 || m == 0) {
            EXPECT_TRUE(lists.back().empty());
          } else {
            expect_reference(lists.back(), n, m, all_rows(n), d, o, 0.0);
          }
        }
      }
    }
  }
  return lists;
}

// SIFT-like rows of small integers drawn from a few patterns with +-1 steps, so that many
// distances tie exactly; every value is exact in bf16 and every sum exact in float32.
fb::RowMatrixXf tied_integer_rows(Eigen::Index rows, const fb::RowMatrixXf& patterns,
                                  std::mt19937& rng) {
  std::uniform_int_distribution<Eigen::Index> pick(0, patterns.rows() - 1);
  std::uniform_int_distribution<int> step(-1, 1);
  std::uniform_int_distribution<Eigen::Index> column(0, patterns.cols() - 1);
  fb::RowMatrixXf m(rows, patterns.cols());
  for (Eigen::Index r = 0; r < rows; ++r) {
    m.row(r) = patterns.row(pick(rng));
    for (int k = 0; k < 3; ++k) {
      float& v = m(r, column(rng));
      v = std::clamp(v + static_cast<float>(step(rng)), 0.0F, 255.0F);
    }
  }
  return m;
}

// match_float under FEATUREBOOSTER_ISA=`isa` on tied integer sets at sizes around the row tiles,
// the column chunks and the 16 scan lanes, for every option combination, against the exact
// brute-force reference (eps 0); returns every list, in order.
std::vector<fb::MatchList> tied_integer_lists(const char* isa) {
  const ScopedIsa scoped(isa);
  std::mt19937 rng(11);
  fb::RowMatrixXf patterns = random_bytes(8, 128, rng).cast<float>();
  std::vector<fb::MatchList> lists;
  for (const Eigen::Index n : {Eigen::Index{1}, kTile - 1, kTile + 1, 2 * kTile + 3}) {
    for (const Eigen::Index m : {Eigen::Index{1}, Eigen::Index{15}, Eigen::Index{17}, kChunk,
                                 kChunk + 1, 2 * kChunk + 6}) {
      SCOPED_TRACE(std::to_string(n) + " x " + std::to_string(m));
      const fb::RowMatrixXf a = tied_integer_rows(n, patterns, rng);
      const fb::RowMatrixXf b = tied_integer_rows(m, patterns, rng);
      const Distance d = tabulated(
          n, m, [&](Eigen::Index i, Eigen::Index j) { return float_distance(a, i, b, j); });
      for (const fb::MatchOptions& o : option_grid(0.9, 20.0)) {
        SCOPED_TRACE(describe(o));
        lists.push_back(fb::match_float(a, b, o));
        expect_reference(lists.back(), n, m, all_rows(n), d, o, 0.0);
      }
    }
  }
  return lists;
}

}  // namespace

// ----- against the reference -----

TEST(MatchFloat, AgreesWithBruteForceForEveryOptionCombination) {
  std::mt19937 rng(1);
  const fb::RowMatrixXf a = random_unit_rows(300, 128, rng);
  const fb::RowMatrixXf b = noisy_float_set(a, 200, 80, rng);
  const Distance d = tabulated(
      300, 280, [&](Eigen::Index i, Eigen::Index j) { return float_distance(a, i, b, j); });
  for (const fb::MatchOptions& o : option_grid(0.8, 0.9)) {
    SCOPED_TRACE(describe(o));
    const std::size_t kept =
        expect_reference(fb::match_float(a, b, o), 300, 280, all_rows(300), d, o, 1e-5);
    EXPECT_GT(kept, 20U);
    if (o.max_ratio || o.max_distance || o.cross_check) {
      EXPECT_LT(kept, 290U);
    }
  }
}

TEST(MatchFloat, IntegerDescriptorsGiveTheExactListsOnEveryIsa) {
  // SIFT bytes as floats: float32 products on generic and AVX2, bf16 ones (lossless for such
  // values) where AVX-512 has BF16. Every ISA must give the reference's lists, ties included.
  const std::vector<fb::MatchList> generic = tied_integer_lists("generic");
  std::size_t kept = 0;
  for (const fb::MatchList& l : generic) kept += l.size();
  EXPECT_GT(kept, generic.size() * 5);
  for (const fb::fast::Isa isa : {fb::fast::Isa::kAvx2, fb::fast::Isa::kAvx512}) {
    if (!fb::fast::isa_supported(isa)) continue;
    const std::string name = fb::fast::isa_name(isa);
    SCOPED_TRACE(name);
    const std::vector<fb::MatchList> lists = tied_integer_lists(name.c_str());
    ASSERT_EQ(lists.size(), generic.size());
    for (std::size_t k = 0; k < lists.size(); ++k) EXPECT_EQ(lists[k], generic[k]) << "case " << k;
  }
}

TEST(MatchFloat, EveryIsaAgreesWithBruteForceAcrossTilesAndChunks) {
  std::mt19937 rng(5);
  const fb::RowMatrixXf a = random_unit_rows(2 * kTile + 5, 64, rng);
  const fb::RowMatrixXf b = noisy_float_set(a, 120, 2 * kChunk - 111, rng);
  const Distance d = tabulated(a.rows(), b.rows(), [&](Eigen::Index i, Eigen::Index j) {
    return float_distance(a, i, b, j);
  });
  for (const fb::fast::Isa isa :
       {fb::fast::Isa::kGeneric, fb::fast::Isa::kAvx2, fb::fast::Isa::kAvx512}) {
    if (!fb::fast::isa_supported(isa)) continue;
    const std::string name = fb::fast::isa_name(isa);
    const ScopedIsa scoped(name.c_str());
    for (const fb::MatchOptions& o : option_grid(0.8, 0.9)) {
      SCOPED_TRACE(name + " " + describe(o));
      EXPECT_GT(expect_reference(fb::match_float(a, b, o), a.rows(), b.rows(), all_rows(a.rows()),
                                 d, o, 1e-5),
                5U);
    }
  }
}

TEST(MatchFloat, ScaledIntegerRowsAreMatchedAsTheScaledVectors) {
  // COLMAP's SIFT bytes with 1 / norm as scales (how `match` reads a raw SIFT database) against
  // the brute force on the normalised vectors; every ISA gives the same lists.
  std::mt19937 rng(3);
  // Random bytes and noisy copies of some of them, rounded back to bytes: real SIFT's spread.
  const fb::RowMatrixXf a = random_bytes(kTile + 9, 128, rng).cast<float>();
  fb::RowMatrixXf b = random_bytes(kChunk + 21, 128, rng).cast<float>();
  std::normal_distribution<float> noise(0.0F, 12.0F);
  for (Eigen::Index j = 0; j < a.rows(); j += 2) {
    for (Eigen::Index k = 0; k < 128; ++k) {
      b(3 * j, k) = std::clamp(std::round(a(j, k) + noise(rng)), 0.0F, 255.0F);
    }
  }
  const Eigen::VectorXf sa = a.rowwise().norm().cwiseInverse();
  const Eigen::VectorXf sb = b.rowwise().norm().cwiseInverse();
  const fb::RowMatrixXf na = sa.asDiagonal() * a;
  const fb::RowMatrixXf nb = sb.asDiagonal() * b;
  const Distance d = tabulated(a.rows(), b.rows(), [&](Eigen::Index i, Eigen::Index j) {
    return float_distance(na, i, nb, j);
  });
  std::vector<fb::MatchList> first;
  for (const fb::fast::Isa isa :
       {fb::fast::Isa::kGeneric, fb::fast::Isa::kAvx2, fb::fast::Isa::kAvx512}) {
    if (!fb::fast::isa_supported(isa)) continue;
    const std::string name = fb::fast::isa_name(isa);
    const ScopedIsa scoped(name.c_str());
    std::size_t c = 0;
    for (const fb::MatchOptions& o : option_grid(0.9, 0.3)) {
      SCOPED_TRACE(name + " " + describe(o));
      const fb::MatchList got = fb::match_float(a, sa, b, sb, o);
      EXPECT_GT(expect_reference(got, a.rows(), b.rows(), all_rows(a.rows()), d, o, 1e-5), 10U);
      if (isa == fb::fast::Isa::kGeneric) {
        first.push_back(got);
      } else {
        EXPECT_EQ(got, first.at(c));
      }
      ++c;
    }
  }
  const fb::MatchOptions o;
  EXPECT_NE(error_of([&] {
              fb::match_float(a, sa.head(3), b, sb, o);
            }).find("3 scales for 73 rows of the first set"),
            std::string::npos);
  Eigen::VectorXf negative = sb;
  negative[2] = -1.0F;
  EXPECT_NE(error_of([&] {
              fb::match_float(a, sa, b, negative, o);
            }).find("the second set's scales must be finite and >= 0"),
            std::string::npos);
}

// How many of `exact`'s matches `fast` also has (both ordered by the first index).
std::size_t shared_matches(const fb::MatchList& exact, const fb::MatchList& fast) {
  std::size_t same = 0;
  std::size_t k = 0;
  for (const auto& match : exact) {
    while (k < fast.size() && fast[k][0] < match[0]) ++k;
    if (k < fast.size() && fast[k] == match) ++same;
  }
  return same;
}

// bf16 and int8 products, on unit rows and on scaled rows that are not unit (the int8 scale is
// the largest magnitude of both sets): at least 99.5 % of the exact matches, hardly more.
TEST(MatchFloat, ReducedProductsKeepNearlyEveryExactMatch) {
  using Product = fb::MatchOptions::Product;
  std::mt19937 rng(9);
  const fb::RowMatrixXf a = random_unit_rows(1500, 128, rng);
  const fb::RowMatrixXf b = noisy_float_set(a, 1200, 300, rng);
  std::uniform_real_distribution<float> spread(0.5F, 3.0F);
  Eigen::VectorXf sa(a.rows());
  Eigen::VectorXf sb(b.rows());
  for (float& v : sa) v = spread(rng);
  for (float& v : sb) v = spread(rng);
  for (const Product product : {Product::kBFloat16, Product::kInt8}) {
    for (const fb::MatchOptions& base :
         {options(std::nullopt, std::nullopt, true), options(0.8, std::nullopt, true)}) {
      SCOPED_TRACE(describe(base) + (product == Product::kInt8 ? ", int8" : ", bf16"));
      fb::MatchOptions reduced = base;
      reduced.product = product;
      for (const bool scaled : {false, true}) {
        SCOPED_TRACE(scaled ? "scaled rows" : "unit rows");
        const auto run = [&](const fb::MatchOptions& o) {
          return scaled ? fb::match_float(a, sa, b, sb, o) : fb::match_float(a, b, o);
        };
        const fb::MatchList exact = run(base);
        const fb::MatchList fast = run(reduced);
        EXPECT_GT(exact.size(), scaled ? 100U : 400U);
        EXPECT_GE(static_cast<double>(shared_matches(exact, fast)),
                  0.995 * static_cast<double>(exact.size()));
        EXPECT_LE(fast.size(), exact.size() + exact.size() / 200 + 1);
      }
      // Without BF16 or VNNI in the CPU (or under another ISA) it is the exact path itself.
      const ScopedIsa scoped("generic");
      EXPECT_EQ(fb::match_float(a, b, reduced), fb::match_float(a, b, base));
    }
  }
}

TEST(MatchBinary, AgreesWithBruteForceForEveryOptionCombination) {
  // 32 bytes is 4 whole words; 20 bytes leaves a 4-byte tail; the others cover more tails.
  for (const Eigen::Index width : {32, 20, 1, 7, 9, 64, 61}) {
    SCOPED_TRACE("width " + std::to_string(width));
    std::mt19937 rng(static_cast<unsigned>(width));
    const fb::RowMatrixXu8 a = random_bytes(300, width, rng);
    const fb::RowMatrixXu8 b = noisy_binary_set(a, 200, 80, rng);
    const Distance d = tabulated(
        300, 280, [&](Eigen::Index i, Eigen::Index j) { return hamming_distance(a, i, b, j); });
    // 50 of 256 bits, the same fraction for other widths.
    const double distance = width == 32 ? 50.0 : std::round(50.0 * static_cast<double>(width) / 32);
    for (const fb::MatchOptions& o : option_grid(0.8, distance)) {
      SCOPED_TRACE(describe(o));
      const std::size_t kept =
          expect_reference(fb::match_binary(a, b, o), 300, 280, all_rows(300), d, o, 0.0);
      if (width >= 7) {
        EXPECT_GT(kept, 20U);
      }
      // One byte is too narrow to separate copies from random rows: only the agreement counts.
      if (width >= 7 && (o.max_ratio || o.max_distance || o.cross_check)) {
        EXPECT_LT(kept, 290U);
      }
    }
  }
}

TEST(MatchBinary, ExactTiesAgreeWithBruteForceUnderTheGenericIsa) {
  const std::vector<fb::MatchList> lists = tied_binary_lists("generic");
  // Ties must not empty everything: some rows survive each test.
  std::size_t kept = 0;
  for (const fb::MatchList& l : lists) kept += l.size();
  EXPECT_GT(kept, lists.size() * 10);
}

TEST(MatchBinary, Avx512KernelGivesTheSameListsAsTheGenericOne) {
  if (!has_vpopcntdq()) GTEST_SKIP() << "this CPU has no AVX-512 VPOPCNTDQ";
  const std::vector<fb::MatchList> generic = tied_binary_lists("generic");
  const std::vector<fb::MatchList> avx512 = tied_binary_lists("avx512");
  ASSERT_EQ(generic.size(), avx512.size());
  for (std::size_t k = 0; k < generic.size(); ++k) {
    EXPECT_EQ(generic[k], avx512[k]) << "case " << k;
  }
}

// The AVX-512 kernel keeps rows in 16 bits, in ranges of 65536: a first set past that, whose
// columns' nearest rows lie in either range (copies of second rows on both sides of 65536, and
// exact ties between them, which the earlier row must win).
TEST(MatchBinary, FirstSetsPastTheKernelsRowRangeGiveTheReferenceLists) {
  if (!has_vpopcntdq()) GTEST_SKIP() << "this CPU has no AVX-512 VPOPCNTDQ";
  std::mt19937 rng(7);
  const Eigen::Index n = 70000;
  const Eigen::Index m = 24;
  const fb::RowMatrixXu8 b = random_bytes(m, 32, rng);
  fb::RowMatrixXu8 a = random_bytes(n, 32, rng);
  for (Eigen::Index j = 0; j < m; ++j) {
    if (j % 3 != 1) a.row(65536 + 100 * j) = b.row(j);  // only in the second range
    if (j % 3 != 0) a.row(40000 + 100 * j) = b.row(j);  // in the first (ties when both)
  }
  const Distance d = [&](Eigen::Index i, Eigen::Index j) { return hamming_distance(a, i, b, j); };
  std::vector<Eigen::Index> rows;
  for (Eigen::Index j = 0; j < m; ++j) {
    rows.push_back(65536 + 100 * j);
    rows.push_back(40000 + 100 * j);
  }
  for (const fb::MatchOptions& o : option_grid(0.8, 40.0)) {
    SCOPED_TRACE(describe(o));
    fb::MatchList avx512;
    fb::MatchList generic;
    {
      const ScopedIsa scoped("avx512");
      avx512 = fb::match_binary(a, b, o);
    }
    {
      const ScopedIsa scoped("generic");
      generic = fb::match_binary(a, b, o);
    }
    EXPECT_EQ(avx512, generic);
    const std::size_t matched = expect_reference(avx512, n, m, rows, d, o, 0.0);
    // Every copy matches its column; cross-checked, only the earlier copy of each.
    if (o.max_distance && !o.max_ratio) {
      EXPECT_EQ(matched, static_cast<std::size_t>(o.cross_check ? m : 2 * m - 2 * (m / 3)));
    }
  }
}

TEST(Match, TileBoundarySizesOfTheFirstSet) {
  for (const Eigen::Index n :
       {Eigen::Index{0}, Eigen::Index{1}, kTile - 1, kTile, kTile + 1, 2 * kTile + 3}) {
    SCOPED_TRACE("first rows " + std::to_string(n));
    std::mt19937 rng(static_cast<unsigned>(100 + n));
    // A smaller second set, so that cross-checking compares first rows across tiles.
    const fb::RowMatrixXf a = random_unit_rows(n, 32, rng);
    const fb::RowMatrixXf b = noisy_float_set(a, 40, 20, rng);
    const fb::RowMatrixXu8 ab = random_bytes(n, 20, rng);
    const fb::RowMatrixXu8 bb = noisy_binary_set(ab, 40, 20, rng);
    const Distance d = [&](Eigen::Index i, Eigen::Index j) { return float_distance(a, i, b, j); };
    const Distance db = [&](Eigen::Index i, Eigen::Index j) {
      return hamming_distance(ab, i, bb, j);
    };
    for (const fb::MatchOptions& o :
         {options(std::nullopt, std::nullopt, false), options(0.8, std::nullopt, true)}) {
      SCOPED_TRACE(describe(o));
      const fb::MatchList f = fb::match_float(a, b, o);
      const fb::MatchList bin = fb::match_binary(ab, bb, o);
      if (n == 0) {
        EXPECT_TRUE(f.empty());
        EXPECT_TRUE(bin.empty());
        continue;
      }
      expect_reference(f, n, b.rows(), all_rows(n), d, o, 1e-5);
      expect_reference(bin, n, bb.rows(), all_rows(n), db, o, 0.0);
      if (!o.cross_check) {
        EXPECT_EQ(f.size(), static_cast<std::size_t>(n));  // no test: every row has a nearest
        EXPECT_EQ(bin.size(), static_cast<std::size_t>(n));
      }
    }
  }
}

TEST(Match, LargeSetsAgreeWithBruteForceOnSampledRows) {
  std::mt19937 rng(7);
  const fb::RowMatrixXf a = random_unit_rows(2000, 128, rng);
  const fb::RowMatrixXf b = noisy_float_set(a, 1500, 500, rng);
  const fb::RowMatrixXu8 ab = random_bytes(2000, 32, rng);
  const fb::RowMatrixXu8 bb = noisy_binary_set(ab, 1500, 500, rng);
  std::vector<Eigen::Index> sample = shuffled(2000, rng);
  sample.resize(150);

  const fb::MatchOptions o = options(0.8, std::nullopt, true);
  fb::MatchList f, bin;
  const double float_seconds = seconds_of([&] { f = fb::match_float(a, b, o); });
  const double binary_seconds = seconds_of([&] { bin = fb::match_binary(ab, bb, o); });
  std::cout << "[ timing   ] 2000x2000: float (128 floats) " << float_seconds * 1e3
            << " ms, binary (32 bytes) " << binary_seconds * 1e3 << " ms\n";
  RecordProperty("float_ms", std::to_string(float_seconds * 1e3));
  RecordProperty("binary_ms", std::to_string(binary_seconds * 1e3));

  const Distance d = [&](Eigen::Index i, Eigen::Index j) { return float_distance(a, i, b, j); };
  const Distance db = [&](Eigen::Index i, Eigen::Index j) {
    return hamming_distance(ab, i, bb, j);
  };
  EXPECT_GT(expect_reference(f, 2000, 2000, sample, d, o, 1e-5), 20U);
  EXPECT_GT(expect_reference(bin, 2000, 2000, sample, db, o, 0.0), 20U);
}

// ----- constructed cases -----

TEST(Match, IdenticalSetsGiveTheIdentityWithCrossCheck) {
  std::mt19937 rng(3);
  const fb::RowMatrixXf a = random_unit_rows(100, 64, rng);
  const fb::RowMatrixXu8 ab = random_bytes(100, 32, rng);
  for (const fb::MatchOptions& o :
       {options(std::nullopt, std::nullopt, true), options(0.8, 1e-3, true)}) {
    EXPECT_EQ(fb::match_float(a, a, o), identity(100));
    EXPECT_EQ(fb::match_binary(ab, ab, o), identity(100));
  }
}

TEST(Match, APermutedSetGivesThePermutation) {
  std::mt19937 rng(4);
  const fb::RowMatrixXf a = random_unit_rows(90, 128, rng);
  const fb::RowMatrixXu8 ab = random_bytes(90, 20, rng);
  const std::vector<Eigen::Index> p = shuffled(90, rng);
  fb::RowMatrixXf b(90, 128);
  fb::RowMatrixXu8 bb(90, 20);
  fb::MatchList expected;
  for (Eigen::Index i = 0; i < 90; ++i) {
    const Eigen::Index to = p[static_cast<std::size_t>(i)];
    b.row(to) = a.row(i);
    bb.row(to) = ab.row(i);
    expected.push_back({static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(to)});
  }
  const fb::MatchOptions o = options(0.8, std::nullopt, true);
  EXPECT_EQ(fb::match_float(a, b, o), expected);
  EXPECT_EQ(fb::match_binary(ab, bb, o), expected);
}

TEST(Match, EquidistantNeighboursTakeTheSmallestIndexAndFailTheRatioTest) {
  // [1,0,0,0] is exactly sqrt(2) from rows 1 and 2, 2 from row 0.
  fb::RowMatrixXf q(1, 4), s(3, 4);
  q << 1, 0, 0, 0;
  s << -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0;
  EXPECT_EQ(fb::match_float(q, s, {}), (fb::MatchList{{0, 1}}));
  EXPECT_TRUE(fb::match_float(q, s, options(0.99, std::nullopt, false)).empty());
  EXPECT_EQ(fb::match_float(q, s, options(std::nullopt, std::sqrt(2.0), false)),
            (fb::MatchList{{0, 1}}));  // max_distance is inclusive, on the true distance
  // Three-way exact ties, for a row and for a column (cross-check).
  fb::RowMatrixXf axes = fb::RowMatrixXf::Identity(3, 4);
  fb::RowMatrixXf last(1, 4);
  last << 0, 0, 0, 1;
  EXPECT_EQ(fb::match_float(last, axes, {}), (fb::MatchList{{0, 0}}));
  EXPECT_EQ(fb::match_float(axes, last, options(std::nullopt, std::nullopt, true)),
            (fb::MatchList{{0, 0}}));

  // Zeros vs one bit in the first byte, one bit in the last byte, and all bits set.
  fb::RowMatrixXu8 qb = fb::RowMatrixXu8::Zero(1, 32);
  fb::RowMatrixXu8 sb = fb::RowMatrixXu8::Zero(3, 32);
  sb.row(0).setConstant(0xFF);
  sb(1, 0) = 0x10;
  sb(2, 31) = 0x01;
  EXPECT_EQ(fb::match_binary(qb, sb, {}), (fb::MatchList{{0, 1}}));
  EXPECT_TRUE(fb::match_binary(qb, sb, options(0.99, std::nullopt, false)).empty());
  // Cross-check ties among the first set also take the smallest index.
  fb::RowMatrixXu8 two = fb::RowMatrixXu8::Zero(2, 32);
  EXPECT_EQ(fb::match_binary(two, sb, options(std::nullopt, std::nullopt, true)),
            (fb::MatchList{{0, 1}}));
}

TEST(Match, WithOneRowInTheSecondSetOnlyMaxDistanceCanReject) {
  fb::RowMatrixXf q(3, 2), s(1, 2);
  q << 0, 0, 3, 4, 0, 1;
  s << 0, 0;
  // No second best: even a tiny ratio keeps everything.
  EXPECT_EQ(fb::match_float(q, s, options(0.01, std::nullopt, false)),
            (fb::MatchList{{0, 0}, {1, 0}, {2, 0}}));
  EXPECT_EQ(fb::match_float(q, s, options(0.01, 1.0, false)), (fb::MatchList{{0, 0}, {2, 0}}));
  EXPECT_EQ(fb::match_float(q, s, options(0.01, std::nullopt, true)), (fb::MatchList{{0, 0}}));

  fb::RowMatrixXu8 qb = fb::RowMatrixXu8::Zero(2, 20);
  fb::RowMatrixXu8 sb = fb::RowMatrixXu8::Zero(1, 20);
  qb(1, 19) = 0x0F;  // the tail word only
  EXPECT_EQ(fb::match_binary(qb, sb, options(0.01, std::nullopt, false)),
            (fb::MatchList{{0, 0}, {1, 0}}));
  EXPECT_EQ(fb::match_binary(qb, sb, options(std::nullopt, 3.0, false)), (fb::MatchList{{0, 0}}));
  EXPECT_EQ(fb::match_binary(qb.bottomRows(1), sb, options(std::nullopt, 4.0, false)),
            (fb::MatchList{{0, 0}}));
}

TEST(Match, EmptySetsGiveEmptyLists) {
  const fb::RowMatrixXf f = fb::RowMatrixXf::Zero(10, 128);
  const fb::RowMatrixXu8 b = fb::RowMatrixXu8::Zero(10, 32);
  // An image without keypoints is often 0 x 0: no width error then.
  EXPECT_TRUE(fb::match_float(fb::RowMatrixXf(), f, {}).empty());
  EXPECT_TRUE(fb::match_float(f, fb::RowMatrixXf(0, 128), options(0.8, 1.0, true)).empty());
  EXPECT_TRUE(fb::match_binary(fb::RowMatrixXu8(), b, {}).empty());
  EXPECT_TRUE(fb::match_binary(b, fb::RowMatrixXu8(0, 32), options(0.8, 1.0, true)).empty());
}

TEST(Match, BadInputsAreRefusedWithClearMessages) {
  const std::string f = error_of(
      [] { fb::match_float(fb::RowMatrixXf::Zero(5, 128), fb::RowMatrixXf::Zero(4, 64), {}); });
  EXPECT_NE(f.find("128"), std::string::npos) << f;
  EXPECT_NE(f.find("64"), std::string::npos) << f;
  const std::string b = error_of(
      [] { fb::match_binary(fb::RowMatrixXu8::Zero(5, 32), fb::RowMatrixXu8::Zero(4, 20), {}); });
  EXPECT_NE(b.find("32"), std::string::npos) << b;
  EXPECT_NE(b.find("20"), std::string::npos) << b;

  const fb::RowMatrixXu8 ok = fb::RowMatrixXu8::Zero(2, 32);
  EXPECT_THROW(fb::match_binary(ok, ok, options(std::nan(""), std::nullopt, false)), fb::Error);
  EXPECT_THROW(fb::match_binary(ok, ok, options(std::nullopt, -1.0, false)), fb::Error);
  fb::RowMatrixXf bad = fb::RowMatrixXf::Zero(2, 8);
  bad(1, 3) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(fb::match_float(bad, fb::RowMatrixXf::Zero(3, 8), {}), fb::Error);
  EXPECT_THROW(fb::match_float(fb::RowMatrixXf::Zero(3, 8), bad, {}), fb::Error);
}

TEST(Match, FloatProductNamesParseAndUnknownOnesAreRefused) {
  using Product = fb::MatchOptions::Product;
  EXPECT_EQ(fb::parse_float_product("exact"), Product::kExact);
  EXPECT_EQ(fb::parse_float_product("bf16"), Product::kBFloat16);
  EXPECT_EQ(fb::parse_float_product("int8"), Product::kInt8);
  for (const Product p : {Product::kExact, Product::kBFloat16, Product::kInt8}) {
    EXPECT_EQ(fb::parse_float_product(fb::float_product_name(p)), p);
  }
  for (const char* name : {"", "INT8", "fp16", "int8 "}) {
    const std::string e = error_of([&] { fb::parse_float_product(name); });
    EXPECT_NE(e.find("exact, bf16 or int8"), std::string::npos) << name << ": " << e;
  }
}
