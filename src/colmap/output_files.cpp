#include "output_files.hpp"

#include <fcntl.h>
#include <stdio.h>  // renameat2 (glibc 2.28+)
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "featurebooster/core/error.hpp"

namespace featurebooster::detail {
namespace {

namespace fs = std::filesystem;

std::string errno_text() { return std::strerror(errno); }

bool is_under(const fs::path& path, const fs::path& dir) {
  auto p = path.begin();
  for (auto d = dir.begin(); d != dir.end(); ++d, ++p) {
    if (d->empty()) continue;  // a trailing separator
    if (p == path.end() || *p != *d) return false;
  }
  return true;
}

}  // namespace

TemporaryFile::TemporaryFile(const std::string& target) : target_(target) {
  std::string pattern = target + ".tmp-XXXXXX";
  const int fd = mkstemp(pattern.data());
  if (fd < 0)
    throw Error("cannot create a temporary file beside '" + target + "': " + errno_text());
  // mkstemp makes it 0600; the published file gets the permissions any new file would.
  const mode_t mask = umask(0);
  umask(mask);
  fchmod(fd, 0666 & ~mask);
  close(fd);
  path_ = pattern;
}

TemporaryFile::~TemporaryFile() {
  if (!path_.empty()) remove_database_files(path_);
}

TemporaryFile::TemporaryFile(TemporaryFile&& other) noexcept
    : target_(std::move(other.target_)), path_(std::move(other.path_)) {
  other.path_.clear();
}

void TemporaryFile::publish_no_replace() {
  // renameat2(RENAME_NOREPLACE) is atomic; file systems without it (EINVAL) get link + unlink,
  // which refuses an existing target just as well.
  if (renameat2(AT_FDCWD, path_.c_str(), AT_FDCWD, target_.c_str(), RENAME_NOREPLACE) != 0) {
    if (errno == EEXIST)
      throw Error("'" + target_ +
                  "' appeared while this run worked (another run?); nothing was replaced");
    if (errno != EINVAL && errno != ENOSYS) {
      throw Error("cannot move the finished file to '" + target_ + "': " + errno_text());
    }
    if (link(path_.c_str(), target_.c_str()) != 0) {
      if (errno == EEXIST)
        throw Error("'" + target_ +
                    "' appeared while this run worked (another run?); nothing was replaced");
      throw Error("cannot move the finished file to '" + target_ + "': " + errno_text());
    }
    unlink(path_.c_str());
  }
  path_.clear();
}

void TemporaryFile::publish_replacing() {
  std::error_code ec;
  fs::rename(path_, target_, ec);
  if (ec) throw Error("cannot move the finished file to '" + target_ + "': " + ec.message());
  path_.clear();
}

std::string path_under(const std::string& dir, const std::string& name, const std::string& suffix) {
  const fs::path relative(name + suffix);
  if (name.empty()) throw Error("an image has an empty name");
  if (relative.is_absolute() || relative.has_root_name() || relative.has_root_directory()) {
    throw Error("image name '" + name + "' is an absolute path; names must be relative");
  }
  for (const fs::path& part : relative) {
    if (part == "..") throw Error("image name '" + name + "' leaves its folder ('..')");
  }
  // Symbolic links inside `dir` must not lead out of it either.
  const fs::path base = fs::weakly_canonical(fs::absolute(dir));
  const fs::path resolved = fs::weakly_canonical(base / relative);
  if (!is_under(resolved, base)) {
    throw Error("image name '" + name + "' resolves to '" + resolved.string() + "', outside '" +
                dir + "'");
  }
  return (fs::path(dir) / relative).string();
}

void remove_database_files(const std::string& path) {
  std::error_code ec;
  for (const char* suffix : {"", "-wal", "-shm", "-journal"}) fs::remove(path + suffix, ec);
}

}  // namespace featurebooster::detail
