#include "featurebooster/eth_features.hpp"

#include <cmath>
#include <cstring>
#include <filesystem>

#include "featurebooster/colmap_database.hpp"
#include "featurebooster/colmap_steps.hpp"
#include "featurebooster/error.hpp"
#include "featurebooster/feature_files.hpp"
#include "featurebooster/geometry.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;

std::string path_for(const std::string& dir, const char* kind, const std::string& name) {
  return (fs::path(dir) / kind / (name + ".bin")).string();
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
  const DescriptorState state = db.descriptor_state();
  EthTransferSummary s;
  s.descriptor_kind = state.kind;
  for (const ColmapImage& image : db.images()) {
    const RowMatrixXf k = colmap_keypoints_to_four_columns(db.keypoints(image.image_id));
    const DescriptorBlob blob = db.descriptors(image.image_id);
    RowMatrixXf d;
    const MatchableDescriptors m = decode_descriptors(blob, state, "sift");
    if (m.binary) {
      d = bits_to_float_columns(m.bits);
    } else if (state.kind == "float32") {
      d = m.floats;
    } else {
      d = RowMatrixXu8(Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, blob.cols))
              .cast<float>();
    }
    for (const char* kind : {"keypoints", "descriptors"}) {
      fs::create_directories(fs::path(path_for(dir, kind, image.name)).parent_path());
    }
    write_feature_matrix(path_for(dir, "keypoints", image.name), k);
    write_feature_matrix(path_for(dir, "descriptors", image.name), d);
    ++s.num_images;
    s.num_keypoints += static_cast<std::size_t>(k.rows());
  }
  return s;
}

EthTransferSummary import_eth_features(const std::string& database_path, const std::string& dir,
                                       const std::string& descriptor_type) {
  ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadWrite);
  const std::vector<ColmapImage> images = db.images();
  // Read and check everything before the first write.
  std::vector<RowMatrixXf> keypoints;
  std::vector<DescriptorBlob> blobs;
  EthTransferSummary s;
  int width = 0;
  for (const ColmapImage& image : images) {
    const std::string kp = path_for(dir, "keypoints", image.name);
    const std::string de = path_for(dir, "descriptors", image.name);
    RowMatrixXf k = read_feature_matrix(kp);
    const RowMatrixXf d = read_feature_matrix(de);
    if (k.cols() != 2 && k.cols() != 4 && k.cols() != 6) {
      throw Error(kp + ": keypoints need 2, 4 or 6 columns, got " + std::to_string(k.cols()));
    }
    if (d.rows() != k.rows()) {
      throw Error(de + ": " + std::to_string(d.rows()) + " descriptors for " +
                  std::to_string(k.rows()) + " keypoints");
    }
    if (!k.allFinite() || !d.allFinite()) throw Error(de + ": NaN or infinite values");
    const std::string type = descriptor_type == "auto" ? detect_type(d) : descriptor_type;
    if (!s.descriptor_kind.empty() && (type != s.descriptor_kind || d.cols() != width)) {
      throw Error(de + ": " + type + " x " + std::to_string(d.cols()) + " differs from the " +
                  s.descriptor_kind + " x " + std::to_string(width) + " of earlier images");
    }
    s.descriptor_kind = type;
    width = static_cast<int>(d.cols());
    blobs.push_back(to_blob(d, type, de));
    keypoints.push_back(std::move(k));
  }
  ColmapDatabase::Transaction transaction(db);
  db.exec("DELETE FROM matches");
  db.exec("DELETE FROM two_view_geometries");
  db.exec("DROP TABLE IF EXISTS featurebooster_original_descriptors");
  db.exec("DROP TABLE IF EXISTS featurebooster_state");
  for (std::size_t i = 0; i < images.size(); ++i) {
    db.write_keypoints(images[i].image_id, keypoints[i]);
    db.write_descriptors(images[i].image_id, blobs[i]);
    s.num_keypoints += static_cast<std::size_t>(keypoints[i].rows());
  }
  if (s.descriptor_kind != "sift_uint8" && !s.descriptor_kind.empty()) {
    db.set_descriptor_state({s.descriptor_kind, "imported", width});
  }
  transaction.commit();
  s.num_images = images.size();
  return s;
}

}  // namespace featurebooster
