#include "data_bundle.hpp"

#include <zlib.h>

#include <array>
#include <cstdint>
#include <cstring>
#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <limits>
#include <map>

namespace featurebooster::train {
namespace {

namespace fs = std::filesystem;

// Layout (little-endian, inside one gzip stream): the magic, a JSON header, the views, then the
// four sets of pairs, each pair naming its two views by index.
constexpr std::array<char, 8> kMagic = {'F', 'B', 'T', 'D', 'A', 'T', 'A', '1'};
constexpr int kFormatVersion = 1;
// Bounds on the counts a header may give: far above any real bundle.
constexpr std::uint64_t kMaxCount = 1ULL << 24;
constexpr std::uint64_t kMaxRows = 1ULL << 22;
constexpr std::uint64_t kMaxColumns = 4096;
// Deflate expands at most about 1032 times: a corrupt count asking for more than that of the
// file's size is refused before anything is allocated for it.
constexpr std::uint64_t kMaxExpansion = 1100;

class GzWriter {
 public:
  explicit GzWriter(const std::string& path) : path_(path), file_(gzopen(path.c_str(), "wb6")) {
    if (file_ == nullptr) throw Error("cannot write '" + path + "'");
  }
  GzWriter(const GzWriter&) = delete;
  GzWriter& operator=(const GzWriter&) = delete;
  ~GzWriter() {
    if (file_ != nullptr) gzclose(file_);
  }
  void bytes(const void* data, std::size_t size) {
    const auto* p = static_cast<const char*>(data);
    while (size > 0) {
      const auto chunk = static_cast<unsigned>(std::min<std::size_t>(size, 1U << 30));
      if (gzwrite(file_, p, chunk) != static_cast<int>(chunk))
        throw Error("cannot write '" + path_ + "' (disk full?)");
      p += chunk;
      size -= chunk;
    }
  }
  void u64(std::uint64_t v) { bytes(&v, sizeof v); }
  void close() {
    gzFile f = file_;
    file_ = nullptr;
    if (gzclose(f) != Z_OK) throw Error("cannot finish '" + path_ + "' (disk full?)");
  }

 private:
  std::string path_;
  gzFile file_;
};

class GzReader {
 public:
  explicit GzReader(const std::string& path) : path_(path) {
    std::error_code error;
    const std::uintmax_t size = fs::file_size(path, error);
    if (!error) file_ = gzopen(path.c_str(), "rb");
    if (file_ == nullptr) throw Error("cannot read data bundle '" + path + "'");
    budget_ = size * kMaxExpansion + 4096;
  }
  GzReader(const GzReader&) = delete;
  GzReader& operator=(const GzReader&) = delete;
  ~GzReader() { gzclose(file_); }
  void bytes(void* data, std::size_t size) {
    auto* p = static_cast<char*>(data);
    while (size > 0) {
      const auto chunk = static_cast<unsigned>(std::min<std::size_t>(size, 1U << 30));
      const int got = gzread(file_, p, chunk);
      if (got < 0) fail("is corrupt");
      if (got == 0) fail("is truncated");
      p += got;
      size -= static_cast<std::size_t>(got);
    }
  }
  std::uint64_t u64(std::uint64_t most, const char* what) {
    std::uint64_t v = 0;
    bytes(&v, sizeof v);
    if (v > most) fail("is corrupt (" + std::string(what) + " " + std::to_string(v) + ")");
    return v;
  }
  // Reserves `size` bytes of the stream's possible content for what is about to be read.
  void claim(std::uint64_t size) {
    if (size > budget_) fail("is truncated or corrupt (it asks for more data than it can hold)");
    budget_ -= size;
  }
  // The stream must end here, and its checksum hold.
  void expect_end() {
    char extra = 0;
    const int got = gzread(file_, &extra, 1);
    if (got < 0) fail("is corrupt");
    if (got > 0) fail("has data after its last pair");
  }
  [[noreturn]] void fail(const std::string& what) const {
    throw Error("data bundle '" + path_ + "' " + what);
  }

