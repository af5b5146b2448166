#include "zip_archive.hpp"

#include <zlib.h>

#include <algorithm>
#include <limits>

#include "featurebooster/core/error.hpp"

namespace featurebooster::detail {
namespace {

constexpr std::uint32_t kEndOfCentralDirectory = 0x06054b50;
constexpr std::uint32_t kCentralHeader = 0x02014b50;
constexpr std::uint32_t kLocalHeader = 0x04034b50;
constexpr std::uint16_t kZip64Extra = 0x0001;
constexpr std::uint64_t kMaxEntrySize = std::uint64_t{1} << 36;  // 64 GiB: refuse absurd sizes

class Cursor {
 public:
  Cursor(const std::vector<unsigned char>& bytes, const std::string& label)
      : bytes_(bytes), label_(label) {}

  std::uint64_t le(std::uint64_t offset, int width) const {
    need(offset, static_cast<std::uint64_t>(width));
    std::uint64_t v = 0;
    for (int i = width - 1; i >= 0; --i) v = (v << 8) | bytes_[offset + static_cast<unsigned>(i)];
    return v;
  }
  void need(std::uint64_t offset, std::uint64_t length) const {
    if (offset > bytes_.size() || length > bytes_.size() - offset) {
      throw Error(label_ + ": truncated or corrupt zip (needs " + std::to_string(length) +
                  " bytes at offset " + std::to_string(offset) + ", file has " +
                  std::to_string(bytes_.size()) + ")");
    }
  }

