// Deterministic fuzzing of the weight loaders: truncated and mutated safetensors files and
// torch.save checkpoints must load or be refused with featurebooster::Error, never crash or
// throw anything else. CI also runs this under AddressSanitizer (label "fuzz").
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <set>
#include <string>
#include <typeinfo>
#include <vector>
#if defined(__GLIBC__)  // defined by the standard headers above
#include <malloc.h>
#endif

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

constexpr unsigned kSeed = 20240611;

// Sanitizer builds run the same truncations but fewer mutations, to stay within a few minutes.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

int mutation_count(int release_count) { return kSanitized ? release_count * 2 / 3 : release_count; }
constexpr int kMaxReportedFailures = 20;

struct Region {
  std::size_t begin = 0;
  std::size_t end = 0;  // exclusive
  double weight = 1.0;  // relative chance of a mutation landing here
};

std::uint64_t le(const std::string& s, std::size_t pos, int width) {
  std::uint64_t v = 0;
  for (int i = width - 1; i >= 0; --i) {
    v = (v << 8) | static_cast<unsigned char>(s[pos + static_cast<std::size_t>(i)]);
  }
  return v;
}

// The interesting parts of a zip: the data.pkl entry (the pickle), every local header, and
// the central directory with its end record. Parsed by hand from a valid archive.
std::vector<Region> zip_regions(const std::string& zip) {
  std::vector<Region> regions{{0, zip.size(), 3.0}};
  const std::size_t eocd = zip.rfind(std::string("PK\x05\x06", 4));
  if (eocd == std::string::npos || eocd + 22 > zip.size()) {
    ADD_FAILURE() << "test input is not a zip";
    return regions;
  }
  const auto count = le(zip, eocd + 10, 2);
  const auto cd_offset = static_cast<std::size_t>(le(zip, eocd + 16, 4));
  regions.push_back({cd_offset, zip.size(), 3.0});
  std::size_t offset = cd_offset;
  for (std::uint64_t i = 0; i < count && offset + 46 <= zip.size(); ++i) {
    const auto name_len = static_cast<std::size_t>(le(zip, offset + 28, 2));
    const auto extra_len = static_cast<std::size_t>(le(zip, offset + 30, 2));
    const auto comment_len = static_cast<std::size_t>(le(zip, offset + 32, 2));
    const auto compressed = static_cast<std::size_t>(le(zip, offset + 20, 4));
    const auto local = static_cast<std::size_t>(le(zip, offset + 42, 4));
    const std::string name = zip.substr(offset + 46, name_len);
    if (local + 30 <= zip.size()) {
      const std::size_t data = local + 30 + static_cast<std::size_t>(le(zip, local + 26, 2)) +
                               static_cast<std::size_t>(le(zip, local + 28, 2));
      // All local headers together weigh 2, however many entries there are.
      regions.push_back({local, std::min(data, zip.size()), 2.0 / static_cast<double>(count)});
      const std::string suffix = "data.pkl";
      if (name.size() >= suffix.size() &&
          name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
        regions.push_back({data, std::min(data + compressed, zip.size()), 4.0});
      }
    }
    offset += 46 + name_len + extra_len + comment_len;
  }
  return regions;
}

std::vector<Region> safetensors_regions(const std::string& file) {
  const auto header_len = static_cast<std::size_t>(le(file, 0, 8));
  return {{0, file.size(), 3.0}, {0, 8, 1.0}, {8, std::min(8 + header_len, file.size()), 6.0}};
}

// Lengths to cut the file to: all of the first 200, a coarse grid, and the last 64.
std::vector<std::size_t> truncation_lengths(std::size_t size, std::size_t grid_steps) {
  std::set<std::size_t> lengths;
  for (std::size_t n = 0; n < std::min<std::size_t>(200, size); ++n) lengths.insert(n);
  for (std::size_t i = 0; i < grid_steps; ++i) lengths.insert(size * i / grid_steps);
  for (std::size_t n = size > 64 ? size - 64 : 0; n < size; ++n) lengths.insert(n);
  return {lengths.begin(), lengths.end()};
}

// Loads one file, truncated or with bytes changed, both ways (load_model and Booster::load),
// and counts the outcomes. The file on disk is changed in place (resize_file, patched bytes)
// rather than rewritten, and the input is never copied: allocations and disk traffic would
// otherwise dominate, above all under AddressSanitizer.
class Fuzzer {
 public:
  Fuzzer(std::string label, std::string path, std::string config, const std::string& original)
      : label_(std::move(label)),
        path_(std::move(path)),
        config_(std::move(config)),
        original_(original),
        current_(original) {
    fbtest::write_bytes(path_, original_);
  }

  void attempt_unmodified() {
    restore();
    load("the unmodified file");
  }

