#include "featurebooster/colmap/database.hpp"

#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cstring>
#include <filesystem>
#include <functional>
#include <optional>

#include "featurebooster/core/error.hpp"
#include "output_files.hpp"

namespace featurebooster {
namespace {

constexpr std::int64_t kMaxImageId = 2147483647;
// How long a second process waits for the first one's write lock before giving up.
constexpr int kBusyTimeoutMs = 60000;
constexpr const char* kRequiredTables[] = {"cameras",     "images",  "keypoints",
                                           "descriptors", "matches", "two_view_geometries"};

std::string sqlite_message(sqlite3* db, int rc) {
  if (rc == SQLITE_BUSY || rc == SQLITE_LOCKED) {
    return "the database is locked by another process (another colmap_boost or colmap?); waited " +
           std::to_string(kBusyTimeoutMs / 1000) + " s";
  }
  return sqlite3_errmsg(db);
}

// A blob of rows x cols items of `item` bytes, checked without overflow (rows of 2^60).
bool blob_size_fits(std::int64_t rows, std::int64_t cols, std::size_t item, std::size_t bytes) {
  if (rows < 0 || cols < 0) return false;
  if (rows == 0 || cols == 0) return bytes == 0;
  const auto r = static_cast<std::uint64_t>(rows);
  const auto c = static_cast<std::uint64_t>(cols);
  return r <= bytes && c <= bytes && r * c * item == bytes;
}

// A positive integer written by set_descriptor_state; anything else names the table's value.
int parse_state_width(const std::string& path, const std::string& text) {
  int value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc() || end != text.data() + text.size() || value <= 0 || value > 65536) {
    throw Error(path + ": featurebooster_state holds width '" + text +
                "', not a positive integer; the table is damaged (restore from a backup, or run "
                "`colmap_boost restore`)");
  }
  return value;
}

MatchDefaults parse_state_match(const std::string& path, const std::string& text) {
  try {
    return match_defaults_from_json(nlohmann::json::parse(text));
  } catch (const std::exception& e) {
    throw Error(path + ": featurebooster_state holds match '" + text + "' (" + e.what() +
                "); the table is damaged (restore from a backup, or run `colmap_boost restore`)");
  }
}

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
  Statement& bind_null(int i) {
    check(sqlite3_bind_null(stmt_, i));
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
    throw Error(path_ + ": " + sqlite_message(sqlite3_db_handle(stmt_), rc) + " (in: " + sql_ +
                ")");
  }
  std::int64_t integer(int col) const { return sqlite3_column_int64(stmt_, col); }
  bool is_null(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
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

std::vector<std::string> column_names(sqlite3* db, const std::string& path,
                                      const std::string& schema, const std::string& table) {
  Statement s(db, path, "PRAGMA " + schema + ".table_info(" + table + ")");
  std::vector<std::string> names;
  while (s.step()) names.push_back(s.text(1));
  return names;
}

bool has_column(sqlite3* db, const std::string& path, const std::string& table,
                const std::string& column) {
  const std::vector<std::string> names = column_names(db, path, "main", table);
  return std::find(names.begin(), names.end(), column) != names.end();
}

// Runs SQL without results; errors name the database and the statement.
void exec_sql(sqlite3* db, const std::string& path, const std::string& sql) {
  char* message = nullptr;
  const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &message);
  if (rc != SQLITE_OK) {
    const std::string text = rc == SQLITE_BUSY || rc == SQLITE_LOCKED ? sqlite_message(db, rc)
                             : message != nullptr                     ? message
                                                                      : "unknown error";
    sqlite3_free(message);
    throw Error(path + ": " + text + " (in: " + sql + ")");
  }
}

}  // namespace

struct ColmapDatabase::Connection {
  sqlite3* db = nullptr;
  Connection() = default;
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;
  ~Connection() { sqlite3_close(db); }
};

