#include "featurebooster/colmap_database.hpp"

#include <sqlite3.h>

#include <cstring>

#include "featurebooster/error.hpp"

namespace featurebooster {
namespace {

constexpr std::int64_t kMaxImageId = 2147483647;
constexpr const char* kRequiredTables[] = {"cameras",     "images",  "keypoints",
                                           "descriptors", "matches", "two_view_geometries"};

// One prepared statement; errors name the database and the SQL.
class Statement {
 public:
  Statement(sqlite3* db, const std::string& path, const std::string& sql) : path_(path), sql_(sql) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) {
      throw Error(path + ": " + sqlite3_errmsg(db) + " (in: " + sql + ")");
    }
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, std::int64_t v) {
    check(sqlite3_bind_int64(stmt_, i, v));
    return *this;
  }
  Statement& bind_blob(int i, const void* data, std::size_t size) {
    check(sqlite3_bind_blob64(stmt_, i, size > 0 ? data : "", size, SQLITE_TRANSIENT));
    return *this;
  }
  Statement& bind_text(int i, const std::string& s) {
    check(sqlite3_bind_text(stmt_, i, s.c_str(), static_cast<int>(s.size()), SQLITE_TRANSIENT));
    return *this;
  }
  // True while there is a row to read.
  bool step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw Error(path_ + ": " + sqlite3_errmsg(sqlite3_db_handle(stmt_)) + " (in: " + sql_ + ")");
  }
  std::int64_t integer(int col) const { return sqlite3_column_int64(stmt_, col); }
  std::string text(int col) const {
    const auto* t = sqlite3_column_text(stmt_, col);
    return t != nullptr ? reinterpret_cast<const char*>(t) : "";
  }
  std::vector<unsigned char> blob(int col) const {
    const auto* p = static_cast<const unsigned char*>(sqlite3_column_blob(stmt_, col));
    const auto n = static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col));
    return p != nullptr ? std::vector<unsigned char>(p, p + n) : std::vector<unsigned char>{};
  }

 private:
  void check(int rc) const {
    if (rc != SQLITE_OK) throw Error(path_ + ": cannot bind a value (in: " + sql_ + ")");
  }
  const std::string& path_;
  std::string sql_;
  sqlite3_stmt* stmt_ = nullptr;
};

bool table_exists(sqlite3* db, const std::string& path, const std::string& table) {
  Statement s(db, path, "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?");
  s.bind_text(1, table);
  return s.step();
}

}  // namespace

std::int64_t pair_id(image_t id1, image_t id2) {
  if (id1 > id2) std::swap(id1, id2);
  return kMaxImageId * id1 + id2;
}

std::pair<image_t, image_t> image_ids_of_pair(std::int64_t id) {
  const image_t id2 = id % kMaxImageId;
  return {(id - id2) / kMaxImageId, id2};
}

ColmapDatabase::ColmapDatabase(const std::string& path, Mode mode) : path_(path) {
  const int flags = mode == Mode::kReadOnly ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE;
  if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
    const std::string message = db_ != nullptr ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw Error("cannot open COLMAP database '" + path + "': " + message);
  }
  sqlite3_busy_timeout(db_, 10000);
  try {
    for (const char* table : kRequiredTables) {
      if (!table_exists(db_, path_, table)) {
        throw Error("'" + path + "' is not a COLMAP database (no table '" + table + "')");
      }
    }
  } catch (...) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
}

ColmapDatabase::~ColmapDatabase() { sqlite3_close(db_); }

void ColmapDatabase::exec(const std::string& sql) {
  char* message = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
    const std::string text = message != nullptr ? message : "unknown error";
    sqlite3_free(message);
    throw Error(path_ + ": " + text + " (in: " + sql + ")");
  }
}

std::vector<ColmapImage> ColmapDatabase::images() const {
  Statement s(db_, path_,
              "SELECT i.image_id, i.name, i.camera_id, c.width, c.height FROM images i "
              "JOIN cameras c ON i.camera_id = c.camera_id ORDER BY i.image_id");
  std::vector<ColmapImage> out;
  while (s.step()) {
    out.push_back({s.integer(0), s.text(1), s.integer(2), static_cast<int>(s.integer(3)),
                   static_cast<int>(s.integer(4))});
  }
  return out;
}

