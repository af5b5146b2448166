#include "featurebooster/colmap/hloc_files.hpp"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <tuple>
#include <utility>
#include <vector>

#include "featurebooster/colmap/database.hpp"
#include "featurebooster/colmap/eth_feature_matrix.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/recipes.hpp"
#include "output_files.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// HDF5 plumbing: errors become featurebooster::Error, handles close themselves.

// The library prints its error stack to stderr unless told not to; we report errors ourselves.
void silence_hdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// The most specific message on HDF5's error stack (which is then cleared).
std::string hdf5_message() {
  std::string message;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* e, void* out) -> herr_t {
        if (n == 0 && e->desc != nullptr) *static_cast<std::string*>(out) = e->desc;
        return 0;
      },
      &message);
  H5Eclear2(H5E_DEFAULT);
  return message.empty() ? "HDF5 error" : message;
}

void check(herr_t status, const std::string& what) {
  if (status < 0) throw Error(what + ": " + hdf5_message());
}

// An HDF5 identifier and the function that closes it.
class Handle {
 public:
  Handle(hid_t id, herr_t (*close)(hid_t), const std::string& what) : id_(id), close_(close) {
    if (id_ < 0) throw Error(what + ": " + hdf5_message());
  }
  ~Handle() {
    if (id_ >= 0) close_(id_);
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& other) noexcept : id_(other.id_), close_(other.close_) { other.id_ = -1; }
  Handle& operator=(Handle&& other) noexcept {
    std::swap(id_, other.id_);
    std::swap(close_, other.close_);
    return *this;
  }
  hid_t get() const { return id_; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

// A name's '/'-separated parts; empty and "." parts would make HDF5 paths mean something else.
std::vector<std::string> path_parts(const std::string& name) {
  std::vector<std::string> parts;
  std::size_t begin = 0;
  while (true) {
    const std::size_t end = name.find('/', begin);
    parts.push_back(name.substr(begin, end - begin));
    if (parts.back().empty() || parts.back() == ".") {
      throw Error("image name '" + name +
                  "' has an empty or '.' part; it cannot name an HDF5 group");
    }
    if (end == std::string::npos) return parts;
    begin = end + 1;
  }
}

// Whether `path` (nested, '/'-separated) leads to an object; asked part by part, since HDF5
// refuses to look through a missing intermediate group.
bool has_path(hid_t location, const std::string& path) {
  std::string prefix;
  for (const std::string& part : path_parts(path)) {
    prefix += (prefix.empty() ? "" : "/") + part;
    const htri_t exists = H5Lexists(location, prefix.c_str(), H5P_DEFAULT);
    check(exists, "cannot look up '" + prefix + "'");
    if (exists == 0) return false;
  }
  return true;
}

// The group at `path`, creating the groups on the way that are missing.
Handle open_or_create_group(hid_t location, const std::string& path) {
  Handle group(H5Gopen2(location, "/", H5P_DEFAULT), H5Gclose, "cannot open the root group");
  for (const std::string& part : path_parts(path)) {
    const htri_t exists = H5Lexists(group.get(), part.c_str(), H5P_DEFAULT);
    check(exists, "cannot look up group '" + path + "'");
    group = Handle(
        exists > 0 ? H5Gopen2(group.get(), part.c_str(), H5P_DEFAULT)
                   : H5Gcreate2(group.get(), part.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
        H5Gclose, "cannot make group '" + path + "'");
  }
  return group;
}

// The names of a group's members, in name order.
std::vector<std::string> member_names(hid_t group, const std::string& where) {
  H5G_info_t info;
  check(H5Gget_info(group, &info), where + ": cannot list the group");
  std::vector<std::string> names;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t size =
        H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (size < 0) throw Error(where + ": cannot list the group: " + hdf5_message());
    std::string name(static_cast<std::size_t>(size) + 1, '\0');
    H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(),
                       H5P_DEFAULT);
    name.resize(static_cast<std::size_t>(size));
    names.push_back(std::move(name));
  }
  return names;
}

bool is_group(hid_t location, const std::string& name, const std::string& where) {
  const Handle object(H5Oopen(location, name.c_str(), H5P_DEFAULT), H5Oclose,
                      where + ": cannot open '" + name + "'");
  return H5Iget_type(object.get()) == H5I_GROUP;
}

// Writes `data` (dims in C order) as a new dataset of `file_type`, given in `memory_type`.
void write_dataset(hid_t group, const char* name, hid_t memory_type, hid_t file_type,
                   const std::vector<hsize_t>& dims, const void* data, const std::string& where) {
  const Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                     H5Sclose, where + ": cannot describe '" + name + "'");
  const Handle dataset(
      H5Dcreate2(group, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
      H5Dclose, where + ": cannot create '" + name + "'");
  hsize_t count = 1;
  for (const hsize_t d : dims) count *= d;
  if (count > 0) {
    check(H5Dwrite(dataset.get(), memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data),
          where + ": cannot write '" + name + "'");
  }
}

// A dataset opened for reading, with its shape and the kind of its elements.
struct Dataset {
  Dataset(Handle h, std::string w) : handle(std::move(h)), where(std::move(w)) {}
  Handle handle;
  std::string where;  // "FILE: image 'NAME': 'DATASET'", for errors
  std::vector<hsize_t> dims;
  H5T_class_t type_class = H5T_NO_CLASS;
  std::size_t type_size = 0;
  bool is_signed = false;