std::string colmap_descriptor_type_name(int type) {
  switch (type) {
    case kColmapUndefinedDescriptors:
      return "UNDEFINED";
    case kColmapSiftDescriptors:
      return "SIFT";
    case kColmapAlikedN16RotDescriptors:
      return "ALIKED_N16ROT";
    case kColmapAlikedN32Descriptors:
      return "ALIKED_N32";
    default:
      return "type " + std::to_string(type);
  }
}

std::int64_t pair_id(image_t id1, image_t id2) {
  if (id1 > id2) std::swap(id1, id2);
  return kMaxImageId * id1 + id2;
}

std::pair<image_t, image_t> image_ids_of_pair(std::int64_t id) {
  const image_t id2 = id % kMaxImageId;
  return {(id - id2) / kMaxImageId, id2};
}

ColmapDatabase::ColmapDatabase(const std::string& path, Mode mode)
    : path_(path), connection_(std::make_unique<Connection>()) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("cannot open COLMAP database '" + path + "': no such file");
  }
  // A reader opens read-write where it may, made read-only by query_only: SQLite removes a WAL
  // database's -wal and -shm files when its last connection closes, which a read-only
  // connection cannot do, so it would leave them beside the user's database.
  const bool writable = mode == Mode::kReadWrite || access(path.c_str(), W_OK) == 0;
  const int flags = writable ? SQLITE_OPEN_READWRITE : SQLITE_OPEN_READONLY;
  if (sqlite3_open_v2(path.c_str(), &connection_->db, flags, nullptr) != SQLITE_OK) {
    const std::string message =
        connection_->db != nullptr ? sqlite3_errmsg(connection_->db) : "out of memory";
    sqlite3_close(connection_->db);
    connection_->db = nullptr;
    throw Error("cannot open COLMAP database '" + path + "': " + message);
  }
  sqlite3_busy_timeout(connection_->db, kBusyTimeoutMs);
  try {
    if (mode == Mode::kReadOnly) exec_sql(connection_->db, path_, "PRAGMA query_only = 1");
    for (const char* table : kRequiredTables) {
      if (!table_exists(connection_->db, path_, table)) {
        throw Error("'" + path + "' is not a COLMAP database (no table '" + table + "')");
      }
    }
    descriptor_types_ = has_column(connection_->db, path_, "descriptors", "type");
  } catch (...) {
    sqlite3_close(connection_->db);
    connection_->db = nullptr;
    throw;
  }
}

ColmapDatabase::~ColmapDatabase() = default;

std::vector<ColmapImage> ColmapDatabase::images() const {
  Statement s(connection_->db, path_,
              "SELECT i.image_id, i.name, i.camera_id, c.width, c.height, c.camera_id IS NULL "
              "FROM images i LEFT JOIN cameras c ON i.camera_id = c.camera_id ORDER BY i.image_id");
  std::vector<ColmapImage> out;
  while (s.step()) {
    if (s.integer(5) != 0) {
      throw Error(path_ + ": image '" + s.text(1) + "' (id " + std::to_string(s.integer(0)) +
                  ") refers to camera " + std::to_string(s.integer(2)) +
                  ", which the cameras table lacks");
    }
    out.push_back({s.integer(0), s.text(1), s.integer(2), static_cast<int>(s.integer(3)),
                   static_cast<int>(s.integer(4))});
  }
  return out;
}

RowMatrixXf ColmapDatabase::keypoints(image_t image_id) const {
  Statement s(connection_->db, path_, "SELECT rows, cols, data FROM keypoints WHERE image_id = ?");
  s.bind(1, image_id);
  if (!s.step()) return RowMatrixXf(0, 6);
  const std::int64_t rows = s.integer(0);
  const std::int64_t cols = s.integer(1);
  const std::vector<unsigned char> data = s.blob(2);
  if ((cols != 2 && cols != 4 && cols != 6) || !blob_size_fits(rows, cols, 4, data.size())) {
    throw Error(path_ + ": keypoints of image " + std::to_string(image_id) + " are malformed (" +
                std::to_string(rows) + " x " + std::to_string(cols) + ", " +
                std::to_string(data.size()) + " bytes)");
  }
  RowMatrixXf k(rows, cols);
  if (!data.empty()) std::memcpy(k.data(), data.data(), data.size());
  return k;
}

