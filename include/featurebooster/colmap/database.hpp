#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/types.hpp"

namespace featurebooster {

using image_t = std::int64_t;

// COLMAP's pair id: 2147483647 * min(id1, id2) + max(id1, id2).
std::int64_t pair_id(image_t id1, image_t id2);
std::pair<image_t, image_t> image_ids_of_pair(std::int64_t pair_id);

struct ColmapImage {
  image_t image_id = 0;
  std::string name;
  std::int64_t camera_id = 0;
  int width = 0;
  int height = 0;
};

// COLMAP 4's descriptors.type: which extractor wrote a row (its FeatureExtractorType). COLMAP's
// matchers refuse rows of another type, so boosted rows say UNDEFINED.
constexpr int kColmapUndefinedDescriptors = -1;
constexpr int kColmapSiftDescriptors = 0;
constexpr int kColmapAlikedN16RotDescriptors = 1;
constexpr int kColmapAlikedN32Descriptors = 2;
// "SIFT", "ALIKED_N16ROT", "ALIKED_N32", "UNDEFINED", or "type N" for one COLMAP adds later.
std::string colmap_descriptor_type_name(int type);

// A descriptors row blob as COLMAP stores it: rows x cols bytes.
struct DescriptorBlob {
  std::int64_t rows = 0;
  std::int64_t cols = 0;
  std::vector<unsigned char> data;
  std::optional<int> type;  // descriptors.type; empty where the column does not exist (< 4.0)
};

// A row of two_view_geometries. What COLMAP left NULL (or empty) is absent.
struct TwoViewGeometry {
  int config = 0;  // COLMAP's TwoViewGeometry::ConfigurationType (0: undefined, 2: calibrated...)
  MatchList inlier_matches;
  std::optional<Eigen::Matrix3d> F;
  std::optional<Eigen::Matrix3d> E;
  std::optional<Eigen::Matrix3d> H;
};

// What the descriptors table holds, recorded in our table featurebooster_state.
struct DescriptorState {
  std::string kind = "sift_uint8";  // "sift_uint8" (COLMAP's own), "float32" or "binary"
  std::string model;                // the booster's name, empty for raw SIFT
  int width = 128;                  // floats per descriptor, or bits
  // The booster's own match defaults, stored by `boost`: a model that is not in the registry
  // keeps its ratio or distance test. Unset where colmap_boost 0.1.0 boosted, and for imports.
  std::optional<MatchDefaults> match;
};

// A small typed layer over a COLMAP SQLite database. Works on the schemas of COLMAP 3.8 to 4.1
// (3.10's pose_priors, 3.12's rigs and frames, 4.0's descriptors.type) and newer ones: only the
// tables and columns it needs are touched, nothing is recreated, and the journal mode the
// database has (COLMAP's WAL, or rollback) is never changed.
class ColmapDatabase {
 public:
  enum class Mode { kReadOnly, kReadWrite };
  ColmapDatabase(const std::string& path, Mode mode);
  ~ColmapDatabase();
  ColmapDatabase(const ColmapDatabase&) = delete;
  ColmapDatabase& operator=(const ColmapDatabase&) = delete;

  const std::string& path() const { return path_; }
  // Every image with its camera's size; an image whose camera row is missing is an error.
  std::vector<ColmapImage> images() const;
  RowMatrixXf keypoints(image_t image_id) const;  // N x 2, 4 or 6 float32 columns
  void write_keypoints(image_t image_id, const RowMatrixXf& keypoints);
  DescriptorBlob descriptors(image_t image_id) const;
  // Where descriptors.type exists, writes blob.type (SIFT when empty).
  void write_descriptors(image_t image_id, const DescriptorBlob& blob);
  // Whether descriptors has COLMAP 4's type column.
  bool has_descriptor_types() const { return descriptor_types_; }

  DescriptorState descriptor_state() const;
  bool is_boosted() const;
  // Marks the database as boosted; the original descriptors (and type) go to our own table.
  void save_original_descriptors(image_t image_id, const DescriptorBlob& blob);
  // Records what the descriptors table holds; for anything but COLMAP SIFT, also sets every
  // image's descriptors.type (where it exists) to UNDEFINED, so that COLMAP refuses to match them.
  void set_descriptor_state(const DescriptorState& state);
  // Puts the original descriptors (and types) back and removes the project's tables.
  std::size_t restore_original_descriptors();
  // Removes the project's tables without restoring (their descriptors were replaced).
  void drop_project_tables();

  // Matches (uint32 index pairs) for id1 < id2 or id1 > id2; stored as COLMAP does.
  void write_matches(image_t id1, image_t id2, const MatchList& matches);
  MatchList read_matches(image_t id1, image_t id2) const;
  // The pair's verified geometry, inliers swapped like read_matches; empty when there is none.
  std::optional<TwoViewGeometry> read_two_view_geometry(image_t id1, image_t id2) const;
  void delete_matches_and_geometries(image_t id1, image_t id2);
  void clear_matches_and_geometries();
  // In one transaction of its own: runs `check` (which may throw to write nothing), then replaces
  // the matches and two-view geometries of `pairs` by those `staging_path` (a copy of this
  // database) holds for them.
  void replace_pairs_from(const std::string& staging_path,
                          const std::vector<std::pair<image_t, image_t>>& pairs,
                          const std::function<void()>& check);
  std::int64_t num_matched_pairs() const;
  // The pairs with at least one match, (smaller id, larger id), ordered by pair id.
  std::vector<std::pair<image_t, image_t>> matched_pairs() const;
  // Cameras whose prior_focal_length is 0 (no EXIF focal length): COLMAP 4's global mapper wants
  // view_graph_calibrator to estimate theirs first.
  std::int64_t num_cameras_without_prior_focal_length() const;
  // Pairs with verified inliers and their total number of inlier matches.
  std::pair<std::int64_t, std::int64_t> inlier_statistics() const;
  // Changes whenever another connection commits to the database (PRAGMA data_version).
  std::int64_t data_version() const;
  std::string journal_mode() const;

  // BEGIN IMMEDIATE ... COMMIT: the write lock is taken before the first read, so checks and
  // reads see what the write will change. A second writer waits (busy timeout), then sees what
  // the first committed. Rolls back when destroyed uncommitted (errors, exceptions).
  class Transaction {
   public:
    explicit Transaction(ColmapDatabase& db);
    ~Transaction();
    Transaction(const Transaction&) = delete;
    Transaction& operator=(const Transaction&) = delete;
    void commit();

   private:
    ColmapDatabase& db_;
    bool done_ = false;
  };

  // One consistent snapshot for a sequence of reads (BEGIN; first read; ... COMMIT).
  class ReadTransaction {
   public:
    explicit ReadTransaction(const ColmapDatabase& db);
    ~ReadTransaction();
    ReadTransaction(const ReadTransaction&) = delete;
    ReadTransaction& operator=(const ReadTransaction&) = delete;

   private:
    const ColmapDatabase& db_;
  };

  // Copies the database (SQLite's online backup) to the existing, empty file `to`; inside a
  // ReadTransaction the copy is that transaction's snapshot.
  void copy_to(const std::string& to) const;

 private:
  struct Connection;  // the SQLite handle, known only to database.cpp
  std::string path_;
  std::unique_ptr<Connection> connection_;
  bool descriptor_types_ = false;
};

// Copies a database with SQLite's online backup (a consistent snapshot) to a new file `to`,
// written under a temporary name and published only when complete; an existing `to` is refused.
void copy_database(const std::string& from, const std::string& to);

}  // namespace featurebooster
