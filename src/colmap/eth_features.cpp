#include "featurebooster/colmap/eth_features.hpp"

#include <cmath>
#include <cstring>
#include <filesystem>

#include "featurebooster/colmap/database.hpp"
#include "featurebooster/colmap/eth_feature_matrix.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/recipes.hpp"
#include "output_files.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;

// DIR/KIND/NAME.bin; names are data from the database, never allowed to leave DIR/KIND.
std::string path_for(const std::string& dir, const char* kind, const std::string& name) {
  return detail::path_under((fs::path(dir) / kind).string(), name, ".bin");
}

// The folders an export creates, removed again (when empty) unless the export completes.
class CreatedFolders {
 public:
  CreatedFolders() = default;
  CreatedFolders(const CreatedFolders&) = delete;
  CreatedFolders& operator=(const CreatedFolders&) = delete;
  ~CreatedFolders() {
    std::error_code ec;
    for (auto it = made_.rbegin(); !kept_ && it != made_.rend(); ++it) fs::remove(*it, ec);
  }
  void create(const fs::path& folder) {
    std::vector<fs::path> missing;
    for (fs::path p = folder; !p.empty() && !fs::exists(p); p = p.parent_path()) {
      missing.push_back(p);
    }
    fs::create_directories(folder);
    made_.insert(made_.end(), missing.rbegin(), missing.rend());
  }
  void keep() { kept_ = true; }

 private:
  std::vector<fs::path> made_;
  bool kept_ = false;
};

// Imported ETH keypoints (x, y, scale, orientation) in the layout the database had: where it
// held the same keypoints (count and positions), they stay exactly as they were, so COLMAP's
// 6-column affine shapes survive a round trip; other keypoints take the database's width, 6
// columns by the isotropic shape of scale and orientation (as COLMAP builds it).
RowMatrixXf in_database_layout(const RowMatrixXf& existing, const RowMatrixXf& imported) {
  if (existing.rows() == imported.rows() && existing.rows() > 0 &&
      existing.leftCols(2) == imported.leftCols(2) &&
      (imported.cols() == 2 || colmap_keypoints_to_four_columns(existing).rightCols(2).isApprox(
                                   imported.rightCols(imported.cols() - 2).leftCols(2), 1e-5F))) {
    return existing;
  }
  if (existing.cols() != 6 || imported.cols() != 4) return imported;
  RowMatrixXf k(imported.rows(), 6);
  k.leftCols(2) = imported.leftCols(2);
  for (Eigen::Index i = 0; i < k.rows(); ++i) {
    const float scale = imported(i, 2);
    const float orientation = imported(i, 3);
    k(i, 2) = scale * std::cos(orientation);
    k(i, 3) = -scale * std::sin(orientation);
    k(i, 4) = scale * std::sin(orientation);
    k(i, 5) = scale * std::cos(orientation);
  }
  return k;
}

bool all_in(const RowMatrixXf& d, bool (*ok)(float)) {
  for (Eigen::Index i = 0; i < d.size(); ++i) {
    if (!ok(d.data()[i])) return false;
  }
  return true;
}

std::string detect_type(const RowMatrixXf& d) {
  if (d.cols() == 128 &&
      all_in(d, [](float v) { return v >= 0.0F && v <= 255.0F && v == std::floor(v); })) {
    return "sift_uint8";
  }
  if (d.cols() % 8 == 0 && all_in(d, [](float v) { return v == 0.0F || v == 1.0F; })) {
    return "binary";
  }
  return "float32";
}

DescriptorBlob to_blob(const RowMatrixXf& d, const std::string& type, const std::string& where) {
  DescriptorBlob b;
  b.rows = d.rows();
  if (type == "sift_uint8") {
    if (!all_in(d, [](float v) { return v >= 0.0F && v <= 255.0F; })) {
      throw Error(where + ": SIFT values must lie in 0..255");
    }
    b.cols = d.cols();
    b.data.resize(static_cast<std::size_t>(d.size()));
    for (Eigen::Index i = 0; i < d.size(); ++i) {
      b.data[static_cast<std::size_t>(i)] = static_cast<unsigned char>(std::lround(d.data()[i]));
    }
  } else if (type == "binary") {
    const RowMatrixXu8 bits = pack_signs((d.array() - 0.5F).matrix());
    b.cols = bits.cols();
    b.data.assign(bits.data(), bits.data() + bits.size());
  } else if (type == "float32") {
    b.cols = d.cols() * 4;
    b.data.resize(static_cast<std::size_t>(d.size()) * 4);
    if (d.size() > 0) std::memcpy(b.data.data(), d.data(), b.data.size());
  } else {
    throw Error("unknown descriptor type '" + type + "' (auto, sift_uint8, float32, binary)");
  }
  return b;
}

}  // namespace

