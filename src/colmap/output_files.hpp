#pragma once

#include <string>
#include <vector>

namespace featurebooster::detail {

// A file made by mkstemp beside `target` (same folder, so the final rename stays on one file
// system), named TARGET.tmp-XXXXXX: two runs aimed at one target never share it. Removed on
// destruction unless published.
class TemporaryFile {
 public:
  explicit TemporaryFile(const std::string& target);
  ~TemporaryFile();
  TemporaryFile(const TemporaryFile&) = delete;
  TemporaryFile& operator=(const TemporaryFile&) = delete;
  TemporaryFile(TemporaryFile&& other) noexcept;
  TemporaryFile& operator=(TemporaryFile&&) = delete;

  const std::string& path() const { return path_; }
  const std::string& target() const { return target_; }
  // Moves the file to its target, refusing to replace one that exists (another run won).
  void publish_no_replace();
  // Moves the file over its target (the ETH files, which are meant to be refreshed).
  void publish_replacing();

 private:
  std::string target_;
  std::string path_;
};

// `name` (an image name, data from a database) + `suffix` as a path under `dir`: refuses empty
// names, absolute names and `..` components, and checks that the resolved path, symbolic links
// included, stays under `dir`.
std::string path_under(const std::string& dir, const std::string& name,
                       const std::string& suffix = "");

// Removes SQLite's side files of a database (-wal, -shm, -journal) together with it.
void remove_database_files(const std::string& path);

}  // namespace featurebooster::detail