  std::size_t count() const {
    std::size_t n = 1;
    for (const hsize_t d : dims) n *= static_cast<std::size_t>(d);
    return n;
  }
  std::string shape() const {
    std::string s;
    for (const hsize_t d : dims) s += (s.empty() ? "" : " x ") + std::to_string(d);
    return s.empty() ? "a scalar" : s;
  }
  std::string type_name() const {
    const std::string bits = std::to_string(type_size * 8);
    if (type_class == H5T_FLOAT) return "float" + bits;
    if (type_class == H5T_INTEGER) return (is_signed ? "int" : "uint") + bits;
    return "a non-numeric type";
  }
  // Every element converted by HDF5 to `memory_type` (T's native type).
  template <typename T>
  std::vector<T> read(hid_t memory_type) const {
    std::vector<T> values(count());
    if (!values.empty()) {
      check(H5Dread(handle.get(), memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()),
            where + ": cannot read");
    }
    return values;
  }
};

Dataset open_dataset(hid_t group, const char* name, const std::string& where) {
  const std::string what = where + "'" + name + "'";
  Dataset d{Handle(H5Dopen2(group, name, H5P_DEFAULT), H5Dclose, what + ": cannot open"), what};
  const Handle space(H5Dget_space(d.handle.get()), H5Sclose, what + ": cannot read its shape");
  const int rank = H5Sget_simple_extent_ndims(space.get());
  check(rank, what + ": cannot read its shape");
  d.dims.resize(static_cast<std::size_t>(rank));
  check(H5Sget_simple_extent_dims(space.get(), d.dims.data(), nullptr),
        what + ": cannot read its shape");
  const Handle type(H5Dget_type(d.handle.get()), H5Tclose, what + ": cannot read its type");
  d.type_class = H5Tget_class(type.get());
  d.type_size = H5Tget_size(type.get());
  d.is_signed = d.type_class == H5T_INTEGER && H5Tget_sign(type.get()) == H5T_SGN_2;
  return d;
}

bool has_member(hid_t group, const char* name, const std::string& where) {
  const htri_t exists = H5Lexists(group, name, H5P_DEFAULT);
  check(exists, where + "cannot look up '" + name + "'");
  return exists > 0;
}

// An HDF5 file, created (truncating) or opened read-only.
Handle create_file(const std::string& path) {
  return Handle(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose,
                "cannot create HDF5 file '" + path + "'");
}
Handle open_file(const std::string& path) {
  return Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose,
                "cannot open HDF5 file '" + path + "'");
}

