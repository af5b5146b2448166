#include "test_support.hpp"

#include <sys/wait.h>
#include <zlib.h>

#include <array>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <typeinfo>

#include "featurebooster/core/error.hpp"
#include "file_io.hpp"
#include "zip_archive.hpp"

namespace fbtest {

namespace fs = std::filesystem;
using featurebooster::Error;

std::string shared_dir() { return FEATUREBOOSTER_SHARED_DIR; }

bool shared_has(const std::string& relative) {
  return fs::exists(fs::path(shared_dir()) / relative);
}

namespace {
template <typename Distribution>
featurebooster::RowMatrixXf random_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed,
                                          Distribution dist) {
  std::mt19937 rng(seed);
  featurebooster::RowMatrixXf m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = dist(rng);
  return m;
}
}  // namespace

featurebooster::RowMatrixXf gaussian_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed,
                                            float scale) {
  return random_matrix(rows, cols, seed, std::normal_distribution<float>(0.0F, scale));
}

featurebooster::RowMatrixXf uniform_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed) {
  return random_matrix(rows, cols, seed, std::uniform_real_distribution<float>(-1.0F, 1.0F));
}

double sign_agreement(const featurebooster::RowMatrixXf& a, const featurebooster::RowMatrixXf& b) {
  if (a.size() == 0) return 1.0;
  return static_cast<double>(((a.array() >= 0.0F) == (b.array() >= 0.0F)).count()) /
         static_cast<double>(a.size());
}

std::string temp_dir(const std::string& name) {
  const fs::path dir = fs::path(FEATUREBOOSTER_TEST_TMP) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

featurebooster::RowMatrixXf NpyArray::as_float() const {
  if (dtype != "<f4" || shape.size() != 2) throw Error("npy: expected a 2-D <f4 array");
  featurebooster::RowMatrixXf m(shape[0], shape[1]);
  std::memcpy(m.data(), raw.data(), raw.size());
  return m;
}

featurebooster::RowMatrixXu8 NpyArray::as_uint8() const {
  if (dtype != "|u1" || shape.size() != 2) throw Error("npy: expected a 2-D |u1 array");
  featurebooster::RowMatrixXu8 m(shape[0], shape[1]);
  std::memcpy(m.data(), raw.data(), raw.size());
  return m;
}

NpyArray parse_npy(const std::vector<unsigned char>& bytes, const std::string& label) {
  if (bytes.size() < 10 || std::memcmp(bytes.data(), "\x93NUMPY", 6) != 0) {
    throw Error(label + ": not an .npy file");
  }
  const int major = bytes[6];
  const std::size_t len_bytes = major == 1 ? 2 : 4;
  std::size_t header_len = 0;
  for (std::size_t i = 0; i < len_bytes; ++i) header_len |= std::size_t{bytes[8 + i]} << (8 * i);
  const std::size_t start = 8 + len_bytes;
  const std::string header(bytes.begin() + static_cast<std::ptrdiff_t>(start),
                           bytes.begin() + static_cast<std::ptrdiff_t>(start + header_len));
  NpyArray a;
  std::smatch m;
  if (!std::regex_search(header, m, std::regex("'descr': '([^']+)'")))
    throw Error(label + ": no descr");
  a.dtype = m[1];
  if (header.find("'fortran_order': False") == std::string::npos)
    throw Error(label + ": Fortran order");
  if (!std::regex_search(header, m, std::regex("'shape': \\(([^)]*)\\)")))
    throw Error(label + ": no shape");
  const std::string dims = m[1];
  std::int64_t count = 1;
  const std::regex number("[0-9]+");
  for (std::sregex_iterator it(dims.begin(), dims.end(), number), end; it != end; ++it) {
    a.shape.push_back(std::stoll(it->str()));
    count *= a.shape.back();
  }
  const std::size_t item = a.dtype == "<f4" ? 4 : a.dtype == "<i8" ? 8 : 1;
  a.raw.assign(bytes.begin() + static_cast<std::ptrdiff_t>(start + header_len), bytes.end());
  if (a.raw.size() != static_cast<std::size_t>(count) * item)
    throw Error(label + ": size mismatch");
  return a;
}

NpyArray read_npy(const std::string& path) {
  return parse_npy(featurebooster::detail::read_file_bytes(path), path);
}

NpyArray read_npz_array(const std::string& npz_path, const std::string& name) {
  const featurebooster::detail::ZipArchive zip(featurebooster::detail::read_file_bytes(npz_path),
                                               npz_path);
  return parse_npy(zip.read(name + ".npy"), npz_path + ":" + name);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected featurebooster::Error, got " << typeid(e).name() << ": " << e.what();
    return "<non-Error exception>";
  }
  ADD_FAILURE() << "expected featurebooster::Error, nothing was thrown";
  return "<no exception>";
}