 private:
  std::string path_;
  gzFile file_ = nullptr;
  std::uint64_t budget_ = 0;
};

void write_tensor(GzWriter& out, const torch::Tensor& t, std::size_t element_size) {
  const torch::Tensor c = t.contiguous();
  out.bytes(c.data_ptr(), static_cast<std::size_t>(c.numel()) * element_size);
}

torch::Tensor read_tensor(GzReader& in, std::int64_t rows, std::int64_t cols,
                          torch::ScalarType type) {
  in.claim(static_cast<std::uint64_t>(rows) * static_cast<std::uint64_t>(cols) *
           c10::elementSize(type));
  torch::Tensor t = torch::empty({rows, cols}, type);
  in.bytes(t.data_ptr(), static_cast<std::size_t>(t.numel()) * t.element_size());
  return t;
}

struct ViewIndex {
  std::vector<const View*> views;
  std::map<const void*, std::uint64_t> by_tensor;  // views shared by pairs are written once
  std::uint64_t of(const View& v) {
    const auto [it, added] = by_tensor.emplace(v.geometry.data_ptr(), views.size());
    if (added) views.push_back(&v);
    return it->second;
  }
};

const std::array<const char*, 4> kSetNames = {"train", "validation", "real_train",
                                              "real_validation"};

}  // namespace

std::uintmax_t write_data_bundle(const std::string& path, const TrainingData& data,
                                 const ModelConfig& c) {
  const std::array<const std::vector<Pair>*, 4> sets = {&data.train, &data.validation,
                                                        &data.real.train, &data.real.validation};
  ViewIndex index;
  std::array<std::vector<std::array<std::uint64_t, 2>>, 4> pair_views;
  for (std::size_t s = 0; s < sets.size(); ++s) {
    for (const Pair& p : *sets[s]) pair_views[s].push_back({index.of(p.first), index.of(p.second)});
  }
  nlohmann::json header = {{"format_version", kFormatVersion},
                           {"feature", c.feature},
                           {"made_with", data.made_with},
                           {"views", index.views.size()}};
  for (std::size_t s = 0; s < sets.size(); ++s) header["pairs"][kSetNames[s]] = sets[s]->size();
  const std::string text = header.dump();
  const std::string scratch = path + ".tmp";
  try {
    GzWriter out(scratch);
    out.bytes(kMagic.data(), kMagic.size());
    out.u64(text.size());
    out.bytes(text.data(), text.size());
    out.u64(index.views.size());
    for (const View* v : index.views) {
      out.u64(static_cast<std::uint64_t>(v->geometry.size(0)));
      out.u64(static_cast<std::uint64_t>(v->geometry.size(1)));
      out.u64(static_cast<std::uint64_t>(v->raw_descriptors.size(1)));
      write_tensor(out, v->geometry, sizeof(float));
      out.bytes(v->keypoints.data(), static_cast<std::size_t>(v->keypoints.size()) * sizeof(float));
      write_tensor(out, v->raw_descriptors, 1);
    }
    for (std::size_t s = 0; s < sets.size(); ++s) {
      out.u64(sets[s]->size());
      for (std::size_t k = 0; k < sets[s]->size(); ++k) {
        const Pair& p = (*sets[s])[k];
        out.u64(pair_views[s][k][0]);
        out.u64(pair_views[s][k][1]);
        out.bytes(p.homography.data(), 9 * sizeof(double));
        const std::uint8_t real = p.real() ? 1 : 0;
        out.bytes(&real, 1);
        if (!p.real()) continue;
        write_tensor(out, p.labels, 1);
        std::vector<std::uint8_t> known(p.first_known.begin(), p.first_known.end());
        out.u64(known.size());
        out.bytes(known.data(), known.size());
      }
    }
    out.close();
    fs::rename(scratch, path);
  } catch (...) {
    std::error_code ignored;
    fs::remove(scratch, ignored);
    throw;
  }
  return fs::file_size(path);
}

TrainingData read_data_bundle(const std::string& path, const ModelConfig& c) {
  GzReader in(path);
  std::array<char, 8> magic{};
  in.bytes(magic.data(), magic.size());
  if (magic != kMagic) in.fail("is not a featurebooster_train data bundle");
  const std::uint64_t length = in.u64(1U << 26, "header length");
  in.claim(length);
  std::string text(length, '\0');
  in.bytes(text.data(), text.size());
  const nlohmann::json header = nlohmann::json::parse(text, nullptr, false);
  if (header.is_discarded() || !header.is_object()) in.fail("has a corrupt header");
  if (header.value("format_version", 0) != kFormatVersion)
    in.fail("has format version " + header.value("format_version", nlohmann::json()).dump() +
            "; this trainer reads " + std::to_string(kFormatVersion));
  const std::string feature = header.value("feature", "");
  if (feature != c.feature)
    in.fail("holds " + feature + " features, but '" + c.name + "' boosts " + c.feature);
  TrainingData data;
  data.made_with = header.value("made_with", nlohmann::json::object());

  const std::uint64_t view_count = in.u64(kMaxCount, "view count");
  in.claim(view_count * 3 * sizeof(std::uint64_t));
  std::vector<View> views(view_count);
  for (View& v : views) {
    const auto rows = static_cast<std::int64_t>(in.u64(kMaxRows, "keypoint count"));
    const auto geometry_cols = static_cast<std::int64_t>(in.u64(kMaxColumns, "geometry width"));
    const auto raw_cols = static_cast<std::int64_t>(in.u64(kMaxColumns, "descriptor width"));
    const torch::Tensor geometry = read_tensor(in, rows, geometry_cols, torch::kFloat32);
    in.claim(static_cast<std::uint64_t>(rows) * 2 * sizeof(float));
    RowMatrixXf keypoints(rows, 2);
    in.bytes(keypoints.data(), static_cast<std::size_t>(keypoints.size()) * sizeof(float));
    const torch::Tensor raw = read_tensor(in, rows, raw_cols, torch::kUInt8);
    v = feature_view(
        Eigen::Map<const RowMatrixXf>(geometry.data_ptr<float>(), rows, geometry_cols), keypoints,
        Eigen::Map<const RowMatrixXu8>(raw.data_ptr<std::uint8_t>(), rows, raw_cols), c);
  }
  std::array<std::vector<Pair>*, 4> sets = {&data.train, &data.validation, &data.real.train,
                                            &data.real.validation};
  for (std::vector<Pair>* set : sets) {
    const std::uint64_t pair_count = in.u64(kMaxCount, "pair count");
    if (pair_count > 0 && views.empty()) in.fail("is corrupt (pairs without views)");
    in.claim(pair_count * (2 * sizeof(std::uint64_t) + 9 * sizeof(double) + 1));
    set->resize(pair_count);
    for (Pair& p : *set) {
      const std::uint64_t first = in.u64(views.size() - 1, "view index");
      const std::uint64_t second = in.u64(views.size() - 1, "view index");
      p.first = views[first];
      p.second = views[second];
      in.bytes(p.homography.data(), 9 * sizeof(double));
      std::uint8_t real = 0;
      in.bytes(&real, 1);
      if (real > 1) in.fail("is corrupt (pair kind)");
      if (real == 0) continue;
      p.labels = read_tensor(in, p.first.keypoints.rows(), p.second.keypoints.rows(), torch::kInt8);
      const std::uint64_t known = in.u64(kMaxRows, "depth flag count");
      if (known != static_cast<std::uint64_t>(p.first.keypoints.rows()))
        in.fail("is corrupt (depth flags of " + std::to_string(known) + " keypoints)");
      in.claim(known);
      std::vector<std::uint8_t> flags(known);
      in.bytes(flags.data(), flags.size());
      p.first_known.assign(flags.begin(), flags.end());
    }
  }
  in.expect_end();
  return data;
}

}  // namespace featurebooster::train