void ColmapDatabase::write_keypoints(image_t image_id, const RowMatrixXf& keypoints) {
  Statement s(connection_->db, path_,
              "INSERT OR REPLACE INTO keypoints (image_id, rows, cols, data) VALUES (?, ?, ?, ?)");
  s.bind(1, image_id).bind(2, keypoints.rows()).bind(3, keypoints.cols());
  s.bind_blob(4, keypoints.data(), static_cast<std::size_t>(keypoints.size()) * 4);
  s.step();
}

namespace {

// `typed`: the table has a type column (NULL reads as absent).
DescriptorBlob read_blob(sqlite3* db, const std::string& path, const std::string& table,
                         image_t image_id, bool typed) {
  Statement s(db, path,
              std::string("SELECT rows, cols, data, ") + (typed ? "type" : "NULL") + " FROM " +
                  table + " WHERE image_id = ?");
  s.bind(1, image_id);
  DescriptorBlob b;
  if (!s.step()) return b;
  b.rows = s.integer(0);
  b.cols = s.integer(1);
  b.data = s.blob(2);
  if (!s.is_null(3)) b.type = static_cast<int>(s.integer(3));
  if (!blob_size_fits(b.rows, b.cols, 1, b.data.size())) {
    throw Error(path + ": " + table + " of image " + std::to_string(image_id) + " are malformed (" +
                std::to_string(b.rows) + " x " + std::to_string(b.cols) + ", " +
                std::to_string(b.data.size()) + " bytes)");
  }
  return b;
}

// `typed`: the table has a type column, which gets `type` (NULL when empty).
void write_blob(sqlite3* db, const std::string& path, const std::string& table, image_t image_id,
                const DescriptorBlob& b, bool typed, std::optional<int> type) {
  Statement s(db, path,
              "INSERT OR REPLACE INTO " + table + " (image_id, rows, cols, data" +
                  (typed ? ", type) VALUES (?, ?, ?, ?, ?)" : ") VALUES (?, ?, ?, ?)"));
  s.bind(1, image_id).bind(2, b.rows).bind(3, b.cols).bind_blob(4, b.data.data(), b.data.size());
  if (typed && type) s.bind(5, *type);
  if (typed && !type) s.bind_null(5);
  s.step();
}

constexpr const char* kOriginals = "featurebooster_original_descriptors";

}  // namespace

DescriptorBlob ColmapDatabase::descriptors(image_t image_id) const {
  return read_blob(connection_->db, path_, "descriptors", image_id, descriptor_types_);
}

void ColmapDatabase::write_descriptors(image_t image_id, const DescriptorBlob& blob) {
  write_blob(connection_->db, path_, "descriptors", image_id, blob, descriptor_types_,
             blob.type.value_or(kColmapSiftDescriptors));
}

DescriptorState ColmapDatabase::descriptor_state() const {
  DescriptorState state;
  if (!table_exists(connection_->db, path_, "featurebooster_state")) return state;
  Statement s(connection_->db, path_, "SELECT key, value FROM featurebooster_state");
  while (s.step()) {
    const std::string key = s.text(0);
    if (key == "descriptor_kind") state.kind = s.text(1);
    if (key == "model") state.model = s.text(1);
    if (key == "width") state.width = parse_state_width(path_, s.text(1));
    if (key == "match") state.match = parse_state_match(path_, s.text(1));
  }
  if (state.kind != "sift_uint8" && state.kind != "float32" && state.kind != "binary") {
    throw Error(path_ + ": featurebooster_state holds descriptor kind '" + state.kind +
                "' (expected sift_uint8, float32 or binary)");
  }
  return state;
}

bool ColmapDatabase::is_boosted() const { return descriptor_state().kind != "sift_uint8"; }