// ---------------------------------------------------------------------------------------------
// hloc's conventions.

constexpr float kHlocOriginShift = 0.5F;  // COLMAP's pixel centre (0.5, 0.5) is hloc's (0, 0)
constexpr double kDegreesPerRadian = 180.0 / 3.14159265358979323846;

// hloc's names_to_pair: the two names, '/' in each replaced by '-', joined by `separator` ('/';
// hloc's older files used '_').
std::string pair_part(std::string name) {
  std::replace(name.begin(), name.end(), '/', '-');
  return name;
}

// D x N, the transpose of COLMAP's rows: uint8 for raw SIFT, float32 otherwise (binary as one
// 0 / 1 row per bit).
struct HlocDescriptors {
  RowMatrixXu8 sift;
  RowMatrixXf floats;
};

HlocDescriptors hloc_descriptors(const DescriptorBlob& blob, const DescriptorState& state,
                                 const std::string& image) {
  // decode_descriptors checks the blob against what the database says it holds.
  const MatchableDescriptors m = decode_descriptors(blob, state, "sift", image);
  HlocDescriptors out;
  if (state.kind == "sift_uint8") {
    out.sift = Eigen::Map<const RowMatrixXu8>(blob.data.data(), blob.rows, 128).transpose();
  } else if (m.binary) {
    out.floats = blob.rows == 0 ? RowMatrixXf(state.width, 0)
                                : RowMatrixXf(bits_to_float_columns(m.bits).transpose());
  } else {
    out.floats = blob.rows == 0 ? RowMatrixXf(state.width, 0) : RowMatrixXf(m.floats.transpose());
  }
  return out;
}

void write_image_group(hid_t file, const ColmapImage& image, const RowMatrixXf& colmap_keypoints,
                       const HlocDescriptors& descriptors, const std::string& where) {
  const Handle group = open_or_create_group(file, image.name);
  const RowMatrixXf k = colmap_keypoints_to_four_columns(colmap_keypoints);
  const auto n = static_cast<hsize_t>(k.rows());
  const RowMatrixXf xy = k.leftCols(2).array() - kHlocOriginShift;
  write_dataset(group.get(), "keypoints", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n, 2}, xy.data(),
                where);
  if (colmap_keypoints.cols() > 2) {  // 2-column keypoints have no scale or orientation
    const Eigen::VectorXf scales = k.col(2);
    const Eigen::VectorXf oris = k.col(3) * static_cast<float>(kDegreesPerRadian);
    write_dataset(group.get(), "scales", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n}, scales.data(),
                  where);
    write_dataset(group.get(), "oris", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n}, oris.data(), where);
  }
  if (descriptors.floats.rows() > 0) {
    write_dataset(group.get(), "descriptors", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE,
                  {static_cast<hsize_t>(descriptors.floats.rows()), n}, descriptors.floats.data(),
                  where);
  } else {
    write_dataset(group.get(), "descriptors", H5T_NATIVE_UINT8, H5T_STD_U8LE,
                  {static_cast<hsize_t>(descriptors.sift.rows()), n}, descriptors.sift.data(),
                  where);
  }
  const std::int64_t size[2] = {image.width, image.height};
  write_dataset(group.get(), "image_size", H5T_NATIVE_INT64, H5T_STD_I64LE, {2}, size, where);
}

// matches0 / matching_scores0 of one pair, from the first image's side.
void write_pair_group(hid_t file, const std::string& pair, std::size_t n0, std::size_t n1,
                      const MatchList& matches, const std::string& where) {
  std::vector<std::int32_t> matches0(n0, -1);
  std::vector<float> scores0(n0, 0.0F);
  for (const auto& [i, j] : matches) {
    if (i >= n0 || j >= n1) {
      throw Error(where + ": match (" + std::to_string(i) + ", " + std::to_string(j) +
                  ") is outside the images' " + std::to_string(n0) + " and " + std::to_string(n1) +
                  " keypoints");
    }
    if (matches0[i] != -1 && matches0[i] != static_cast<std::int32_t>(j)) {
      throw Error(where + ": keypoint " + std::to_string(i) +
                  " has two matches; hloc's matches0 holds one match per keypoint");
    }
    matches0[i] = static_cast<std::int32_t>(j);
    scores0[i] = 1.0F;
  }
  const Handle group = open_or_create_group(file, pair);
  write_dataset(group.get(), "matches0", H5T_NATIVE_INT32, H5T_STD_I32LE, {n0}, matches0.data(),
                where);
  write_dataset(group.get(), "matching_scores0", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {n0},
                scores0.data(), where);
}

