#pragma once
// A test's own SQLite connection to a database: to read what the library wrote, to damage a
// database, or to hold its write lock. Failures are test failures, not exceptions.
#include <cstdint>
#include <string>
#include <vector>

struct sqlite3;

namespace fbtest {

class Sql {
 public:
  explicit Sql(
      const std::string& path);  // read-write (created if absent), waiting up to 60 s for locks
  ~Sql();
  Sql(const Sql&) = delete;
  Sql& operator=(const Sql&) = delete;
  // Runs statements without results.
  void exec(const std::string& sql);
  // The first column of the first row, as text ("" when there is none or it is NULL).
  std::string text(const std::string& sql);
  // The same as an integer (-1 when there is none).
  std::int64_t integer(const std::string& sql);
  // The column names of a table, in order.
  std::vector<std::string> columns(const std::string& table);

 private:
  std::string path_;
  sqlite3* db_ = nullptr;
};

}  // namespace fbtest
