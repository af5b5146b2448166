#include "featurebooster/colmap/match_shards.hpp"

#include <algorithm>
#include <array>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>

#include "featurebooster/core/error.hpp"
#include "output_files.hpp"

namespace featurebooster {
namespace {

constexpr char kMagic[8] = {'F', 'B', 'S', 'H', 'A', 'R', 'D', '\0'};
constexpr std::uint32_t kVersion = 2;
// The float product as stored: its position here (0 exact, 1 bf16, 2 int8).
constexpr std::array<MatchOptions::Product, 3> kProducts = {
    MatchOptions::Product::kExact, MatchOptions::Product::kBFloat16, MatchOptions::Product::kInt8};

std::size_t product_code(MatchOptions::Product p) {
  return static_cast<std::size_t>(std::find(kProducts.begin(), kProducts.end(), p) -
                                  kProducts.begin());
}

class Fnv1a {
 public:
  void add(const void* data, std::size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < size; ++i) {
      hash_ ^= bytes[i];
      hash_ *= 1099511628211ULL;
    }
  }
  void add_u64(std::uint64_t v) {
    unsigned char le[8];
    for (int i = 0; i < 8; ++i) le[i] = static_cast<unsigned char>(v >> (8 * i));
    add(le, sizeof(le));
  }
  std::uint64_t value() const { return hash_; }

 private:
  std::uint64_t hash_ = 14695981039346656037ULL;
};

// Little-endian integers and strings to a stream; the caller checks the stream once at the end.
class ShardWriter {
 public:
  explicit ShardWriter(std::ofstream& out) : out_(out) {}
  void u8(std::uint8_t v) { out_.put(static_cast<char>(v)); }
  void u32(std::uint32_t v) { le(v, 4); }
  void u64(std::uint64_t v) { le(v, 8); }
  void f64(double v) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &v, sizeof(bits));
    u64(bits);
  }
  void text(const std::string& s) {
    u32(static_cast<std::uint32_t>(s.size()));
    out_.write(s.data(), static_cast<std::streamsize>(s.size()));
  }

 private:
  void le(std::uint64_t v, int width) {
    char bytes[8];
    for (int i = 0; i < width; ++i) bytes[i] = static_cast<char>(v >> (8 * i));
    out_.write(bytes, width);
  }
  std::ofstream& out_;
};

// The reading side: a short read is an error naming the file and what was being read.
class ShardReader {
 public:
  ShardReader(std::ifstream& in, const std::string& path)
      : in_(in), path_(path), size_(std::filesystem::file_size(path)) {}
  std::uint8_t u8(const char* what) { return static_cast<std::uint8_t>(le(1, what)); }
  std::uint32_t u32(const char* what) { return static_cast<std::uint32_t>(le(4, what)); }
  std::uint64_t u64(const char* what) { return le(8, what); }
  double f64(const char* what) {
    const std::uint64_t bits = u64(what);
    double v = 0.0;
    std::memcpy(&v, &bits, sizeof(v));
    return v;
  }
  std::string text(const char* what) {
    const std::uint32_t size = u32(what);
    if (size > 4096) fail(std::string("a ") + what + " of " + std::to_string(size) + " bytes");
    std::string s(size, '\0');
    bytes(s.data(), size, what);
    return s;
  }
  void bytes(char* data, std::size_t size, const char* what) {
    if (!in_.read(data, static_cast<std::streamsize>(size))) {
      fail(std::string("truncated (in its ") + what + ")");
    }
    consumed_ += size;
  }
  bool at_end() { return in_.peek() == std::char_traits<char>::eof(); }
  // Bytes left: a count is checked against it before anything that size is allocated.
  std::uint64_t remaining() const { return size_ - consumed_; }
  [[noreturn]] void fail(const std::string& why) const {
    throw Error("shard file '" + path_ + "': " + why);
  }

 private:
  std::uint64_t le(int width, const char* what) {
    unsigned char b[8] = {};
    bytes(reinterpret_cast<char*>(b), static_cast<std::size_t>(width), what);
    std::uint64_t v = 0;
    for (int i = 0; i < width; ++i) v |= static_cast<std::uint64_t>(b[i]) << (8 * i);
    return v;
  }
  std::ifstream& in_;
  std::string path_;
  std::uint64_t size_ = 0;
  std::uint64_t consumed_ = 0;
};