RowMatrixXf ColmapDatabase::keypoints(image_t image_id) const {
  Statement s(db_, path_, "SELECT rows, cols, data FROM keypoints WHERE image_id = ?");
  s.bind(1, image_id);
  if (!s.step()) return RowMatrixXf(0, 6);
  const std::int64_t rows = s.integer(0);
  const std::int64_t cols = s.integer(1);
  const std::vector<unsigned char> data = s.blob(2);
  if (rows < 0 || (cols != 2 && cols != 4 && cols != 6) ||
      data.size() != static_cast<std::size_t>(rows * cols) * 4) {
    throw Error(path_ + ": keypoints of image " + std::to_string(image_id) + " are malformed (" +
                std::to_string(rows) + " x " + std::to_string(cols) + ", " +
                std::to_string(data.size()) + " bytes)");
  }
  RowMatrixXf k(rows, cols);
  if (!data.empty()) std::memcpy(k.data(), data.data(), data.size());
  return k;
}

void ColmapDatabase::write_keypoints(image_t image_id, const RowMatrixXf& keypoints) {
  Statement s(db_, path_,
              "INSERT OR REPLACE INTO keypoints (image_id, rows, cols, data) VALUES (?, ?, ?, ?)");
  s.bind(1, image_id).bind(2, keypoints.rows()).bind(3, keypoints.cols());
  s.bind_blob(4, keypoints.data(), static_cast<std::size_t>(keypoints.size()) * 4);
  s.step();
}

namespace {

DescriptorBlob read_blob(sqlite3* db, const std::string& path, const std::string& table,
                         image_t image_id) {
  Statement s(db, path, "SELECT rows, cols, data FROM " + table + " WHERE image_id = ?");
  s.bind(1, image_id);
  DescriptorBlob b;
  if (!s.step()) return b;
  b.rows = s.integer(0);
  b.cols = s.integer(1);
  b.data = s.blob(2);
  if (b.rows < 0 || b.cols < 0 || b.data.size() != static_cast<std::size_t>(b.rows * b.cols)) {
    throw Error(path + ": " + table + " of image " + std::to_string(image_id) + " are malformed");
  }
  return b;
}

void write_blob(sqlite3* db, const std::string& path, const std::string& table, image_t image_id,
                const DescriptorBlob& b) {
  Statement s(
      db, path,
      "INSERT OR REPLACE INTO " + table + " (image_id, rows, cols, data) VALUES (?, ?, ?, ?)");
  s.bind(1, image_id).bind(2, b.rows).bind(3, b.cols).bind_blob(4, b.data.data(), b.data.size());
  s.step();
}

}  // namespace

DescriptorBlob ColmapDatabase::descriptors(image_t image_id) const {
  return read_blob(db_, path_, "descriptors", image_id);
}

void ColmapDatabase::write_descriptors(image_t image_id, const DescriptorBlob& blob) {
  write_blob(db_, path_, "descriptors", image_id, blob);
}

DescriptorState ColmapDatabase::descriptor_state() const {
  DescriptorState state;
  if (!table_exists(db_, path_, "featurebooster_state")) return state;
  Statement s(db_, path_, "SELECT key, value FROM featurebooster_state");
  while (s.step()) {
    const std::string key = s.text(0);
    if (key == "descriptor_kind") state.kind = s.text(1);
    if (key == "model") state.model = s.text(1);
    if (key == "width") state.width = std::stoi(s.text(1));
  }
  return state;
}

bool ColmapDatabase::is_boosted() const { return descriptor_state().kind != "sift_uint8"; }

void ColmapDatabase::save_original_descriptors(image_t image_id, const DescriptorBlob& blob) {
  exec(
      "CREATE TABLE IF NOT EXISTS featurebooster_original_descriptors (image_id INTEGER PRIMARY "
      "KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB)");
  write_blob(db_, path_, "featurebooster_original_descriptors", image_id, blob);
}

void ColmapDatabase::set_descriptor_state(const DescriptorState& state) {
  exec(
      "CREATE TABLE IF NOT EXISTS featurebooster_state (key TEXT PRIMARY KEY NOT NULL, value TEXT "
      "NOT NULL)");
  const std::pair<const char*, std::string> rows[] = {{"descriptor_kind", state.kind},
                                                      {"model", state.model},
                                                      {"width", std::to_string(state.width)}};
  for (const auto& [key, value] : rows) {
    Statement s(db_, path_,
                "INSERT OR REPLACE INTO featurebooster_state (key, value) VALUES (?, ?)");
    s.bind_text(1, key).bind_text(2, value);
    s.step();
  }
}

