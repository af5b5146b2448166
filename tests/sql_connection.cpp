#include "sql_connection.hpp"

#include <gtest/gtest.h>
#include <sqlite3.h>

namespace fbtest {

Sql::Sql(const std::string& path) : path_(path) {
  EXPECT_EQ(
      sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr),
      SQLITE_OK)
      << path;
  sqlite3_busy_timeout(db_, 60000);
}

Sql::~Sql() { sqlite3_close(db_); }

void Sql::exec(const std::string& sql) {
  char* message = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message);
  EXPECT_EQ(rc, SQLITE_OK) << path_ << ": " << sql << ": " << (message != nullptr ? message : "");
  sqlite3_free(message);
}

std::string Sql::text(const std::string& sql) {
  sqlite3_stmt* s = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr), SQLITE_OK)
      << path_ << ": " << sql << ": " << sqlite3_errmsg(db_);
  std::string out;
  if (s != nullptr && sqlite3_step(s) == SQLITE_ROW && sqlite3_column_text(s, 0) != nullptr) {
    out = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  }
  sqlite3_finalize(s);
  return out;
}

std::int64_t Sql::integer(const std::string& sql) {
  const std::string n = text(sql);
  return n.empty() ? -1 : std::stoll(n);
}

std::vector<std::string> Sql::columns(const std::string& table) {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, ("PRAGMA table_info(" + table + ")").c_str(), -1, &s, nullptr);
  std::vector<std::string> names;
  while (s != nullptr && sqlite3_step(s) == SQLITE_ROW) {
    names.emplace_back(reinterpret_cast<const char*>(sqlite3_column_text(s, 1)));
  }
  sqlite3_finalize(s);
  return names;
}

}  // namespace fbtest
