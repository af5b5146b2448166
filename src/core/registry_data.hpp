#pragma once

namespace featurebooster::detail {

// The text of src/core/registry.json, compiled in.
const char* registry_json();

}  // namespace featurebooster::detail
