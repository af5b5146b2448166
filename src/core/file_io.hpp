#pragma once

#include <string>
#include <vector>

namespace featurebooster::detail {

// Whole file into memory; throws Error naming the path when it cannot be read.
std::vector<unsigned char> read_file_bytes(const std::string& path);

// Writes `bytes` to a temporary file beside `path`, then renames it over `path`, so a failed
// or interrupted write never leaves a half-written file.
void write_file_atomically(const std::string& path, const std::string& bytes);

bool file_exists(const std::string& path);

}  // namespace featurebooster::detail