::testing::AssertionResult contains(const std::string& text, const std::string& needle) {
  if (text.find(needle) != std::string::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "'" << text << "' does not contain '" << needle << "'";
}

void put_le(std::string& s, std::uint64_t v, int width) {
  for (int i = 0; i < width; ++i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
}

namespace {

std::string deflate_raw(const std::string& data) {
  z_stream zs{};
  EXPECT_EQ(deflateInit2(&zs, 9, Z_DEFLATED, -MAX_WBITS, 9, Z_DEFAULT_STRATEGY), Z_OK);
  std::string out(deflateBound(&zs, static_cast<uLong>(data.size())), '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  zs.avail_in = static_cast<uInt>(data.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&zs, Z_FINISH), Z_STREAM_END);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

}  // namespace

std::string make_zip(const std::vector<ZipEntry>& entries) {
  struct Written {
    std::uint64_t offset = 0;
    std::string common;  // the fields local and central headers share, name length excluded
  };
  std::vector<Written> written;
  std::string out;
  std::string central;
  for (const ZipEntry& e : entries) {
    Written w;
    if (e.alias_of >= 0) {
      w = written.at(static_cast<std::size_t>(e.alias_of));
    } else {
      const std::string stored = e.deflate ? deflate_raw(e.data) : e.data;
      w.offset = out.size();
      put_le(w.common, 0, 2);                  // flags
      put_le(w.common, e.deflate ? 8 : 0, 2);  // method
      put_le(w.common, 0, 4);                  // time, date
      put_le(w.common,
             crc32(0L, reinterpret_cast<const Bytef*>(e.data.data()),
                   static_cast<uInt>(e.data.size())),
             4);
      put_le(w.common, stored.size(), 4);
      put_le(w.common, e.data.size(), 4);
      put_le(out, 0x04034b50, 4);
      put_le(out, 20, 2);
      out += w.common;
      put_le(out, e.name.size(), 2);
      put_le(out, 0, 2);  // extra
      out += e.name + stored;
    }
    written.push_back(w);
    put_le(central, 0x02014b50, 4);
    put_le(central, 20, 2);
    put_le(central, 20, 2);
    central += w.common;
    put_le(central, e.name.size(), 2);
    put_le(central, 0, 2);  // extra
    put_le(central, 0, 2);  // comment
    put_le(central, 0, 2);  // disk
    put_le(central, 0, 2);  // internal attributes
    put_le(central, 0, 4);  // external attributes
    put_le(central, w.offset, 4);
    central += e.name;
  }
  const std::uint64_t cd_offset = out.size();
  out += central;
  put_le(out, 0x06054b50, 4);
  put_le(out, 0, 4);
  put_le(out, entries.size(), 2);
  put_le(out, entries.size(), 2);
  put_le(out, central.size(), 4);
  put_le(out, cd_offset, 4);
  put_le(out, 0, 2);
  return out;
}

std::string make_zip(const std::vector<std::pair<std::string, std::string>>& entries) {
  std::vector<ZipEntry> stored;
  stored.reserve(entries.size());
  for (const auto& [name, data] : entries) stored.push_back({name, data});
  return make_zip(stored);
}

void pickle_unicode(std::string& p, const std::string& s) {
  p += 'X';
  put_le(p, s.size(), 4);
  p += s;
}

void pickle_int(std::string& p, std::int64_t v) {
  if (v >= INT32_MIN && v <= INT32_MAX) {
    p += 'J';
    put_le(p, static_cast<std::uint64_t>(v), 4);
  } else {
    p += '\x8a';  // LONG1, 8 bytes two's complement
    p += '\x08';
    put_le(p, static_cast<std::uint64_t>(v), 8);
  }
}

std::string pickle_views(const std::vector<PickleView>& views) {
  std::string p = "\x80\x02";
  p += "ccollections\nOrderedDict\n)R(";
  for (const PickleView& v : views) {
    pickle_unicode(p, v.name);
    p += "ctorch._utils\n_rebuild_tensor_v2\n((";
    pickle_unicode(p, "storage");
    p += "ctorch\nFloatStorage\n";
    pickle_unicode(p, v.storage_key);
    pickle_unicode(p, "cpu");
    pickle_int(p, v.storage_numel);
    p += "tQ";
    pickle_int(p, v.offset);
    p += '(';
    for (auto d : v.shape) pickle_int(p, d);
    p += "t(";
    for (auto s : v.stride) pickle_int(p, s);
    p += "t";
    p += '\x89';                           // NEWFALSE: requires_grad
    p += "ccollections\nOrderedDict\n)R";  // backward hooks
    p += "tR";
  }
  p += "u}b.";
  return p;
}

// The same shape of pickle torch.save writes for a state_dict (protocol 2): each tensor a
// whole, contiguous view of its own storage "0", "1", ...
std::string pickle_state_dict(const featurebooster::TensorMap& tensors) {
  std::vector<PickleView> views;
  int key = 0;
  for (const auto& [name, t] : tensors) {
    PickleView v{name,
                 std::to_string(key++),
                 static_cast<std::int64_t>(t.data.size()),
                 0,
                 t.shape,
                 std::vector<std::int64_t>(t.shape.size())};
    std::int64_t stride = 1;
    for (std::size_t d = t.shape.size(); d-- > 0;) {
      v.stride[d] = stride;
      stride *= t.shape[d];
    }
    views.push_back(std::move(v));
  }
  return pickle_views(views);
}

std::string make_torch_checkpoint(const featurebooster::TensorMap& tensors,
                                  const std::string& pickle_override) {
  std::vector<std::pair<std::string, std::string>> entries;
  entries.emplace_back("archive/data.pkl",
                       pickle_override.empty() ? pickle_state_dict(tensors) : pickle_override);
  int key = 0;
  for (const auto& [name, t] : tensors) {
    entries.emplace_back(
        "archive/data/" + std::to_string(key++),
        std::string(reinterpret_cast<const char*>(t.data.data()), t.data.size() * 4));
  }
  entries.emplace_back("archive/version", "3\n");
  return make_zip(entries);
}

std::string safetensors_bytes(const std::string& header, const std::string& data) {
  std::string out;
  put_le(out, header.size(), 8);
  return out + header + data;
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string read_bytes(const std::string& path) {
  const auto b = featurebooster::detail::read_file_bytes(path);
  return std::string(b.begin(), b.end());
}

CommandResult run_command(const std::string& command) {
  CommandResult r;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return r;
  std::array<char, 4096> buf{};
  std::size_t n = 0;
  while ((n = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) r.output.append(buf.data(), n);
  const int status = pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string colmap_boost_path() { return COLMAP_BOOST_PATH; }

}  // namespace fbtest
