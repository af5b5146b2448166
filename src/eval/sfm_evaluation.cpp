#include "featurebooster/eval/sfm_evaluation.hpp"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "featurebooster/core/error.hpp"
#include "file_io.hpp"

namespace featurebooster {
namespace {

namespace fs = std::filesystem;

constexpr double kRadiansToDegrees = 180.0 / 3.14159265358979323846;

CameraPose colmap_pose(const std::string& name, const Eigen::Vector4d& q,
                       const Eigen::Vector3d& t) {
  CameraPose p;
  p.name = name;
  // COLMAP stores cam_from_world as a unit quaternion (w, x, y, z) and a translation.
  p.rotation = Eigen::Quaterniond(q(0), q(1), q(2), q(3)).normalized().toRotationMatrix();
  p.centre = -p.rotation.transpose() * t;
  return p;
}

// Reads little-endian values from a whole file, refusing to run past its end.
class Reader {
 public:
  Reader(std::vector<unsigned char> bytes, std::string path)
      : bytes_(std::move(bytes)), path_(std::move(path)) {}
  template <typename T>
  T next() {
    T v;
    need(sizeof(T));
    std::memcpy(&v, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::string name() {
    const unsigned char* begin = bytes_.data() + pos_;
    const unsigned char* stop = bytes_.data() + bytes_.size();
    const unsigned char* end = std::find(begin, stop, static_cast<unsigned char>(0));
    if (end == stop) throw Error(path_ + ": truncated (image name)");
    std::string s(begin, end);
    pos_ += s.size() + 1;
    return s;
  }
  void skip(std::uint64_t count, std::size_t size) {
    if (count > (bytes_.size() - pos_) / size) throw Error(path_ + ": truncated (points)");
    pos_ += static_cast<std::size_t>(count) * size;
  }

 private:
  void need(std::size_t n) const {
    if (bytes_.size() - pos_ < n) throw Error(path_ + ": truncated");
  }
  std::vector<unsigned char> bytes_;
  std::string path_;
  std::size_t pos_ = 0;
};

std::vector<CameraPose> read_images_bin(const std::string& path) {
  Reader in(detail::read_file_bytes(path), path);
  const auto count = in.next<std::uint64_t>();
  std::vector<CameraPose> poses;
  for (std::uint64_t i = 0; i < count; ++i) {
    in.next<std::uint32_t>();  // image_id
    Eigen::Vector4d q;
    Eigen::Vector3d t;
    for (int k = 0; k < 4; ++k) q(k) = in.next<double>();
    for (int k = 0; k < 3; ++k) t(k) = in.next<double>();
    in.next<std::uint32_t>();  // camera_id
    const std::string name = in.name();
    in.skip(in.next<std::uint64_t>(), 24);  // points2D: x, y (double), point3D_id (int64)
    poses.push_back(colmap_pose(name, q, t));
  }
  return poses;
}

std::vector<CameraPose> read_images_txt(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read '" + path + "'");
  std::vector<CameraPose> poses;
  std::string line;
  int number = 0;
  bool pose_line = true;  // each image is a pose line, then a (possibly empty) points line
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line[0] == '#') continue;
    if (pose_line) {
      if (line.empty()) continue;
      std::istringstream fields(line);
      long long id = 0;
      long long camera = 0;
      Eigen::Vector4d q;
      Eigen::Vector3d t;
      std::string name;
      if (!(fields >> id >> q(0) >> q(1) >> q(2) >> q(3) >> t(0) >> t(1) >> t(2) >> camera >>
            name)) {
        throw Error(path + ":" + std::to_string(number) +
                    ": expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME");
      }
      poses.push_back(colmap_pose(name, q, t));
    }
    pose_line = !pose_line;
  }
  return poses;
}

bool is_rotation(const Eigen::Matrix3d& r) {
  return (r * r.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-3 &&
         std::abs(r.determinant() - 1.0) < 1e-3;
}

double rotation_angle_deg(const Eigen::Matrix3d& r) {
  const double c = std::clamp((r.trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * kRadiansToDegrees;
}

}  // namespace

PinholeCamera read_strecha_camera(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw Error("cannot read '" + file + "'");
  std::vector<double> v;
  for (double x = 0; in >> x;) v.push_back(x);
  // K (9), distortion (3), R (9), C (3), width and height (2).
  if (v.size() != 26) {
    throw Error(file + ": expected 26 numbers (K, distortion, R, C, size), got " +
                std::to_string(v.size()));
  }
  Eigen::Matrix3d camera_to_world;
  PinholeCamera camera;
  for (std::size_t r = 0; r < 3; ++r) {
    for (std::size_t c = 0; c < 3; ++c) {
      const auto row = static_cast<Eigen::Index>(r);
      const auto col = static_cast<Eigen::Index>(c);
      camera.intrinsics(row, col) = v[3 * r + c];
      camera_to_world(row, col) = v[12 + 3 * r + c];
    }
  }
  if (!is_rotation(camera_to_world)) throw Error(file + ": R is not a rotation");
  if (v[9] != 0.0 || v[10] != 0.0 || v[11] != 0.0) {
    throw Error(file + ": radial distortion is not supported (expected 0 0 0)");
  }
  camera.pose.name = fs::path(file).stem().string();  // "0000.jpg.camera" -> "0000.jpg"
  camera.pose.rotation = camera_to_world.transpose();
  camera.pose.centre = Eigen::Vector3d(v[21], v[22], v[23]);
  camera.width = static_cast<int>(v[24]);
  camera.height = static_cast<int>(v[25]);
  if (camera.width <= 0 || camera.height <= 0 || camera.intrinsics(2, 2) != 1.0) {
    throw Error(file + ": bad image size or intrinsics");
  }
  return camera;
}

void write_strecha_camera(const std::string& file, const PinholeCamera& camera) {
  const std::string part = file + ".part";
  {
    std::ofstream out(part);
    out.precision(17);
    out << camera.intrinsics << "\n0 0 0\n"
        << camera.pose.rotation.transpose() << '\n'
        << camera.pose.centre.transpose() << '\n'
        << camera.width << ' ' << camera.height << '\n';
    if (!out) throw Error("cannot write '" + part + "'");
  }
  fs::rename(part, file);
}

std::vector<CameraPose> read_colmap_poses(const std::string& model_path) {
  const fs::path dir(model_path);
  if (fs::exists(dir / "images.bin")) return read_images_bin((dir / "images.bin").string());
  if (fs::exists(dir / "images.txt")) return read_images_txt((dir / "images.txt").string());
  throw Error("'" + model_path + "' holds no COLMAP model (images.bin or images.txt)");
}

std::vector<CameraPose> read_strecha_cameras(const std::string& gt_path) {
  std::vector<fs::path> files;
  if (fs::is_directory(gt_path)) {
    for (const auto& e : fs::directory_iterator(gt_path)) {
      if (e.path().extension() == ".camera") files.push_back(e.path());
    }
  }
  if (files.empty()) throw Error("'" + gt_path + "' holds no .camera files");
  std::sort(files.begin(), files.end());
  std::vector<CameraPose> poses;
  poses.reserve(files.size());
  for (const auto& f : files) poses.push_back(read_strecha_camera(f.string()).pose);
  return poses;
}

std::vector<CameraPose> read_ground_truth_poses(const std::string& gt_path) {
  const fs::path dir(gt_path);
  if (fs::exists(dir / "images.bin") || fs::exists(dir / "images.txt")) {
    return read_colmap_poses(gt_path);
  }
  return read_strecha_cameras(gt_path);
}

Similarity align_similarity(const std::vector<Eigen::Vector3d>& from,
                            const std::vector<Eigen::Vector3d>& to) {
  if (from.size() != to.size() || from.size() < 3) {
    throw Error("a similarity alignment needs at least three corresponding points");
  }
  const auto n = static_cast<Eigen::Index>(from.size());
  Eigen::Matrix3Xd a(3, n);
  Eigen::Matrix3Xd b(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    a.col(i) = from[static_cast<std::size_t>(i)];
    b.col(i) = to[static_cast<std::size_t>(i)];
  }
  const Eigen::Vector3d mean_a = a.rowwise().mean();
  const Eigen::Vector3d mean_b = b.rowwise().mean();
  a.colwise() -= mean_a;
  b.colwise() -= mean_b;
  const double variance_a = a.squaredNorm() / static_cast<double>(n);
  const Eigen::Matrix3d covariance = b * a.transpose() / static_cast<double>(n);
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  // Points on one line leave the rotation about that line free.
  if (variance_a <= 0.0 || svd.singularValues()(1) <= 1e-9 * svd.singularValues()(0)) {
    throw Error("the camera centres lie on one line (or one point): no unique alignment");
  }
  Eigen::Matrix3d s = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) s(2, 2) = -1.0;
  Similarity t;
  t.rotation = svd.matrixU() * s * svd.matrixV().transpose();
  t.scale = (svd.singularValues().asDiagonal() * s).trace() / variance_a;
  t.translation = mean_b - t.scale * t.rotation * mean_a;
  return t;
}

SfmAccuracy evaluate_sfm(const std::vector<CameraPose>& estimate,
                         const std::vector<CameraPose>& ground_truth) {
  std::map<std::string, const CameraPose*> gt;
  for (const auto& p : ground_truth) gt[p.name] = &p;
  std::vector<const CameraPose*> est_matched;
  std::vector<const CameraPose*> gt_matched;
  for (const auto& p : estimate) {
    const auto it = gt.find(p.name);
    if (it == gt.end()) {
      throw Error("registered image '" + p.name + "' has no ground-truth camera");
    }
    est_matched.push_back(&p);
    gt_matched.push_back(it->second);
  }
  SfmAccuracy r;
  r.num_gt_images = ground_truth.size();
  r.num_registered = est_matched.size();
  if (r.num_registered < 3) {
    throw Error("only " + std::to_string(r.num_registered) +
                " registered images: the accuracy needs at least three");
  }
  std::vector<Eigen::Vector3d> from;
  std::vector<Eigen::Vector3d> to;
  for (std::size_t i = 0; i < est_matched.size(); ++i) {
    from.push_back(est_matched[i]->centre);
    to.push_back(gt_matched[i]->centre);
  }
  r.alignment = align_similarity(from, to);
  double sum = 0.0;
  for (std::size_t i = 0; i < from.size(); ++i) {
    const double e = (r.alignment.apply(from[i]) - to[i]).norm();
    sum += e * e;
    r.centre_max = std::max(r.centre_max, e);
  }
  r.centre_rmse = std::sqrt(sum / static_cast<double>(from.size()));
  std::vector<double> angles;
  for (std::size_t i = 0; i < est_matched.size(); ++i) {
    for (std::size_t j = i + 1; j < est_matched.size(); ++j) {
      const Eigen::Matrix3d est = est_matched[j]->rotation * est_matched[i]->rotation.transpose();
      const Eigen::Matrix3d want = gt_matched[j]->rotation * gt_matched[i]->rotation.transpose();
      angles.push_back(rotation_angle_deg(est.transpose() * want));
    }
  }
  std::sort(angles.begin(), angles.end());
  const std::size_t m = angles.size();
  r.rotation_median_deg = m % 2 == 1 ? angles[m / 2] : (angles[m / 2 - 1] + angles[m / 2]) / 2.0;
  r.rotation_max_deg = angles.back();
  return r;
}

}  // namespace featurebooster