// Each image's pair-name part, refusing two images that share one (hloc could not tell them
// apart in a matches file).
std::map<std::string, std::vector<std::size_t>> images_by_pair_part(
    const std::vector<ColmapImage>& images) {
  std::map<std::string, std::vector<std::size_t>> by_part;
  for (std::size_t i = 0; i < images.size(); ++i) by_part[pair_part(images[i].name)].push_back(i);
  return by_part;
}

// Writes every non-empty row of the matches table (COLMAP's pairs, smaller image id first).
std::pair<std::size_t, std::size_t> export_matches(const ColmapDatabase& db,
                                                   const std::vector<ColmapImage>& images,
                                                   const std::vector<std::size_t>& num_keypoints,
                                                   hid_t file, const std::string& path) {
  for (const auto& [part, owners] : images_by_pair_part(images)) {
    if (owners.size() > 1) {
      throw Error("images '" + images[owners[0]].name + "' and '" + images[owners[1]].name +
                  "' have one hloc pair name '" + part + "'; rename one to write matches");
    }
  }
  std::size_t num_pairs = 0;
  std::size_t num_matches = 0;
  std::map<image_t, std::size_t> index_of;
  for (std::size_t i = 0; i < images.size(); ++i) index_of[images[i].image_id] = i;
  // matched_pairs() puts the smaller id first, as COLMAP stores a pair's matches.
  for (const auto& [id1, id2] : db.matched_pairs()) {
    const auto a = index_of.find(id1);
    const auto b = index_of.find(id2);
    if (a == index_of.end() || b == index_of.end()) {
      throw Error(db.path() + ": matches of images " + std::to_string(id1) + " and " +
                  std::to_string(id2) + ", which the images table lacks");
    }
    const MatchList matches = db.read_matches(id1, id2);
    const std::string pair =
        pair_part(images[a->second].name) + "/" + pair_part(images[b->second].name);
    write_pair_group(file, pair, num_keypoints[a->second], num_keypoints[b->second], matches,
                     path + ": pair '" + pair + "'");
    ++num_pairs;
    num_matches += matches.size();
  }
  return {num_pairs, num_matches};
}

// ---------------------------------------------------------------------------------------------
// Import.

// One image's features as read from the file (COLMAP's origin, rows per keypoint).
struct ImageFeatures {
  RowMatrixXf keypoints;             // N x 2, or N x 4 with scales and oris
  std::optional<RowMatrixXu8> sift;  // N x D, for uint8 files
  RowMatrixXf floats;                // N x D, for float files
  std::string where;                 // "FILE: image 'NAME': "
};

void require_floats(const Dataset& d, std::size_t rank, const std::string& expected) {
  if (d.type_class != H5T_FLOAT || d.dims.size() != rank) {
    throw Error(d.where + " must be " + expected + ", got " + d.shape() + " " + d.type_name());
  }
}