std::size_t ColmapDatabase::restore_original_descriptors() {
  if (!table_exists(db_, path_, "featurebooster_original_descriptors")) {
    throw Error(path_ + ": holds no original descriptors to restore (not boosted)");
  }
  std::vector<image_t> ids;
  {
    Statement s(db_, path_, "SELECT image_id FROM featurebooster_original_descriptors");
    while (s.step()) ids.push_back(s.integer(0));
  }
  for (image_t id : ids) {
    write_descriptors(id, read_blob(db_, path_, "featurebooster_original_descriptors", id));
  }
  exec("DROP TABLE featurebooster_original_descriptors");
  exec("DROP TABLE IF EXISTS featurebooster_state");
  return ids.size();
}

void ColmapDatabase::write_matches(image_t id1, image_t id2, const MatchList& matches) {
  std::vector<std::uint32_t> data;
  data.reserve(matches.size() * 2);
  const bool swap = id1 > id2;  // COLMAP stores matches from the smaller image id's side
  for (const auto& m : matches) {
    data.push_back(swap ? m[1] : m[0]);
    data.push_back(swap ? m[0] : m[1]);
  }
  Statement s(db_, path_,
              "INSERT OR REPLACE INTO matches (pair_id, rows, cols, data) VALUES (?, ?, 2, ?)");
  s.bind(1, pair_id(id1, id2))
      .bind(2, static_cast<std::int64_t>(matches.size()))
      .bind_blob(3, data.data(), data.size() * 4);
  s.step();
}

MatchList ColmapDatabase::read_matches(image_t id1, image_t id2) const {
  Statement s(db_, path_, "SELECT rows, cols, data FROM matches WHERE pair_id = ?");
  s.bind(1, pair_id(id1, id2));
  MatchList out;
  if (!s.step()) return out;
  const std::vector<unsigned char> data = s.blob(2);
  if (s.integer(1) != 2 || data.size() != static_cast<std::size_t>(s.integer(0)) * 8) {
    throw Error(path_ + ": matches of pair " + std::to_string(pair_id(id1, id2)) +
                " are malformed");
  }
  out.resize(data.size() / 8);
  std::memcpy(out.data(), data.data(), data.size());
  if (id1 > id2) {
    for (auto& m : out) std::swap(m[0], m[1]);
  }
  return out;
}

void ColmapDatabase::delete_matches_and_geometries(image_t id1, image_t id2) {
  for (const char* table : {"matches", "two_view_geometries"}) {
    Statement s(db_, path_, std::string("DELETE FROM ") + table + " WHERE pair_id = ?");
    s.bind(1, pair_id(id1, id2));
    s.step();
  }
}

std::int64_t ColmapDatabase::num_matched_pairs() const {
  Statement s(db_, path_, "SELECT COUNT(*) FROM matches WHERE rows > 0");
  s.step();
  return s.integer(0);
}

std::pair<std::int64_t, std::int64_t> ColmapDatabase::inlier_statistics() const {
  Statement s(db_, path_,
              "SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM two_view_geometries WHERE rows > 0");
  s.step();
  return {s.integer(0), s.integer(1)};
}

ColmapDatabase::Transaction::Transaction(ColmapDatabase& db) : db_(db) {
  db_.exec("BEGIN IMMEDIATE");
}

ColmapDatabase::Transaction::~Transaction() {
  if (!done_) sqlite3_exec(db_.db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

void ColmapDatabase::Transaction::commit() {
  db_.exec("COMMIT");
  done_ = true;
}

void copy_database(const std::string& from, const std::string& to) {
  const ColmapDatabase source(from, ColmapDatabase::Mode::kReadOnly);
  sqlite3* dest = nullptr;
  if (sqlite3_open_v2(to.c_str(), &dest, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
      SQLITE_OK) {
    sqlite3_close(dest);
    throw Error("cannot create database '" + to + "'");
  }
  sqlite3_backup* backup = sqlite3_backup_init(dest, "main", source.handle(), "main");
  const bool ok = backup != nullptr && sqlite3_backup_step(backup, -1) == SQLITE_DONE;
  sqlite3_backup_finish(backup);
  const std::string message = sqlite3_errmsg(dest);
  sqlite3_close(dest);
  if (!ok) throw Error("cannot copy '" + from + "' to '" + to + "': " + message);
}

}  // namespace featurebooster
