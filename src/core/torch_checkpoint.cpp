#include <cstring>
#include <map>

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/weights.hpp"
#include "file_io.hpp"
#include "pickle_state_dict.hpp"
#include "zip_archive.hpp"

namespace featurebooster {
namespace {

constexpr std::int64_t kMaxElements = std::int64_t{1} << 32;

std::string data_pkl_entry(const detail::ZipArchive& zip, const std::string& label) {
  for (const auto& name : zip.names()) {
    const std::string suffix = "data.pkl";
    if (name.size() >= suffix.size() &&
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0 &&
        (name.size() == suffix.size() || name[name.size() - suffix.size() - 1] == '/')) {
      return name;
    }
  }
  throw Error(label + ": no data.pkl inside: not a torch.save zip checkpoint");
}

// Copies the (possibly strided) tensor out of its storage, checking every bound.
Tensor gather(const detail::PickledTensor& p, const std::vector<float>& storage,
              const std::string& label) {
  const std::string where = label + ": tensor '" + p.name + "'";
  Tensor t;
  t.shape = p.shape;
  std::int64_t numel = 1;
  std::int64_t last = p.offset;
  for (std::size_t d = 0; d < p.shape.size(); ++d) {
    if (p.shape[d] < 0 || p.stride[d] < 0) throw Error(where + " has a negative size or stride");
    std::int64_t extent = 0;
    // Checked arithmetic: a crafted stride must not wrap around the bounds check below.
    if (__builtin_mul_overflow(numel, p.shape[d], &numel) || numel > kMaxElements ||
        (p.shape[d] > 0 && (__builtin_mul_overflow(p.shape[d] - 1, p.stride[d], &extent) ||
                            __builtin_add_overflow(last, extent, &last)))) {
      throw Error(where + " is impossibly large");
    }
  }
  if (numel > 0 && (p.offset < 0 || last >= static_cast<std::int64_t>(storage.size()))) {
    throw Error(where + " reaches past the end of its storage '" + p.storage_key + "'");
  }
  // A state_dict's tensors never hold more elements than their storage; broadcast views
  // (stride 0) that would could make a tiny file allocate gigabytes.
  if (numel > static_cast<std::int64_t>(storage.size())) {
    throw Error(where + " is a broadcast view larger than its storage (not supported)");
  }
  t.data.resize(static_cast<std::size_t>(numel));
  std::vector<std::int64_t> index(p.shape.size(), 0);
  for (std::int64_t i = 0; i < numel; ++i) {
    std::int64_t src = p.offset;
    for (std::size_t d = 0; d < index.size(); ++d) src += index[d] * p.stride[d];
    t.data[static_cast<std::size_t>(i)] = storage[static_cast<std::size_t>(src)];
    for (std::size_t d = index.size(); d-- > 0;) {
      if (++index[d] < p.shape[d]) break;
      index[d] = 0;
    }
  }
  return t;
}

}  // namespace

TensorMap read_torch_checkpoint(const std::string& path) {
  const detail::ZipArchive zip(detail::read_file_bytes(path), path);
  const std::string pkl = data_pkl_entry(zip, path);
  const std::string prefix = pkl.substr(0, pkl.size() - std::string("data.pkl").size());
  const auto tensors = detail::parse_pickled_state_dict(zip.read(pkl), path);

  std::map<std::string, std::vector<float>> storages;
  TensorMap out;
  // Each tensor copies its view out of a storage, so many views of one large storage would
  // let a small file allocate many times its size. Views may share a storage (tied weights,
  // slices); together they may hold twice the stored elements, plus 4 MiB for small files.
  constexpr std::size_t kSlackElements = std::size_t{1} << 20;
  std::size_t storage_elements = 0;
  std::size_t tensor_elements = 0;
  for (const auto& p : tensors) {
    auto it = storages.find(p.storage_key);
    if (it == storages.end()) {
      const std::vector<unsigned char> raw = zip.read(prefix + "data/" + p.storage_key);
      if (raw.size() % 4 != 0 || static_cast<std::int64_t>(raw.size() / 4) != p.storage_numel) {
        throw Error(path + ": storage '" + p.storage_key + "' of tensor '" + p.name + "' holds " +
                    std::to_string(raw.size()) + " bytes, expected " +
                    std::to_string(p.storage_numel) + " floats");
      }
      std::vector<float> values(raw.size() / 4);
      std::memcpy(values.data(), raw.data(), raw.size());  // little-endian hosts only
      storage_elements += values.size();
      it = storages.emplace(p.storage_key, std::move(values)).first;
    }
    if (out.count(p.name) != 0) throw Error(path + ": tensor '" + p.name + "' appears twice");
    Tensor t = gather(p, it->second, path);
    tensor_elements += t.data.size();
    if (tensor_elements > 2 * storage_elements + kSlackElements) {
      throw Error(path + ": at tensor '" + p.name + "', the tensors hold " +
                  std::to_string(tensor_elements) + " elements, far more than the " +
                  std::to_string(storage_elements) +
                  " the checkpoint stores (many views of one storage: corrupt or crafted)");
    }
    out.emplace(p.name, std::move(t));
  }
  return out;
}

}  // namespace featurebooster