RowMatrixXf read_keypoints(hid_t group, const std::string& where) {
  const Dataset k = open_dataset(group, "keypoints", where);
  require_floats(k, 2, "N x 2 floats");
  if (k.dims[1] != 2) throw Error(k.where + " must be N x 2 floats, got " + k.shape());
  const auto n = static_cast<Eigen::Index>(k.dims[0]);
  const std::vector<float> xy = k.read<float>(H5T_NATIVE_FLOAT);
  const bool scaled = has_member(group, "scales", where) && has_member(group, "oris", where);
  RowMatrixXf out(n, scaled ? 4 : 2);
  out.leftCols(2) = Eigen::Map<const RowMatrixXf>(xy.data(), n, 2).array() + kHlocOriginShift;
  if (scaled) {
    const char* names[2] = {"scales", "oris"};
    for (int c = 0; c < 2; ++c) {
      const Dataset d = open_dataset(group, names[c], where);
      require_floats(d, 1, "N floats");
      if (d.dims[0] != k.dims[0]) {
        throw Error(d.where + " has " + d.shape() + " values for " + std::to_string(n) +
                    " keypoints");
      }
      const std::vector<float> v = d.read<float>(H5T_NATIVE_FLOAT);
      out.col(2 + c) = Eigen::Map<const Eigen::VectorXf>(v.data(), n);
    }
    out.col(3) /= static_cast<float>(kDegreesPerRadian);
  }
  if (!out.allFinite()) throw Error(k.where + " holds NaN or infinite values");
  return out;
}

void read_descriptors(hid_t group, ImageFeatures& f) {
  const Dataset d = open_dataset(group, "descriptors", f.where);
  const auto n = static_cast<hsize_t>(f.keypoints.rows());
  if (d.dims.size() != 2 || d.dims[1] != n || d.dims[0] == 0) {
    throw Error(d.where + " must be D x N with N = " + std::to_string(n) +
                " keypoints (hloc stores descriptors transposed), got " + d.shape());
  }
  const auto rows = static_cast<Eigen::Index>(d.dims[0]);
  const auto cols = static_cast<Eigen::Index>(d.dims[1]);
  if (d.type_class == H5T_FLOAT) {
    const std::vector<float> v = d.read<float>(H5T_NATIVE_FLOAT);
    f.floats = Eigen::Map<const RowMatrixXf>(v.data(), rows, cols).transpose();
    if (!f.floats.allFinite()) throw Error(d.where + " holds NaN or infinite values");
  } else if (d.type_class == H5T_INTEGER && d.type_size == 1 && !d.is_signed) {
    if (rows != 128) throw Error(d.where + ": uint8 descriptors are SIFT's 128, got " + d.shape());
    const std::vector<std::uint8_t> v = d.read<std::uint8_t>(H5T_NATIVE_UINT8);
    f.sift = Eigen::Map<const RowMatrixXu8>(v.data(), rows, cols).transpose();
  } else {
    throw Error(d.where + " must be float (any width) or uint8 (SIFT), got " + d.type_name());
  }
}

// image_size, where the file has it, must be the size of the image's camera.
void check_image_size(hid_t group, const ColmapImage& image, const std::string& where) {
  if (!has_member(group, "image_size", where) || image.width <= 0 || image.height <= 0) return;
  const Dataset d = open_dataset(group, "image_size", where);
  if (d.count() != 2 || (d.type_class != H5T_INTEGER && d.type_class != H5T_FLOAT)) {
    throw Error(d.where + " must be 2 numbers (width, height), got " + d.shape() + " " +
                d.type_name());
  }
  const std::vector<double> size = d.read<double>(H5T_NATIVE_DOUBLE);
  if (size[0] != image.width || size[1] != image.height) {
    throw Error(d.where + " is " + std::to_string(std::lround(size[0])) + " x " +
                std::to_string(std::lround(size[1])) + " but the database's camera is " +
                std::to_string(image.width) + " x " + std::to_string(image.height));
  }
}

ImageFeatures read_image(hid_t file, const std::string& path, const ColmapImage& image) {
  if (!has_path(file, image.name)) {
    throw Error(path + " has no group for image '" + image.name + "' (every image is needed)");
  }
  const Handle group(H5Gopen2(file, image.name.c_str(), H5P_DEFAULT), H5Gclose,
                     path + ": '" + image.name + "' is not a group");
  ImageFeatures f;
  f.where = path + ": image '" + image.name + "': ";
  f.keypoints = read_keypoints(group.get(), f.where);
  read_descriptors(group.get(), f);
  check_image_size(group.get(), image, f.where);
  return f;
}

