#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <vector>

#include "featurebooster/types.hpp"
#include "featurebooster/weights.hpp"

namespace fbtest {

// ../shared beside the project root (data, the authors' checkpoints, golden outputs).
std::string shared_dir();
// Skips the calling test with a clear reason when ../shared (or `relative` in it) is absent.
#define FB_REQUIRE_SHARED(relative)                                                            \
  do {                                                                                         \
    if (!fbtest::shared_has(relative)) {                                                       \
      GTEST_SKIP() << "../shared/" << (relative) << " is absent: reference data test skipped"; \
    }                                                                                          \
  } while (0)
bool shared_has(const std::string& relative);

// Random matrices with a fixed seed: normal N(0, scale^2) and uniform in [-1, 1].
featurebooster::RowMatrixXf gaussian_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed,
                                            float scale);
featurebooster::RowMatrixXf uniform_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed);
// The fraction of entries of two same-shaped matrices on the same side of zero (1 when empty):
// the bits a binary output would keep.
double sign_agreement(const featurebooster::RowMatrixXf& a, const featurebooster::RowMatrixXf& b);

// A fresh empty directory under the build tree's temporary folder.
std::string temp_dir(const std::string& name);

// NumPy .npy arrays (C order, little-endian float32 or uint8), from a file or from bytes.
struct NpyArray {
  std::vector<std::int64_t> shape;
  std::string dtype;  // "<f4" or "|u1"
  std::vector<unsigned char> raw;
  featurebooster::RowMatrixXf as_float() const;
  featurebooster::RowMatrixXu8 as_uint8() const;
};
NpyArray parse_npy(const std::vector<unsigned char>& bytes, const std::string& label);
NpyArray read_npy(const std::string& path);
// One array of an .npz archive (a zip of .npy files).
NpyArray read_npz_array(const std::string& npz_path, const std::string& name);

// A minimal zip writer (stored entries), to build torch-style checkpoints in tests.
std::string make_zip(const std::vector<std::pair<std::string, std::string>>& entries);

// A torch.save-style checkpoint of float32 tensors, pickled by hand with the opcodes torch
// uses; `pickle_override` replaces the pickle to test what the reader refuses.
std::string make_torch_checkpoint(const featurebooster::TensorMap& tensors,
                                  const std::string& pickle_override = "");
std::string pickle_state_dict(const featurebooster::TensorMap& tensors);

void write_bytes(const std::string& path, const std::string& bytes);
std::string read_bytes(const std::string& path);

// Runs a shell command, returning its exit status and combined output.
struct CommandResult {
  int status = -1;
  std::string output;
};
CommandResult run_command(const std::string& command);
std::string colmap_boost_path();

}  // namespace fbtest
