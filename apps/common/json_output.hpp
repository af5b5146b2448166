#pragma once

#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

// Results files appear whole or not at all: written beside the target, then renamed.
inline void write_json_file(const std::string& path, const nlohmann::json& j) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp);
    out << j.dump(2) << '\n';
    if (!out) {
      std::filesystem::remove(tmp);
      throw featurebooster::Error("cannot write '" + path + "'");
    }
  }
  std::filesystem::rename(tmp, path);
}
