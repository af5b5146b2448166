#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/weights.hpp"
#include "file_io.hpp"

namespace featurebooster {
namespace {

using nlohmann::json;

constexpr std::uint64_t kMaxHeader = 100U << 20;  // the format's own limit

std::uint64_t read_le64(const unsigned char* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

std::int64_t checked_numel(const std::vector<std::int64_t>& shape, const std::string& where) {
  std::int64_t n = 1;
  for (std::int64_t d : shape) {
    if (d < 0) throw Error(where + " has a negative dimension");
    if (d != 0 && n > (std::int64_t{1} << 40) / d) throw Error(where + " is impossibly large");
    n *= d;
  }
  return n;
}

}  // namespace

SafetensorsFile read_safetensors(const std::string& path) {
  const std::vector<unsigned char> bytes = detail::read_file_bytes(path);
  if (bytes.size() < 8) throw Error(path + ": truncated safetensors file (no header length)");
  const std::uint64_t header_len = read_le64(bytes.data());
  if (header_len > kMaxHeader || header_len > bytes.size() - 8) {
    throw Error(path + ": safetensors header length " + std::to_string(header_len) +
                " exceeds the file (" + std::to_string(bytes.size()) +
                " bytes): truncated or corrupt");
  }
  json header;
  try {
    header =
        json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<std::ptrdiff_t>(header_len));
  } catch (const json::exception& e) {
    throw Error(path + ": safetensors header is not valid JSON: " + e.what());
  }
  if (!header.is_object()) throw Error(path + ": safetensors header is not a JSON object");
  const std::uint64_t data_start = 8 + header_len;
  const std::uint64_t data_len = bytes.size() - data_start;

  SafetensorsFile file;
  // Tensors are checked first and copied only then: entries whose data overlap could
  // otherwise make a small file expand into many copies of itself.
  struct Pending {
    std::string name;
    std::vector<std::int64_t> shape;
    std::uint64_t begin = 0;
    std::uint64_t end = 0;
  };
  std::vector<Pending> pending;
  for (const auto& [name, info] : header.items()) {
    if (name == "__metadata__") {
      if (!info.is_object()) throw Error(path + ": __metadata__ is not an object");
      for (const auto& [k, v] : info.items()) {
        if (!v.is_string()) throw Error(path + ": metadata value '" + k + "' is not a string");
        file.metadata[k] = v.get<std::string>();
      }
      continue;
    }
    const std::string where = path + ": tensor '" + name + "'";
    try {
      const std::string dtype = info.at("dtype").get<std::string>();
      if (dtype != "F32") throw Error(where + " has dtype " + dtype + " (only F32 is supported)");
      for (const char* key : {"shape", "data_offsets"}) {
        const auto& values = info.at(key);
        if (!values.is_array() || !std::all_of(values.begin(), values.end(), [](const json& v) {
              return v.is_number_unsigned();
            })) {
          throw Error(where + ": '" + key + "' must be a list of non-negative integers");
        }
      }
      Pending t;
      t.name = name;
      t.shape = info.at("shape").get<std::vector<std::int64_t>>();
      const auto offsets = info.at("data_offsets").get<std::vector<std::uint64_t>>();
      if (offsets.size() != 2 || offsets[0] > offsets[1] || offsets[1] > data_len) {
        throw Error(where + " has data offsets outside the file's " + std::to_string(data_len) +
                    " data bytes (truncated or corrupt)");
      }
      const std::int64_t numel = checked_numel(t.shape, where);
      if (offsets[1] - offsets[0] != static_cast<std::uint64_t>(numel) * 4) {
        throw Error(where + " holds " + std::to_string(offsets[1] - offsets[0]) +
                    " bytes, its shape needs " + std::to_string(numel * 4));
      }
      t.begin = offsets[0];
      t.end = offsets[1];
      pending.push_back(std::move(t));
    } catch (const json::exception& e) {
      throw Error(where + " has a malformed header entry: " + e.what());
    }
  }
  // The format gives every tensor its own bytes; the sum of all is then at most the file.
  std::vector<const Pending*> by_offset;
  for (const auto& t : pending) {
    if (t.end > t.begin) by_offset.push_back(&t);  // empty tensors own no bytes
  }
  std::sort(by_offset.begin(), by_offset.end(),
            [](const Pending* x, const Pending* y) { return x->begin < y->begin; });
  const Pending* furthest = nullptr;  // of those before, the one reaching furthest
  for (const Pending* t : by_offset) {
    if (furthest != nullptr && t->begin < furthest->end) {
      throw Error(path + ": tensors '" + furthest->name + "' and '" + t->name +
                  "' share data bytes (corrupt or crafted file)");
    }
    if (furthest == nullptr || t->end > furthest->end) furthest = t;
  }
  for (auto& p : pending) {
    Tensor t;
    t.shape = std::move(p.shape);
    t.data.resize(static_cast<std::size_t>((p.end - p.begin) / 4));
    if (p.end > p.begin)
      std::memcpy(t.data.data(), bytes.data() + data_start + p.begin, p.end - p.begin);
    file.tensors.emplace(p.name, std::move(t));
  }
  return file;
}

void write_safetensors(const std::string& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata) {
  json header = json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    const auto bytes = static_cast<std::uint64_t>(t.data.size()) * 4;
    if (checked_numel(t.shape, name) != static_cast<std::int64_t>(t.data.size())) {
      throw Error("tensor '" + name + "': shape does not match its data");
    }
    header[name] = {
        {"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');  // align the data to 8 bytes
  std::string out(8, '\0');
  for (int i = 0; i < 8; ++i)
    out[static_cast<std::size_t>(i)] = static_cast<char>((text.size() >> (8 * i)) & 0xFF);
  out += text;
  out.reserve(out.size() + offset);
  for (const auto& [name, t] : tensors) {
    out.append(reinterpret_cast<const char*>(t.data.data()), t.data.size() * 4);
  }
  detail::write_file_atomically(path, out);
}

}  // namespace featurebooster