  // Call with decreasing lengths: each cut only shortens the file.
  void attempt_truncated(std::size_t length) {
    if (length > current_.size() || current_.size() != original_.size()) restore();
    fs::resize_file(path_, length);
    current_.resize(length);
    load("truncated to " + std::to_string(length));
  }

  // `changes`: (position, new byte), applied in order.
  void attempt_mutated(const std::vector<std::pair<std::size_t, char>>& changes,
                       const std::string& what) {
    if (current_.size() != original_.size()) restore();
    patch(changes, false);
    load(what);
    patch(changes, true);
  }

  void report(double seconds) const {
    std::cout << "[   fuzz   ] " << label_ << ": " << attempts_ << " attempts, " << accepted_
              << " accepted, " << rejected_ << " rejected with featurebooster::Error, " << failures_
              << " failures (" << seconds << " s)\n";
  }

  int accepted() const { return accepted_; }
  int rejected() const { return rejected_; }

 private:
  void load(const std::string& what) {
    ++attempts_;
    bool model_loaded = false;
    try {
      const fb::LoadedModel m = fb::load_model(path_, config_);
      model_loaded = true;
    } catch (const fb::Error&) {
    } catch (const std::exception& e) {
      fail(what, "load_model", typeid(e).name(), e.what());
    } catch (...) {
      fail(what, "load_model", "?", "a non-std exception");
    }
    bool booster_loaded = false;
    try {
      const fb::Booster booster = fb::Booster::load(path_, config_);
      booster_loaded = true;
      // What loads must run: shapes and data sizes agree.
      const fb::ModelConfig& c = booster.config();
      const fb::RowMatrixXf geometry = fb::RowMatrixXf::Constant(5, c.keypoint_dim, 0.25F);
      const fb::RowMatrixXf descriptors = fb::RowMatrixXf::Constant(5, c.descriptor_dim, 0.125F);
      const fb::RowMatrixXf out = booster.boost(geometry, descriptors);
      if (out.rows() != 5 || out.cols() != c.output_dim) {
        fail(what, "boost", "", "output has the wrong size");
      }
    } catch (const fb::Error& e) {
      // Finite weights that overflow are refused by the boost's output check: a rejection.
      const bool overflow =
          std::string(e.what()).find("produced NaN or infinite") != std::string::npos;
      if (booster_loaded && !overflow)
        fail(what, "boost after a successful load", "Error", e.what());
      if (overflow) booster_loaded = false;
    } catch (const std::exception& e) {
      fail(what, "Booster::load", typeid(e).name(), e.what());
    } catch (...) {
      fail(what, "Booster::load", "?", "a non-std exception");
    }
    if (booster_loaded && !model_loaded) {
      fail(what, "consistency", "", "Booster::load accepted what load_model refused");
    }
    (booster_loaded ? accepted_ : rejected_)++;
  }

  void fail(const std::string& what, const char* stage, const std::string& type,
            const std::string& message) {
    ++failures_;
    if (failures_ > kMaxReportedFailures) return;
    const std::string keep =
        fbtest::temp_dir("fuzz_failures_" + label_ + "_" + std::to_string(failures_)) +
        "/input.bin";
    fbtest::write_bytes(keep, current_);
    ADD_FAILURE() << label_ << ", " << what << ": " << stage << " threw " << type << " (" << message
                  << ") instead of featurebooster::Error; input kept in " << keep;
  }

  void restore() {
    fbtest::write_bytes(path_, original_);
    current_ = original_;
  }

  // Writes the changed bytes into the file, or with `undo` puts the original ones back.
  void patch(const std::vector<std::pair<std::size_t, char>>& changes, bool undo) {
    std::fstream out(path_, std::ios::in | std::ios::out | std::ios::binary);
    for (const auto& [pos, value] : changes) {
      current_[pos] = undo ? original_[pos] : value;
      out.seekp(static_cast<std::streamoff>(pos));
      out.put(current_[pos]);
    }
    out.close();
    ASSERT_FALSE(out.fail()) << "cannot patch " << path_;
  }

  std::string label_;
  std::string path_;
  std::string config_;
  const std::string& original_;
  std::string current_;  // what the file holds
  int attempts_ = 0;
  int accepted_ = 0;
  int rejected_ = 0;
  int failures_ = 0;
};