bool all_zero_or_one(const RowMatrixXf& d) {
  return ((d.array() == 0.0F) || (d.array() == 1.0F)).all();
}

// One kind and width for all images, from their dtypes (featureless images fit any).
DescriptorState common_state(const std::vector<ImageFeatures>& images) {
  const ImageFeatures* first = nullptr;
  bool binary = true;
  for (const ImageFeatures& f : images) {
    if (f.keypoints.rows() == 0) continue;
    if (first == nullptr) first = &f;
    const Eigen::Index width = f.sift ? f.sift->cols() : f.floats.cols();
    const Eigen::Index first_width = first->sift ? first->sift->cols() : first->floats.cols();
    if (f.sift.has_value() != first->sift.has_value() || width != first_width) {
      throw Error(f.where + "'descriptors' are " + std::to_string(width) +
                  (f.sift ? " uint8" : " float") + " but earlier images have " +
                  std::to_string(first_width) + (first->sift ? " uint8" : " float"));
    }
    binary = binary && !f.sift && all_zero_or_one(f.floats);
  }
  if (first == nullptr || first->sift) return {"sift_uint8", "", 128, std::nullopt};
  const auto width = static_cast<int>(first->floats.cols());
  if (binary && width % 8 == 0) return {"binary", "imported", width, std::nullopt};
  return {"float32", "imported", width, std::nullopt};
}

DescriptorBlob to_blob(const ImageFeatures& f, const DescriptorState& state) {
  DescriptorBlob b;
  b.rows = f.keypoints.rows();
  if (state.kind == "sift_uint8") {
    b.cols = 128;
    if (f.sift) b.data.assign(f.sift->data(), f.sift->data() + f.sift->size());
  } else if (state.kind == "binary") {
    b.cols = state.width / 8;
    if (b.rows > 0) {
      const RowMatrixXu8 bits = pack_signs((f.floats.array() - 0.5F).matrix());
      b.data.assign(bits.data(), bits.data() + bits.size());
    }
  } else {
    b.cols = static_cast<std::int64_t>(state.width) * 4;
    b.data.resize(static_cast<std::size_t>(f.floats.size()) * 4);
    if (!b.data.empty()) std::memcpy(b.data.data(), f.floats.data(), b.data.size());
  }
  return b;
}

// The keypoints to store: the database's own where the file holds the same points (so COLMAP's
// 6-column shapes survive a round trip), else the file's.
RowMatrixXf keypoints_to_store(const RowMatrixXf& existing, const RowMatrixXf& imported) {
  constexpr float kTolerance = 1e-3F;  // pixels; x - 0.5 + 0.5 is not always exact in float32
  if (existing.rows() != imported.rows()) return imported;
  const RowMatrixXf e = colmap_keypoints_to_four_columns(existing);
  const Eigen::Index compared = imported.cols();
  if (((e.leftCols(compared) - imported).array().abs() > kTolerance).any()) return imported;
  return existing;
}

// The pairs of a matches file, resolved to database images.
struct PairMatches {
  std::size_t image0 = 0;
  std::size_t image1 = 0;
  MatchList matches;
};

class MatchesReader {
 public:
  MatchesReader(const std::string& path, const std::vector<ColmapImage>& images,
                const std::vector<ImageFeatures>& features)
      : path_(path), images_(images), features_(features), by_part_(images_by_pair_part(images)) {}