void write_optional(ShardWriter& w, const std::optional<double>& v) {
  w.u8(v ? 1 : 0);
  w.f64(v.value_or(0.0));
}

std::optional<double> read_optional(ShardReader& r, const char* what) {
  const bool has = r.u8(what) != 0;
  const double v = r.f64(what);
  return has ? std::optional<double>(v) : std::nullopt;
}

// COLMAP's image ids fit 31 bits (its pair_id); the file keeps them as uint32.
std::uint32_t image_id_u32(image_t id) {
  if (id < 0 || id > 2147483647) {
    throw Error("image id " + std::to_string(id) + " is outside COLMAP's range");
  }
  return static_cast<std::uint32_t>(id);
}

void write_pair(ShardWriter& w, std::uint64_t position, const std::pair<image_t, image_t>& pair,
                const MatchList& m) {
  w.u64(position);
  w.u32(image_id_u32(pair.first));
  w.u32(image_id_u32(pair.second));
  w.u32(static_cast<std::uint32_t>(m.size()));
  for (const auto& [i, j] : m) {
    w.u32(i);
    w.u32(j);
  }
}

}  // namespace

std::uint64_t image_list_digest(std::vector<ImageListEntry> images) {
  std::sort(images.begin(), images.end(), [](const ImageListEntry& a, const ImageListEntry& b) {
    return a.image_id < b.image_id;
  });
  Fnv1a h;
  for (const ImageListEntry& im : images) {
    h.add_u64(static_cast<std::uint64_t>(im.image_id));
    h.add_u64(im.name.size());
    h.add(im.name.data(), im.name.size());
    h.add_u64(static_cast<std::uint64_t>(im.num_keypoints));
  }
  return h.value();
}

std::vector<ImageListEntry> image_list(const ColmapDatabase& db) {
  std::vector<ImageListEntry> entries;
  for (const ColmapImage& im : db.images()) {
    entries.push_back({im.image_id, im.name, db.keypoints(im.image_id).rows()});
  }
  return entries;
}

std::uint64_t pair_list_digest(const std::vector<std::pair<image_t, image_t>>& pairs) {
  Fnv1a h;
  for (const auto& [a, b] : pairs) {
    h.add_u64(static_cast<std::uint64_t>(a));
    h.add_u64(static_cast<std::uint64_t>(b));
  }
  return h.value();
}

std::vector<int> deal_pairs(const std::vector<std::uint64_t>& costs, int num_shards) {
  if (num_shards < 1)
    throw Error("--num_shards must be at least 1, not " + std::to_string(num_shards));
  std::vector<std::size_t> order(costs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return costs[a] > costs[b]; });
  std::vector<std::uint64_t> load(static_cast<std::size_t>(num_shards), 0);
  std::vector<int> shard_of(costs.size(), 0);
  for (const std::size_t p : order) {
    // min_element returns the first of equal loads: the lowest shard index.
    const auto least = std::min_element(load.begin(), load.end());
    *least += costs[p];
    shard_of[p] = static_cast<int>(least - load.begin());
  }
  return shard_of;
}

void write_match_shard(const std::string& path, const MatchShardFile& s) {
  detail::TemporaryFile tmp(path);
  {
    std::ofstream out(tmp.path(), std::ios::binary | std::ios::trunc);
    ShardWriter w(out);
    out.write(kMagic, sizeof(kMagic));
    w.u32(kVersion);
    w.u64(s.image_list_digest);
    w.u64(s.pair_list_digest);
    w.u64(s.num_dealt_pairs);
    w.u32(static_cast<std::uint32_t>(s.num_shards));
    w.u32(static_cast<std::uint32_t>(s.shard_index));
    write_optional(w, s.options.max_ratio);
    write_optional(w, s.options.max_distance);
    w.u8(s.options.cross_check ? 1 : 0);
    w.u8(static_cast<std::uint8_t>(product_code(s.options.product)));
    w.text(s.raw_feature);
    w.text(s.state.kind);
    w.text(s.state.model);
    w.u32(static_cast<std::uint32_t>(s.state.width));
    w.u64(s.pairs.size());
    for (std::size_t p = 0; p < s.pairs.size(); ++p) {
      write_pair(w, s.positions.at(p), s.pairs[p], s.matches.at(p));
    }
    out.close();
    if (!out) throw Error("cannot write shard file '" + path + "' (disk full?)");
  }
  tmp.publish_replacing();
}

