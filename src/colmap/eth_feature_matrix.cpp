#include "featurebooster/colmap/eth_feature_matrix.hpp"

#include <cstdint>
#include <cstring>

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/recipes.hpp"
#include "file_io.hpp"

namespace featurebooster {

void write_feature_matrix(const std::string& path, const RowMatrixXf& m) {
  const auto rows = static_cast<std::int32_t>(m.rows());
  const auto cols = static_cast<std::int32_t>(m.cols());
  std::string bytes(8 + static_cast<std::size_t>(m.size()) * 4, '\0');
  std::memcpy(bytes.data(), &rows, 4);
  std::memcpy(bytes.data() + 4, &cols, 4);
  if (m.size() > 0) std::memcpy(bytes.data() + 8, m.data(), static_cast<std::size_t>(m.size()) * 4);
  detail::write_file_atomically(path, bytes);
}

RowMatrixXf read_feature_matrix(const std::string& path) {
  const std::vector<unsigned char> bytes = detail::read_file_bytes(path);
  if (bytes.size() < 8) throw Error(path + ": truncated feature file (no header)");
  std::int32_t rows = 0;
  std::int32_t cols = 0;
  std::memcpy(&rows, bytes.data(), 4);
  std::memcpy(&cols, bytes.data() + 4, 4);
  if (rows < 0 || cols < 0 ||
      static_cast<std::uint64_t>(rows) * static_cast<std::uint64_t>(cols) * 4 != bytes.size() - 8) {
    throw Error(path + ": header says " + std::to_string(rows) + " x " + std::to_string(cols) +
                " floats but the file holds " + std::to_string(bytes.size() - 8) + " data bytes");
  }
  RowMatrixXf m(rows, cols);
  if (m.size() > 0) std::memcpy(m.data(), bytes.data() + 8, static_cast<std::size_t>(m.size()) * 4);
  return m;
}

RowMatrixXf bits_to_float_columns(const RowMatrixXu8& packed) {
  return ((unpack_bits_pm1(packed).array() + 1.0F) * 0.5F).matrix();
}

}  // namespace featurebooster