// Every truncation, then `mutations` inputs with 1 to 8 bytes changed, positions drawn from
// `regions` by weight.
void fuzz(Fuzzer& fuzzer, const std::string& original, const std::vector<Region>& regions,
          std::size_t grid_steps, int mutations, std::mt19937& rng) {
  const auto start = std::chrono::steady_clock::now();
  fuzzer.attempt_unmodified();
  EXPECT_EQ(fuzzer.accepted(), 1) << "the unmodified file must load";

  const std::vector<std::size_t> lengths = truncation_lengths(original.size(), grid_steps);
  for (auto it = lengths.rbegin(); it != lengths.rend(); ++it) fuzzer.attempt_truncated(*it);

  std::vector<double> weights;
  for (const Region& r : regions) weights.push_back(r.end > r.begin ? r.weight : 0.0);
  std::discrete_distribution<std::size_t> pick_region(weights.begin(), weights.end());
  std::uniform_int_distribution<int> pick_count(1, 8);
  std::uniform_int_distribution<int> pick_flip(1, 255);
  std::uniform_int_distribution<int> pick_kind(0, 9);
  const char interesting[] = {'\0', '\xff', '\x7f', '\x80', '0', '9', '"', '}', '\n', '.'};
  std::vector<std::pair<std::size_t, char>> changes;
  for (int m = 0; m < mutations; ++m) {
    changes.clear();
    std::string what = "mutation " + std::to_string(m) + ":";
    const int count = pick_count(rng);
    // Changes cluster within one region (one field, one opcode), as real damage does.
    const Region& region = regions[pick_region(rng)];
    for (int i = 0; i < count; ++i) {
      std::uniform_int_distribution<std::size_t> pick_pos(region.begin, region.end - 1);
      const std::size_t pos = pick_pos(rng);
      char now = original[pos];  // this byte as earlier changes of this input left it
      for (const auto& [p, v] : changes) now = p == pos ? v : now;
      char value = 0;
      if (pick_kind(rng) < 3) {
        value =
            interesting[std::uniform_int_distribution<std::size_t>(0, sizeof interesting - 1)(rng)];
      } else {
        value = static_cast<char>(static_cast<unsigned char>(now) ^ pick_flip(rng));
      }
      changes.emplace_back(pos, value);
      what += " @" + std::to_string(pos);
    }
    fuzzer.attempt_mutated(changes, what);
  }
  const std::chrono::duration<double> elapsed = std::chrono::steady_clock::now() - start;
  fuzzer.report(elapsed.count());
  EXPECT_GT(fuzzer.rejected(), 0) << "the fuzzer never produced a refused input";
}

// Every attempt allocates and frees a few copies of the file. By default glibc hands that
// memory back to the kernel each time and faults it in again, which on some virtual machines
// costs more than the loading itself; keep it (sanitizer builds bring their own allocator).
void keep_freed_memory() {
#if defined(__GLIBC__) && defined(M_TRIM_THRESHOLD) && defined(M_MMAP_THRESHOLD)
  mallopt(M_MMAP_THRESHOLD, 32 << 20);  // the largest value glibc accepts
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
#endif
}

fb::ModelConfig small_config() {
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.attentional_layers = 1;
  c.check();
  return c;
}

}  // namespace

TEST(FuzzLoaders, Safetensors) {
  keep_freed_memory();
  const fb::ModelConfig config = small_config();
  const std::string dir = fbtest::temp_dir("fuzz_safetensors");
  const std::string reference = dir + "/reference.safetensors";
  fb::save_model(reference, config, fb::random_weights(config, 1));
  const std::string original = fbtest::read_bytes(reference);
  std::mt19937 rng(kSeed);
  Fuzzer fuzzer("safetensors", dir + "/fuzzed.safetensors", "", original);
  fuzz(fuzzer, original, safetensors_regions(original), 200, mutation_count(1500), rng);
}

TEST(FuzzLoaders, HandMadeTorchCheckpoint) {
  keep_freed_memory();
  const fb::ModelConfig config = small_config();
  const std::string dir = fbtest::temp_dir("fuzz_pth");
  // Not a registry model: its configuration comes from a JSON file.
  const std::string config_path = dir + "/small.json";
  fbtest::write_bytes(config_path, config.to_json().dump());
  const std::string original = fbtest::make_torch_checkpoint(fb::random_weights(config, 2));
  std::mt19937 rng(kSeed + 1);
  Fuzzer fuzzer("hand-made .pth", dir + "/weights.pth", config_path, original);
  fuzz(fuzzer, original, zip_regions(original), 200, mutation_count(1500), rng);
}

TEST(FuzzLoaders, OfficialTorchCheckpoint) {
  const std::string relative = "weights/featurebooster-official/SIFT+Boost-F.pth";
  FB_REQUIRE_SHARED(relative);
  keep_freed_memory();
  const std::string original = fbtest::read_bytes(fbtest::shared_dir() + "/" + relative);
  const std::string dir = fbtest::temp_dir("fuzz_official");
  std::mt19937 rng(kSeed + 2);
  Fuzzer fuzzer("official SIFT+Boost-F.pth", dir + "/SIFT+Boost-F.pth", "SIFT+Boost-F", original);
  fuzz(fuzzer, original, zip_regions(original), 60, mutation_count(400), rng);
}
