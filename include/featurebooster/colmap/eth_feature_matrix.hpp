#pragma once

#include <string>

#include "featurebooster/core/types.hpp"

namespace featurebooster {

// The ETH local-feature benchmark's matrix files: <int32 rows><int32 cols>, then rows x cols
// float32, row-major, little-endian. Writes are atomic.
void write_feature_matrix(const std::string& path, const RowMatrixXf& m);
RowMatrixXf read_feature_matrix(const std::string& path);

// Binary descriptors as that layout stores them: one float column per bit, 0.0 or 1.0, bit k
// of byte j in column 8j + k.
RowMatrixXf bits_to_float_columns(const RowMatrixXu8& packed);

}  // namespace featurebooster