void ColmapDatabase::save_original_descriptors(image_t image_id, const DescriptorBlob& blob) {
  // type: descriptors.type, NULL where the database has none.
  exec_sql(
      connection_->db, path_,
      std::string("CREATE TABLE IF NOT EXISTS ") + kOriginals +
          " (image_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, "
          "data BLOB, type INTEGER)");
  write_blob(connection_->db, path_, kOriginals, image_id, blob, true, blob.type);
}

void ColmapDatabase::set_descriptor_state(const DescriptorState& state) {
  exec_sql(
      connection_->db, path_,
      "CREATE TABLE IF NOT EXISTS featurebooster_state (key TEXT PRIMARY KEY NOT NULL, value TEXT "
      "NOT NULL)");
  std::vector<std::pair<const char*, std::string>> rows = {{"descriptor_kind", state.kind},
                                                           {"model", state.model},
                                                           {"width", std::to_string(state.width)}};
  if (state.match) rows.emplace_back("match", match_defaults_to_json(*state.match).dump());
  for (const auto& [key, value] : rows) {
    Statement s(connection_->db, path_,
                "INSERT OR REPLACE INTO featurebooster_state (key, value) VALUES (?, ?)");
    s.bind_text(1, key).bind_text(2, value);
    s.step();
  }
  if (descriptor_types_ && state.kind != "sift_uint8") {
    exec_sql(connection_->db, path_,
             "UPDATE descriptors SET type = " + std::to_string(kColmapUndefinedDescriptors) +
                 " WHERE image_id IN (SELECT image_id FROM images)");
  }
}

std::size_t ColmapDatabase::restore_original_descriptors() {
  if (!table_exists(connection_->db, path_, kOriginals)) {
    throw Error(path_ + ": holds no original descriptors to restore (not boosted)");
  }
  std::vector<image_t> ids;
  {
    Statement s(connection_->db, path_, std::string("SELECT image_id FROM ") + kOriginals);
    while (s.step()) ids.push_back(s.integer(0));
  }
  // colmap_boost 0.1.0's table has no type column: it could boost only databases without one.
  const bool typed = has_column(connection_->db, path_, kOriginals, "type");
  for (image_t id : ids)
    write_descriptors(id, read_blob(connection_->db, path_, kOriginals, id, typed));
  drop_project_tables();
  return ids.size();
}

void ColmapDatabase::drop_project_tables() {
  exec_sql(connection_->db, path_, "DROP TABLE IF EXISTS featurebooster_original_descriptors");
  exec_sql(connection_->db, path_, "DROP TABLE IF EXISTS featurebooster_state");
}

void ColmapDatabase::write_matches(image_t id1, image_t id2, const MatchList& matches) {
  std::vector<std::uint32_t> data;
  data.reserve(matches.size() * 2);
  const bool swap = id1 > id2;  // COLMAP stores matches from the smaller image id's side
  for (const auto& m : matches) {
    data.push_back(swap ? m[1] : m[0]);
    data.push_back(swap ? m[0] : m[1]);
  }
  Statement s(connection_->db, path_,
              "INSERT OR REPLACE INTO matches (pair_id, rows, cols, data) VALUES (?, ?, 2, ?)");
  s.bind(1, pair_id(id1, id2))
      .bind(2, static_cast<std::int64_t>(matches.size()))
      .bind_blob(3, data.data(), data.size() * 4);
  s.step();
}