 private:
  const std::vector<unsigned char>& bytes_;
  const std::string& label_;
};

}  // namespace

ZipArchive::ZipArchive(std::vector<unsigned char> bytes, std::string label)
    : bytes_(std::move(bytes)), label_(std::move(label)) {
  parse_central_directory();
}

void ZipArchive::parse_central_directory() {
  const Cursor c(bytes_, label_);
  if (bytes_.size() < 22) throw Error(label_ + ": not a zip archive (too short)");
  // The end record sits in the last 22 + 65535 bytes (it may carry a comment).
  std::uint64_t eocd = std::numeric_limits<std::uint64_t>::max();
  const std::uint64_t lowest = bytes_.size() > 22 + 65535 ? bytes_.size() - 22 - 65535 : 0;
  for (std::uint64_t pos = bytes_.size() - 22;; --pos) {
    if (c.le(pos, 4) == kEndOfCentralDirectory) {
      eocd = pos;
      break;
    }
    if (pos == lowest) break;
  }
  if (eocd == std::numeric_limits<std::uint64_t>::max()) {
    throw Error(label_ + ": not a zip archive (no end-of-central-directory record)");
  }
  const std::uint64_t count = c.le(eocd + 10, 2);
  std::uint64_t offset = c.le(eocd + 16, 4);
  if (count == 0xFFFF || offset == 0xFFFFFFFF) {
    throw Error(label_ + ": ZIP64 central directories are not supported");
  }
  for (std::uint64_t i = 0; i < count; ++i) {
    if (c.le(offset, 4) != kCentralHeader) {
      throw Error(label_ + ": corrupt zip central directory at offset " + std::to_string(offset));
    }
    Entry e;
    e.method = static_cast<std::uint16_t>(c.le(offset + 10, 2));
    e.crc = static_cast<std::uint32_t>(c.le(offset + 16, 4));
    e.compressed_size = c.le(offset + 20, 4);
    e.size = c.le(offset + 24, 4);
    const std::uint64_t name_len = c.le(offset + 28, 2);
    const std::uint64_t extra_len = c.le(offset + 30, 2);
    const std::uint64_t comment_len = c.le(offset + 32, 2);
    e.local_header_offset = c.le(offset + 42, 4);
    c.need(offset + 46, name_len + extra_len);
    e.name.assign(reinterpret_cast<const char*>(&bytes_[offset + 46]), name_len);
    // ZIP64: 0xFFFFFFFF fields are replaced, in order, by 8-byte values in extra field 0x0001.
    std::uint64_t extra = offset + 46 + name_len;
    const std::uint64_t extra_end = extra + extra_len;
    while (extra + 4 <= extra_end) {
      const std::uint64_t id = c.le(extra, 2);
      const std::uint64_t len = c.le(extra + 2, 2);
      if (id == kZip64Extra) {
        std::uint64_t field = extra + 4;
        for (std::uint64_t* value : {&e.size, &e.compressed_size, &e.local_header_offset}) {
          if (*value == 0xFFFFFFFF && field + 8 <= extra + 4 + len) {
            *value = c.le(field, 8);
            field += 8;
          }
        }
      }
      extra += 4 + len;
    }
    if (e.size > kMaxEntrySize || e.compressed_size > kMaxEntrySize) {
      throw Error(label_ + ": zip entry '" + e.name + "' claims an impossible size");
    }
    entries_.push_back(std::move(e));
    offset += 46 + name_len + extra_len + comment_len;
  }
  // Every entry owns its bytes (a local header, then its data). Entries pointing at the same
  // bytes would let a small file inflate into many large entries (an overlapping zip bomb).
  std::vector<const Entry*> by_offset;
  for (const auto& e : entries_) by_offset.push_back(&e);
  std::sort(by_offset.begin(), by_offset.end(), [](const Entry* a, const Entry* b) {
    return a->local_header_offset < b->local_header_offset;
  });
  for (std::size_t i = 1; i < by_offset.size(); ++i) {
    const Entry& before = *by_offset[i - 1];
    if (by_offset[i]->local_header_offset <
        before.local_header_offset + 30 + before.compressed_size) {
      throw Error(label_ + ": zip entries '" + before.name + "' and '" + by_offset[i]->name +
                  "' overlap (corrupt archive or zip bomb)");
    }
  }
}

std::vector<std::string> ZipArchive::names() const {
  std::vector<std::string> out;
  out.reserve(entries_.size());
  for (const auto& e : entries_) out.push_back(e.name);
  return out;
}

bool ZipArchive::contains(const std::string& name) const {
  return std::any_of(entries_.begin(), entries_.end(),
                     [&](const Entry& e) { return e.name == name; });
}

const ZipArchive::Entry& ZipArchive::find(const std::string& name) const {
  for (const auto& e : entries_) {
    if (e.name == name) return e;
  }
  throw Error(label_ + ": zip entry '" + name + "' is missing");
}

std::vector<unsigned char> ZipArchive::read(const std::string& name) const {
  const Entry& e = find(name);
  const Cursor c(bytes_, label_);
  if (c.le(e.local_header_offset, 4) != kLocalHeader) {
    throw Error(label_ + ": corrupt zip local header for '" + name + "' at offset " +
                std::to_string(e.local_header_offset));
  }
  const std::uint64_t data = e.local_header_offset + 30 + c.le(e.local_header_offset + 26, 2) +
                             c.le(e.local_header_offset + 28, 2);
  c.need(data, e.compressed_size);
  const unsigned char* src = bytes_.data() + data;
  std::vector<unsigned char> out;
  if (e.method == 0) {
    if (e.compressed_size != e.size) {
      throw Error(label_ + ": stored zip entry '" + name + "' has inconsistent sizes");
    }
    out.assign(src, src + e.size);
  } else if (e.method == 8) {
    if (e.size > std::numeric_limits<uInt>::max() ||
        e.compressed_size > std::numeric_limits<uInt>::max()) {
      throw Error(label_ + ": deflated zip entry '" + name + "' is too large");
    }
    // Deflate expands at most about 1032:1; a larger claim is corrupt, and must not make a tiny
    // file allocate gigabytes.
    if (e.size > e.compressed_size * 1032 + 1024) {
      throw Error(label_ + ": zip entry '" + name + "' claims an impossible uncompressed size");
    }
    out.resize(e.size);
    z_stream zs{};
    if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) throw Error("zlib initialisation failed");
    zs.next_in = const_cast<unsigned char*>(src);
    zs.avail_in = static_cast<uInt>(e.compressed_size);
    zs.next_out = out.data();
    zs.avail_out = static_cast<uInt>(out.size());
    const int rc = inflate(&zs, Z_FINISH);
    const bool complete = rc == Z_STREAM_END && zs.total_out == e.size;
    inflateEnd(&zs);
    if (!complete) throw Error(label_ + ": zip entry '" + name + "' does not inflate cleanly");
  } else {
    throw Error(label_ + ": zip entry '" + name + "' uses unsupported compression method " +
                std::to_string(e.method));
  }
  const auto crc =
      static_cast<std::uint32_t>(crc32_z(crc32(0L, Z_NULL, 0), out.data(), out.size()));
  if (crc != e.crc) throw Error(label_ + ": zip entry '" + name + "' fails its CRC check");
  return out;
}

}  // namespace featurebooster::detail
