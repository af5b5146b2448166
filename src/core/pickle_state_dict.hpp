#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace featurebooster::detail {

// One tensor of a pickled state_dict, still referring to its storage inside the archive.
struct PickledTensor {
  std::string name;
  std::string storage_key;   // archive entry "<prefix>/data/<storage_key>"
  std::string storage_type;  // e.g. "FloatStorage"
  std::int64_t storage_numel = 0;
  std::int64_t offset = 0;
  std::vector<std::int64_t> shape;
  std::vector<std::int64_t> stride;
};

// Interprets the pickle of a torch.save state_dict without executing anything: only the
// opcodes and globals such a pickle needs are accepted; anything else is an Error naming the
// opcode or global and its byte offset.
std::vector<PickledTensor> parse_pickled_state_dict(const std::vector<unsigned char>& pickle,
                                                    const std::string& label);

}  // namespace featurebooster::detail