MatchShardFile read_match_shard(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot read shard file '" + path + "'");
  ShardReader r(in, path);
  char magic[sizeof(kMagic)] = {};
  r.bytes(magic, sizeof(magic), "header");
  if (std::memcmp(magic, kMagic, sizeof(kMagic)) != 0) r.fail("not a colmap_boost shard file");
  const std::uint32_t version = r.u32("header");
  if (version != kVersion) {
    r.fail("version " + std::to_string(version) + ", this build reads version " +
           std::to_string(kVersion));
  }
  MatchShardFile s;
  s.image_list_digest = r.u64("header");
  s.pair_list_digest = r.u64("header");
  s.num_dealt_pairs = r.u64("header");
  s.num_shards = static_cast<int>(r.u32("header"));
  s.shard_index = static_cast<int>(r.u32("header"));
  if (s.num_shards < 1 || s.shard_index < 0 || s.shard_index >= s.num_shards) {
    r.fail("shard " + std::to_string(s.shard_index) + " of " + std::to_string(s.num_shards));
  }
  s.options.max_ratio = read_optional(r, "options");
  s.options.max_distance = read_optional(r, "options");
  s.options.cross_check = r.u8("options") != 0;
  const std::uint8_t product = r.u8("options");
  if (product >= kProducts.size()) r.fail("float product " + std::to_string(product));
  s.options.product = kProducts.at(product);
  s.raw_feature = r.text("options");
  s.state.kind = r.text("options");
  s.state.model = r.text("options");
  s.state.width = static_cast<int>(r.u32("options"));
  const std::uint64_t num_pairs = r.u64("pairs");
  if (num_pairs > s.num_dealt_pairs) {
    r.fail(std::to_string(num_pairs) + " pairs of " + std::to_string(s.num_dealt_pairs) + " dealt");
  }
  for (std::uint64_t p = 0; p < num_pairs; ++p) {
    const std::uint64_t position = r.u64("pairs");
    if (position >= s.num_dealt_pairs || (!s.positions.empty() && position <= s.positions.back())) {
      r.fail("pair position " + std::to_string(position) + " out of order or beyond the " +
             std::to_string(s.num_dealt_pairs) + " dealt");
    }
    const image_t a = r.u32("pairs");
    const image_t b = r.u32("pairs");
    const std::uint32_t count = r.u32("pairs");
    if (static_cast<std::uint64_t>(count) * 8 > r.remaining()) r.fail("truncated (in its matches)");
    MatchList m(count);
    for (auto& match : m) match = {r.u32("matches"), r.u32("matches")};
    s.positions.push_back(position);
    s.pairs.emplace_back(a, b);
    s.matches.push_back(std::move(m));
  }
  if (!r.at_end()) r.fail("bytes after its last pair");
  return s;
}

std::string shard_settings_difference(const MatchShardFile& a, const MatchShardFile& b) {
  if (a.image_list_digest != b.image_list_digest) return "image list digest";
  if (a.num_shards != b.num_shards) return "num_shards";
  if (a.pair_list_digest != b.pair_list_digest || a.num_dealt_pairs != b.num_dealt_pairs) {
    return "pair list";
  }
  if (a.options.max_ratio != b.options.max_ratio ||
      a.options.max_distance != b.options.max_distance ||
      a.options.cross_check != b.options.cross_check || a.options.product != b.options.product ||
      a.raw_feature != b.raw_feature) {
    return "match options";
  }
  if (a.state.kind != b.state.kind || a.state.model != b.state.model ||
      a.state.width != b.state.width) {
    return "descriptors matched";
  }
  return "";
}

}  // namespace featurebooster
