#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <functional>
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

#include "featurebooster/core/types.hpp"
#include "featurebooster/core/weights.hpp"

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

// The message of the featurebooster::Error that `f` throws; a test failure (naming the type of
// what was thrown) when it throws nothing or something else (std::bad_alloc, a JSON library
// exception, ...).
std::string error_of(const std::function<void()>& f);
// Success when `text` contains `needle`; the failure message shows both.
::testing::AssertionResult contains(const std::string& text, const std::string& needle);

// Appends `v` as `width` little-endian bytes: the integers of zip, pickle and safetensors.
void put_le(std::string& s, std::uint64_t v, int width);

// One entry of a zip written by make_zip.
struct ZipEntry {
  std::string name;
  std::string data;  // the uncompressed bytes
  // Deflated (method 8) rather than stored: zip bombs and torch's own compressed archives.
  bool deflate = false;
  // Index of an earlier entry whose local header and data this one reuses (its `data` and
  // `deflate` are then ignored): entries sharing bytes, as a crafted archive may.
  int alias_of = -1;
};
// A zip writer, to build torch-style checkpoints and crafted archives in tests.
std::string make_zip(const std::vector<ZipEntry>& entries);
// The same with stored entries only, given as (name, data) pairs.
std::string make_zip(const std::vector<std::pair<std::string, std::string>>& entries);
// For braced lists, make_zip({{"name", "data"}, ...}), which would otherwise match both
// overloads above.
inline std::string make_zip(std::initializer_list<ZipEntry> entries) {
  return make_zip(std::vector<ZipEntry>(entries));
}

// Pickle pieces (protocol 2), written the way torch.save writes them: a BINUNICODE string and
// an integer (BININT, or LONG1 outside the int32 range).
void pickle_unicode(std::string& p, const std::string& s);
void pickle_int(std::string& p, std::int64_t v);
// A tensor as a view of a storage: what _rebuild_tensor_v2 receives.
struct PickleView {
  std::string name;
  std::string storage_key;
  std::int64_t storage_numel = 0;
  std::int64_t offset = 0;
  std::vector<std::int64_t> shape;
  std::vector<std::int64_t> stride;
};
// A state_dict pickle (an OrderedDict of float tensors) of `views`.
std::string pickle_views(const std::vector<PickleView>& views);

// A torch.save-style checkpoint of float32 tensors, pickled by hand with the opcodes torch
// uses; `pickle_override` replaces the pickle to test what the reader refuses.
std::string make_torch_checkpoint(const featurebooster::TensorMap& tensors,
                                  const std::string& pickle_override = "");
std::string pickle_state_dict(const featurebooster::TensorMap& tensors);

// A safetensors file from a literal header text (the header length is written for it).
std::string safetensors_bytes(const std::string& header, const std::string& data);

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
