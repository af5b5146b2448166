#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace featurebooster::detail {

// A read-only zip archive held in memory: what torch.save and numpy.savez write. Stored and
// deflated entries, ZIP64 sizes; every offset is bounds-checked and every CRC verified.
class ZipArchive {
 public:
  ZipArchive(std::vector<unsigned char> bytes, std::string label);

  std::vector<std::string> names() const;
  bool contains(const std::string& name) const;
  std::vector<unsigned char> read(const std::string& name) const;

 private:
  struct Entry {
    std::string name;
    std::uint16_t method = 0;
    std::uint32_t crc = 0;
    std::uint64_t compressed_size = 0;
    std::uint64_t size = 0;
    std::uint64_t local_header_offset = 0;
  };
  const Entry& find(const std::string& name) const;
  void parse_central_directory();

  std::vector<unsigned char> bytes_;
  std::string label_;
  std::vector<Entry> entries_;
};

}  // namespace featurebooster::detail