MatchList ColmapDatabase::read_matches(image_t id1, image_t id2) const {
  Statement s(connection_->db, path_, "SELECT rows, cols, data FROM matches WHERE pair_id = ?");
  s.bind(1, pair_id(id1, id2));
  MatchList out;
  if (!s.step()) return out;
  const std::vector<unsigned char> data = s.blob(2);
  if (s.integer(1) != 2 || !blob_size_fits(s.integer(0), 2, 4, data.size())) {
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

namespace {

// A 3 x 3 double matrix blob (COLMAP writes them row by row); NULL or empty is absent.
std::optional<Eigen::Matrix3d> matrix_blob(const std::vector<unsigned char>& data) {
  if (data.size() != 9 * sizeof(double)) return std::nullopt;
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> m;
  std::memcpy(m.data(), data.data(), data.size());
  return Eigen::Matrix3d(m);
}

}  // namespace

std::optional<TwoViewGeometry> ColmapDatabase::read_two_view_geometry(image_t id1,
                                                                      image_t id2) const {
  Statement s(
      connection_->db, path_,
      "SELECT rows, cols, data, config, F, E, H FROM two_view_geometries WHERE pair_id = ?");
  s.bind(1, pair_id(id1, id2));
  if (!s.step()) return std::nullopt;
  TwoViewGeometry g;
  g.config = static_cast<int>(s.integer(3));
  const std::vector<unsigned char> data = s.blob(2);
  if ((s.integer(0) > 0 && s.integer(1) != 2) || !blob_size_fits(s.integer(0), 2, 4, data.size())) {
    throw Error(path_ + ": two-view geometry of pair " + std::to_string(pair_id(id1, id2)) +
                " is malformed");
  }
  g.inlier_matches.resize(data.size() / 8);
  if (!data.empty()) std::memcpy(g.inlier_matches.data(), data.data(), data.size());
  if (id1 > id2) {
    for (auto& m : g.inlier_matches) std::swap(m[0], m[1]);
  }
  g.F = matrix_blob(s.blob(4));
  g.E = matrix_blob(s.blob(5));
  g.H = matrix_blob(s.blob(6));
  return g;
}

void ColmapDatabase::delete_matches_and_geometries(image_t id1, image_t id2) {
  for (const char* table : {"matches", "two_view_geometries"}) {
    Statement s(connection_->db, path_, std::string("DELETE FROM ") + table + " WHERE pair_id = ?");
    s.bind(1, pair_id(id1, id2));
    s.step();
  }
}

void ColmapDatabase::clear_matches_and_geometries() {
  exec_sql(connection_->db, path_, "DELETE FROM matches");
  exec_sql(connection_->db, path_, "DELETE FROM two_view_geometries");
}

void ColmapDatabase::replace_pairs_from(const std::string& staging_path,
                                        const std::vector<std::pair<image_t, image_t>>& pairs,
                                        const std::function<void()>& check) {
  {
    Statement attach(connection_->db, path_, "ATTACH DATABASE ? AS featurebooster_staging");
    attach.bind_text(1, staging_path);
    attach.step();
  }
  // DETACH is refused inside the transaction that used the copy: it runs after it ends.
  struct Detach {
    sqlite3* db;
    ~Detach() {
      sqlite3_exec(db, "DETACH DATABASE featurebooster_staging", nullptr, nullptr, nullptr);
    }
  } detach{connection_->db};
  Transaction transaction(*this);
  if (check) check();
  exec_sql(connection_->db, path_,
           "CREATE TEMP TABLE featurebooster_pairs (pair_id INTEGER PRIMARY KEY)");
  for (const auto& [a, b] : pairs) {
    Statement s(connection_->db, path_,
                "INSERT OR IGNORE INTO temp.featurebooster_pairs VALUES (?)");
    s.bind(1, pair_id(a, b));
    s.step();
  }
  const std::string in_pairs = " WHERE pair_id IN (SELECT pair_id FROM temp.featurebooster_pairs)";
  for (const char* table : {"matches", "two_view_geometries"}) {
    // The columns this database has: a newer COLMAP may have added some to the copy.
    std::string columns;
    for (const std::string& c : column_names(connection_->db, path_, "main", table)) {
      columns += (columns.empty() ? "\"" : ", \"") + c + "\"";
    }
    exec_sql(connection_->db, path_, std::string("DELETE FROM main.") + table + in_pairs);
    exec_sql(connection_->db, path_,
             std::string("INSERT INTO main.") + table + " (" + columns + ") SELECT " + columns +
                 " FROM featurebooster_staging." + table + in_pairs);
  }
  exec_sql(connection_->db, path_, "DROP TABLE temp.featurebooster_pairs");
  transaction.commit();
}

std::int64_t ColmapDatabase::data_version() const {
  Statement s(connection_->db, path_, "PRAGMA main.data_version");
  s.step();
  return s.integer(0);
}

std::string ColmapDatabase::journal_mode() const {
  Statement s(connection_->db, path_, "PRAGMA main.journal_mode");
  s.step();
  return s.text(0);
}

std::int64_t ColmapDatabase::num_matched_pairs() const {
  Statement s(connection_->db, path_, "SELECT COUNT(*) FROM matches WHERE rows > 0");
  s.step();
  return s.integer(0);
}

std::vector<std::pair<image_t, image_t>> ColmapDatabase::matched_pairs() const {
  Statement s(connection_->db, path_,
              "SELECT pair_id FROM matches WHERE rows > 0 ORDER BY pair_id");
  std::vector<std::pair<image_t, image_t>> pairs;
  while (s.step()) pairs.push_back(image_ids_of_pair(s.integer(0)));
  return pairs;
}

std::int64_t ColmapDatabase::num_cameras_without_prior_focal_length() const {
  Statement s(connection_->db, path_, "SELECT COUNT(*) FROM cameras WHERE prior_focal_length = 0");
  s.step();
  return s.integer(0);
}

std::pair<std::int64_t, std::int64_t> ColmapDatabase::inlier_statistics() const {
  Statement s(connection_->db, path_,
              "SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM two_view_geometries WHERE rows > 0");
  s.step();
  return {s.integer(0), s.integer(1)};
}

ColmapDatabase::Transaction::Transaction(ColmapDatabase& db) : db_(db) {
  exec_sql(db_.connection_->db, db_.path_, "BEGIN IMMEDIATE");
}

ColmapDatabase::Transaction::~Transaction() {
  if (!done_) sqlite3_exec(db_.connection_->db, "ROLLBACK", nullptr, nullptr, nullptr);
}

void ColmapDatabase::Transaction::commit() {
  exec_sql(db_.connection_->db, db_.path_, "COMMIT");
  done_ = true;
}

ColmapDatabase::ReadTransaction::ReadTransaction(const ColmapDatabase& db) : db_(db) {
  exec_sql(db_.connection_->db, db_.path_, "BEGIN");
  // The snapshot starts at the first read, not at BEGIN.
  table_exists(db_.connection_->db, db_.path_, "images");
}

ColmapDatabase::ReadTransaction::~ReadTransaction() {
  sqlite3_exec(db_.connection_->db, "COMMIT", nullptr, nullptr, nullptr);
}

void ColmapDatabase::copy_to(const std::string& to) const {
  sqlite3* dest = nullptr;
  if (sqlite3_open_v2(to.c_str(), &dest, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
    sqlite3_close(dest);
    throw Error("cannot create database '" + to + "'");
  }
  sqlite3_busy_timeout(dest, kBusyTimeoutMs);
  sqlite3_backup* backup = sqlite3_backup_init(dest, "main", connection_->db, "main");
  const int rc = backup != nullptr ? sqlite3_backup_step(backup, -1) : SQLITE_ERROR;
  sqlite3_backup_finish(backup);
  const std::string message =
      rc == SQLITE_BUSY || rc == SQLITE_LOCKED ? sqlite_message(dest, rc) : sqlite3_errmsg(dest);
  sqlite3_close(dest);
  if (rc != SQLITE_DONE) throw Error("cannot copy '" + path_ + "' to '" + to + "': " + message);
}

void copy_database(const std::string& from, const std::string& to) {
  if (std::filesystem::exists(to)) throw Error("database '" + to + "' exists; remove it first");
  const ColmapDatabase source(from, ColmapDatabase::Mode::kReadOnly);
  detail::TemporaryFile tmp(to);
  source.copy_to(tmp.path());
  tmp.publish_no_replace();
}

}  // namespace featurebooster