  std::vector<PairMatches> read(std::size_t& num_skipped) {
    const Handle file = open_file(path_);
    for (const std::string& top : member_names(file.get(), path_)) {
      if (!is_group(file.get(), top, path_)) continue;
      const Handle group(H5Gopen2(file.get(), top.c_str(), H5P_DEFAULT), H5Gclose,
                         path_ + ": cannot open '" + top + "'");
      if (has_member(group.get(), "matches0", path_ + ": ")) {
        read_legacy_pair(group.get(), top);
        continue;
      }
      for (const std::string& second : member_names(group.get(), path_ + ": " + top)) {
        if (!is_group(group.get(), second, path_)) continue;
        const Handle pair(H5Gopen2(group.get(), second.c_str(), H5P_DEFAULT), H5Gclose,
                          path_ + ": cannot open '" + top + "/" + second + "'");
        if (has_member(pair.get(), "matches0", path_ + ": ")) {
          read_pair(pair.get(), top + "/" + second, image_of(top), image_of(second));
        }
      }
    }
    num_skipped = num_skipped_;
    return std::move(pairs_);
  }

 private:
  // The database image of a pair-name part; none where the database lacks it.
  std::optional<std::size_t> image_of(const std::string& part) const {
    const auto it = by_part_.find(part);
    if (it == by_part_.end()) return std::nullopt;
    if (it->second.size() > 1) {
      throw Error(path_ + ": '" + part + "' names both '" + images_[it->second[0]].name +
                  "' and '" + images_[it->second[1]].name + "'");
    }
    return it->second.front();
  }

  // hloc's older "NAME0_NAME1": the one split into two known images (names may hold '_').
  void read_legacy_pair(hid_t group, const std::string& name) {
    std::optional<std::pair<std::size_t, std::size_t>> found;
    for (std::size_t at = name.find('_'); at != std::string::npos; at = name.find('_', at + 1)) {
      const auto a = by_part_.find(name.substr(0, at));
      const auto b = by_part_.find(name.substr(at + 1));
      if (a == by_part_.end() || b == by_part_.end()) continue;
      if (found) throw Error(path_ + ": pair '" + name + "' splits into two image pairs");
      found.emplace(*image_of(a->first), *image_of(b->first));
    }
    if (!found) {
      ++num_skipped_;
      return;
    }
    read_pair(group, name, found->first, found->second);
  }

  void read_pair(hid_t group, const std::string& name, std::optional<std::size_t> image0,
                 std::optional<std::size_t> image1) {
    if (!image0 || !image1) {
      ++num_skipped_;
      return;
    }
    const std::string where = path_ + ": pair '" + name + "': ";
    if (*image0 == *image1) throw Error(where + "pairs an image with itself");
    if (!seen_.insert({std::min(*image0, *image1), std::max(*image0, *image1)}).second) {
      throw Error(where + "the pair of '" + images_[*image0].name + "' and '" +
                  images_[*image1].name + "' is in the file twice");
    }
    const Dataset d = open_dataset(group, "matches0", where);
    const auto n0 = static_cast<std::size_t>(features_[*image0].keypoints.rows());
    const auto n1 = static_cast<std::int64_t>(features_[*image1].keypoints.rows());
    if (d.type_class != H5T_INTEGER || d.dims.size() != 1 || d.dims[0] != n0) {
      throw Error(d.where + " must be " + std::to_string(n0) + " integers (one per keypoint of '" +
                  images_[*image0].name + "'), got " + d.shape() + " " + d.type_name());
    }
    PairMatches p{*image0, *image1, {}};
    const std::vector<std::int64_t> matches0 = d.read<std::int64_t>(H5T_NATIVE_INT64);
    for (std::size_t i = 0; i < matches0.size(); ++i) {
      if (matches0[i] == -1) continue;
      if (matches0[i] < 0 || matches0[i] >= n1) {
        throw Error(d.where + ": entry " + std::to_string(i) + " is " +
                    std::to_string(matches0[i]) + ", not -1 or one of the " + std::to_string(n1) +
                    " keypoints of '" + images_[*image1].name + "'");
      }
      p.matches.push_back({static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(matches0[i])});
    }
    pairs_.push_back(std::move(p));
  }

  std::string path_;
  const std::vector<ColmapImage>& images_;
  const std::vector<ImageFeatures>& features_;
  std::map<std::string, std::vector<std::size_t>> by_part_;
  std::set<std::pair<std::size_t, std::size_t>> seen_;
  std::vector<PairMatches> pairs_;
  std::size_t num_skipped_ = 0;
};

}  // namespace

