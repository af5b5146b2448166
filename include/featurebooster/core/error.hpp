#pragma once

#include <stdexcept>
#include <string>

namespace featurebooster {

// Every error the library reports for bad input, files or configurations.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace featurebooster