EthTransferSummary export_eth_features(const std::string& database_path, const std::string& dir) {
  const ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadOnly);
  const ColmapDatabase::ReadTransaction snapshot(db);
  const DescriptorState state = db.descriptor_state();
  EthTransferSummary s;
  s.descriptor_kind = state.kind;
  // Every file goes to a temporary name first; the files are put in place only once all of
  // them are written, so a failure (a bad image, a full disk) leaves nothing behind.
  CreatedFolders folders;
  std::vector<detail::TemporaryFile> files;
  for (const ColmapImage& image : db.images()) {
    const RowMatrixXf k = colmap_keypoints_to_four_columns(db.keypoints(image.image_id));
    const DescriptorBlob blob = db.descriptors(image.image_id);
    RowMatrixXf d;
    const MatchableDescriptors m = decode_descriptors(blob, state, "sift", image.name);
    if (m.binary) {
      d = bits_to_float_columns(m.bits);
    } else if (state.kind == "float32") {
      d = m.floats;
    } else {
      d = RowMatrixXu8(Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, 128))
              .cast<float>();
    }
    const std::pair<const char*, const RowMatrixXf*> outputs[] = {{"keypoints", &k},
                                                                  {"descriptors", &d}};
    for (const auto& [kind, matrix] : outputs) {
      const std::string path = path_for(dir, kind, image.name);
      folders.create(fs::path(path).parent_path());
      files.emplace_back(path);
      write_feature_matrix(files.back().path(), *matrix);
    }
    ++s.num_images;
    s.num_keypoints += static_cast<std::size_t>(k.rows());
  }
  for (detail::TemporaryFile& file : files) file.publish_replacing();
  folders.keep();
  return s;
}

EthTransferSummary import_eth_features(const std::string& database_path, const std::string& dir,
                                       const std::string& descriptor_type) {
  ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadWrite);
  // Under the write lock from the first read: what is checked is what gets replaced.
  ColmapDatabase::Transaction transaction(db);
  const std::vector<ColmapImage> images = db.images();
  // Read and check everything before the first write.
  struct ImageFiles {
    std::string descriptors_path;
    RowMatrixXf keypoints;
    RowMatrixXf descriptors;
  };
  std::vector<ImageFiles> files;
  for (const ColmapImage& image : images) {
    const std::string kp = path_for(dir, "keypoints", image.name);
    const std::string de = path_for(dir, "descriptors", image.name);
    ImageFiles f{de, read_feature_matrix(kp), read_feature_matrix(de)};
    if (f.keypoints.cols() != 2 && f.keypoints.cols() != 4 && f.keypoints.cols() != 6) {
      throw Error(kp + ": keypoints need 2, 4 or 6 columns, got " +
                  std::to_string(f.keypoints.cols()));
    }
    if (f.descriptors.cols() == 0) throw Error(de + ": descriptors of 0 columns");
    if (f.descriptors.rows() != f.keypoints.rows()) {
      throw Error(de + ": " + std::to_string(f.descriptors.rows()) + " descriptors for " +
                  std::to_string(f.keypoints.rows()) + " keypoints");
    }
    if (!f.keypoints.allFinite() || !f.descriptors.allFinite()) {
      throw Error(de + ": NaN or infinite values");
    }
    files.push_back(std::move(f));
  }
  // One type for all images, detected from the first that has features (featureless images
  // fit any type).
  EthTransferSummary s;
  s.descriptor_kind = descriptor_type;
  if (descriptor_type == "auto") {
    s.descriptor_kind = files.empty()                             ? "sift_uint8"
                        : files.front().descriptors.cols() == 128 ? "sift_uint8"
                                                                  : "float32";
    for (const ImageFiles& f : files) {
      if (f.descriptors.rows() > 0) {
        s.descriptor_kind = detect_type(f.descriptors);
        break;
      }
    }
  }
  const int width = files.empty() ? 0 : static_cast<int>(files.front().descriptors.cols());
  std::vector<RowMatrixXf> keypoints;
  std::vector<DescriptorBlob> blobs;
  for (std::size_t i = 0; i < files.size(); ++i) {
    const ImageFiles& f = files[i];
    const std::string type = descriptor_type != "auto" || f.descriptors.rows() == 0
                                 ? s.descriptor_kind
                                 : detect_type(f.descriptors);
    if (type != s.descriptor_kind || f.descriptors.cols() != width) {
      throw Error(f.descriptors_path + ": " + type + " x " + std::to_string(f.descriptors.cols()) +
                  " differs from the " + s.descriptor_kind + " x " + std::to_string(width) +
                  " of earlier images");
    }
    if (type == "binary" && width % 8 != 0) {
      throw Error(f.descriptors_path + ": binary descriptors need a multiple of 8 columns, got " +
                  std::to_string(width));
    }
    if (type == "sift_uint8" && width != 128) {
      throw Error(f.descriptors_path + ": SIFT descriptors have 128 columns, got " +
                  std::to_string(width));
    }
    blobs.push_back(to_blob(f.descriptors, type, f.descriptors_path));
    keypoints.push_back(in_database_layout(db.keypoints(images[i].image_id), f.keypoints));
  }
  db.clear_matches_and_geometries();  // they index the keypoints being replaced
  db.drop_project_tables();
  for (std::size_t i = 0; i < images.size(); ++i) {
    db.write_keypoints(images[i].image_id, keypoints[i]);
    db.write_descriptors(images[i].image_id, blobs[i]);
    s.num_keypoints += static_cast<std::size_t>(keypoints[i].rows());
  }
  if (s.descriptor_kind != "sift_uint8") {
    db.set_descriptor_state({s.descriptor_kind, "imported", width, std::nullopt});
  }
  transaction.commit();
  s.num_images = images.size();
  return s;
}

}  // namespace featurebooster