HlocTransferSummary export_hloc_features(const std::string& database_path,
                                         const std::string& features_path,
                                         const std::string& matches_path) {
  silence_hdf5();
  if (!matches_path.empty() &&
      fs::path(matches_path).lexically_normal() == fs::path(features_path).lexically_normal()) {
    throw Error("the features and the matches need two files, got '" + features_path + "' twice");
  }
  const ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadOnly);
  const ColmapDatabase::ReadTransaction snapshot(db);
  const DescriptorState state = db.descriptor_state();
  const std::vector<ColmapImage> images = db.images();
  HlocTransferSummary s;
  s.descriptor_kind = state.kind;
  // Both files are written under temporary names and put in place only once both are complete.
  detail::TemporaryFile features_file(features_path);
  std::vector<std::size_t> num_keypoints;
  {
    const Handle file = create_file(features_file.path());
    for (const ColmapImage& image : images) {
      const RowMatrixXf k = db.keypoints(image.image_id);
      const HlocDescriptors d = hloc_descriptors(db.descriptors(image.image_id), state, image.name);
      write_image_group(file.get(), image, k, d, features_path + ": image '" + image.name + "'");
      num_keypoints.push_back(static_cast<std::size_t>(k.rows()));
      s.num_keypoints += num_keypoints.back();
    }
    check(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), "cannot write '" + features_path + "'");
  }
  s.num_images = images.size();
  std::optional<detail::TemporaryFile> matches_file;
  if (!matches_path.empty()) {
    matches_file.emplace(matches_path);
    const Handle file = create_file(matches_file->path());
    std::tie(s.num_pairs, s.num_matches) =
        export_matches(db, images, num_keypoints, file.get(), matches_path);
    check(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), "cannot write '" + matches_path + "'");
  }
  features_file.publish_replacing();
  if (matches_file) matches_file->publish_replacing();
  return s;
}

HlocTransferSummary import_hloc_features(const std::string& database_path,
                                         const std::string& features_path,
                                         const std::string& matches_path) {
  silence_hdf5();
  ColmapDatabase db(database_path, ColmapDatabase::Mode::kReadWrite);
  // Under the write lock from the first read; everything is read and checked before any write.
  ColmapDatabase::Transaction transaction(db);
  const std::vector<ColmapImage> images = db.images();
  std::vector<ImageFeatures> features;
  {
    const Handle file = open_file(features_path);
    for (const ColmapImage& image : images) {
      features.push_back(read_image(file.get(), features_path, image));
    }
  }
  const DescriptorState state = common_state(features);
  HlocTransferSummary s;
  s.descriptor_kind = state.kind;
  std::vector<PairMatches> pairs;
  if (!matches_path.empty()) {
    pairs = MatchesReader(matches_path, images, features).read(s.num_skipped_pairs);
  }
  std::vector<RowMatrixXf> keypoints;
  for (std::size_t i = 0; i < images.size(); ++i) {
    keypoints.push_back(
        keypoints_to_store(db.keypoints(images[i].image_id), features[i].keypoints));
  }
  db.clear_matches_and_geometries();  // they index the keypoints being replaced
  db.drop_project_tables();
  for (std::size_t i = 0; i < images.size(); ++i) {
    db.write_keypoints(images[i].image_id, keypoints[i]);
    db.write_descriptors(images[i].image_id, to_blob(features[i], state));
    s.num_keypoints += static_cast<std::size_t>(keypoints[i].rows());
  }
  if (state.kind != "sift_uint8") db.set_descriptor_state(state);
  for (const PairMatches& p : pairs) {
    db.write_matches(images[p.image0].image_id, images[p.image1].image_id, p.matches);
    s.num_matches += p.matches.size();
  }
  transaction.commit();
  s.num_images = images.size();
  s.num_pairs = pairs.size();
  return s;
}

}  // namespace featurebooster
