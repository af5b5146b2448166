#include "scene_renderer.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <featurebooster/core/error.hpp>
#include <filesystem>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>

namespace featurebooster::train {
namespace {

namespace fs = std::filesystem;
using Eigen::Vector3d;
constexpr double kPi = 3.14159265358979323846;
constexpr double kNoHit = std::numeric_limits<double>::infinity();

// A photograph as a mipmap: level k is level 0 halved k times, so that distant surfaces are
// filtered instead of aliased (aliasing would give keypoints no camera sees).
struct Texture {
  std::vector<cv::Mat> levels;  // CV_32F in [0, 1]
};

Texture make_texture(const cv::Mat& grey) {
  if (grey.empty() || grey.type() != CV_8UC1) throw Error("textures must be greyscale images");
  Texture t;
  cv::Mat level;
  grey.convertTo(level, CV_32F, 1.0 / 255.0);
  t.levels.push_back(level);
  while (std::min(t.levels.back().cols, t.levels.back().rows) > 8) {
    cv::pyrDown(t.levels.back(), level);
    t.levels.push_back(level);
  }
  return t;
}

// Mirrored repetition: a texture tiles without seams.
int mirror(int v, int n) {
  const int period = 2 * n;
  v %= period;
  if (v < 0) v += period;
  return v < n ? v : period - 1 - v;
}

float bilinear(const cv::Mat& m, double x, double y) {
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  const int x0 = static_cast<int>(fx);
  const int y0 = static_cast<int>(fy);
  const auto at = [&](int xx, int yy) {
    return m.at<float>(mirror(yy, m.rows), mirror(xx, m.cols));
  };
  const double ax = x - fx;
  const double ay = y - fy;
  return static_cast<float>((1 - ay) * ((1 - ax) * at(x0, y0) + ax * at(x0 + 1, y0)) +
                            ay * ((1 - ax) * at(x0, y0 + 1) + ax * at(x0 + 1, y0 + 1)));
}

// Trilinear lookup at level-0 texel (x, y) for a sample that covers `footprint` texels.
float sample(const Texture& t, double x, double y, double footprint) {
  const double top = static_cast<double>(t.levels.size() - 1);
  const double level = std::clamp(std::log2(std::max(footprint, 1.0)), 0.0, top);
  const int l0 = static_cast<int>(level);
  const int l1 = std::min(l0 + 1, static_cast<int>(top));
  const auto at = [&](int l) {
    const double s = std::ldexp(1.0, -l);  // pyrDown keeps pixel edges: (x + 0.5) s - 0.5
    return bilinear(t.levels[static_cast<std::size_t>(l)], (x + 0.5) * s - 0.5,
                    (y + 0.5) * s - 0.5);
  };
  const double w = level - l0;
  return static_cast<float>((1 - w) * at(l0) + w * at(l1));
}

// How a face is painted: which photograph, where in it, at what resolution, how bright.
struct Paint {
  std::size_t texture = 0;
  double offset_u = 0, offset_v = 0;  // texels
  double texels_per_metre = 200;
  double albedo = 1;
};

struct Hit {
  double t = kNoHit;  // along the (unnormalised) ray
  Vector3d normal = Vector3d::Zero();
  double u = 0, v = 0;  // metres on the face
  const Paint* paint = nullptr;
};

// An oriented box; the room is one seen from inside.
struct Box {
  Vector3d centre, half;
  Eigen::Matrix3d rotation;  // local to world
  std::array<Paint, 6> paint;
  bool inside = false;
};

// A vertical cylinder with a flat top.
struct Cylinder {
  Eigen::Vector2d axis;
  double radius = 1, bottom = 0, top = 1;
  Paint side, cap;
};

void intersect(const Box& b, const Vector3d& origin, const Vector3d& dir, Hit& hit) {
  const Vector3d o = b.rotation.transpose() * (origin - b.centre);
  const Vector3d d = b.rotation.transpose() * dir;
  double near = -kNoHit;
  double far = kNoHit;
  int near_axis = 0;
  int far_axis = 0;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (std::abs(o[a]) > b.half[a]) return;
      continue;
    }
    const double t1 = (-b.half[a] - o[a]) / d[a];
    const double t2 = (b.half[a] - o[a]) / d[a];
    if (std::min(t1, t2) > near) {
      near = std::min(t1, t2);
      near_axis = a;
    }
    if (std::max(t1, t2) < far) {
      far = std::max(t1, t2);
      far_axis = a;
    }
  }
  if (near > far) return;
  const double t = b.inside ? far : near;
  const int axis = b.inside ? far_axis : near_axis;
  if (!(t > 1e-6) || t >= hit.t) return;
  const Vector3d p = o + t * d;
  const double sign = d[axis] > 0 ? -1.0 : 1.0;  // the face the ray meets, facing the ray
  hit.t = t;
  hit.normal = b.rotation.col(axis) * sign;
  hit.u = p[(axis + 1) % 3] + b.half[(axis + 1) % 3];
  hit.v = b.half[(axis + 2) % 3] - p[(axis + 2) % 3];
  hit.paint = &b.paint[2 * static_cast<std::size_t>(axis) + (sign > 0 ? 1 : 0)];
}

void intersect(const Cylinder& c, const Vector3d& origin, const Vector3d& dir, Hit& hit) {
  const Eigen::Vector2d o = origin.head<2>() - c.axis;
  const Eigen::Vector2d d = dir.head<2>();
  const double a = d.squaredNorm();
  const double b = o.dot(d);
  const double disc = b * b - a * (o.squaredNorm() - c.radius * c.radius);
  if (a > 1e-12 && disc >= 0) {
    const double t = (-b - std::sqrt(disc)) / a;
    const double z = origin.z() + t * dir.z();
    if (t > 1e-6 && t < hit.t && z >= c.bottom && z <= c.top) {
      const Eigen::Vector2d p = o + t * d;
      hit.t = t;
      hit.normal = Vector3d(p.x(), p.y(), 0) / c.radius;
      hit.u = (std::atan2(p.y(), p.x()) + kPi) * c.radius;
      hit.v = c.top - z;
      hit.paint = &c.side;
    }
  }
  if (std::abs(dir.z()) > 1e-12) {
    const double t = (c.top - origin.z()) / dir.z();
    const Eigen::Vector2d p = o + t * d;
    if (t > 1e-6 && t < hit.t && p.squaredNorm() <= c.radius * c.radius && dir.z() < 0) {
      hit.t = t;
      hit.normal = Vector3d::UnitZ();
      hit.u = p.x() + c.radius;
      hit.v = p.y() + c.radius;
      hit.paint = &c.cap;
    }
  }
}

struct Light {
  Vector3d sun = Vector3d::UnitZ();
  double strength = 0.7, ambient = 0.4, exposure = 1, gamma = 1;
};

struct Scene {
  Box room;
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
  std::vector<Texture> textures;

  Hit cast(const Vector3d& origin, const Vector3d& dir, bool objects_only = false) const {
    Hit hit;
    for (const Box& b : boxes) intersect(b, origin, dir, hit);
    for (const Cylinder& c : cylinders) intersect(c, origin, dir, hit);
    if (!objects_only) intersect(room, origin, dir, hit);
    return hit;
  }

  bool occupied(const Vector3d& p) const {
    for (const Box& b : boxes) {
      if (((b.rotation.transpose() * (p - b.centre)).cwiseAbs() - b.half).maxCoeff() < 0.3)
        return true;
    }
    for (const Cylinder& c : cylinders) {
      if ((p.head<2>() - c.axis).norm() < c.radius + 0.3 && p.z() < c.top + 0.3) return true;
    }
    return false;
  }
};

using Rng = std::mt19937_64;

double uniform(Rng& rng, double low, double high) {
  return std::uniform_real_distribution<double>(low, high)(rng);
}

// texels_per_metre: a photograph's pixel on a face seen from about 800 / density metres away is
// about one image pixel.
Paint random_paint(Rng& rng, const std::vector<Texture>& textures, double low = 120,
                   double high = 360) {
  Paint p;
  p.texture = std::uniform_int_distribution<std::size_t>(0, textures.size() - 1)(rng);
  const cv::Mat& t = textures[p.texture].levels[0];
  p.offset_u = uniform(rng, 0, t.cols);
  p.offset_v = uniform(rng, 0, t.rows);
  p.texels_per_metre = uniform(rng, low, high);
  p.albedo = uniform(rng, 0.6, 1.0);
  return p;
}

Box random_box(Rng& rng, const std::vector<Texture>& textures) {
  Box b;
  b.half = Vector3d(uniform(rng, 0.25, 1.3), uniform(rng, 0.25, 1.3), uniform(rng, 0.25, 1.3));
  const double r = 2.5 * std::sqrt(uniform(rng, 0, 1));
  const double phi = uniform(rng, 0, 2 * kPi);
  b.centre = Vector3d(r * std::cos(phi), r * std::sin(phi), b.half.z());
  b.rotation = Eigen::AngleAxisd(uniform(rng, 0, 2 * kPi), Vector3d::UnitZ()).toRotationMatrix();
  if (uniform(rng, 0, 1) < 0.3) {  // tilted, resting on an edge: slanted faces
    const double axis = uniform(rng, 0, 2 * kPi);
    b.rotation =
        Eigen::AngleAxisd(uniform(rng, 0.17, 0.6), Vector3d(std::cos(axis), std::sin(axis), 0)) *
        b.rotation;
  }
  for (Paint& p : b.paint) p = random_paint(rng, textures);
  return b;
}

Scene random_scene(Rng& rng, const std::vector<cv::Mat>& photos) {
  Scene s;
  for (const cv::Mat& p : photos) s.textures.push_back(make_texture(p));
  const double height = uniform(rng, 5, 8);
  s.room.inside = true;
  s.room.half = Vector3d(uniform(rng, 10, 14), uniform(rng, 10, 14), height / 2);
  s.room.centre = Vector3d(0, 0, height / 2);
  s.room.rotation = Eigen::Matrix3d::Identity();
  // The walls are 10-30 m away: coarser paint, so that a photograph repeats less on them.
  for (Paint& p : s.room.paint) p = random_paint(rng, s.textures, 50, 120);
  const int boxes = std::uniform_int_distribution<int>(3, 7)(rng);
  for (int i = 0; i < boxes; ++i) s.boxes.push_back(random_box(rng, s.textures));
  const int cylinders = std::uniform_int_distribution<int>(0, 2)(rng);
  for (int i = 0; i < cylinders; ++i) {
    Cylinder c;
    c.radius = uniform(rng, 0.2, 0.8);
    c.top = uniform(rng, 0.8, 3.0);
    const double r = 2.5 * std::sqrt(uniform(rng, 0, 1));
    const double phi = uniform(rng, 0, 2 * kPi);
    c.axis = Eigen::Vector2d(r * std::cos(phi), r * std::sin(phi));
    c.side = random_paint(rng, s.textures);
    c.cap = random_paint(rng, s.textures);
    s.cylinders.push_back(c);
  }
  return s;
}

Light random_light(Rng& rng) {
  Light l;
  const double elevation = uniform(rng, 0.35, 1.2);
  const double azimuth = uniform(rng, 0, 2 * kPi);
  l.sun = Vector3d(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth),
                   std::sin(elevation));
  l.strength = uniform(rng, 0.4, 1.0);
  l.ambient = uniform(rng, 0.25, 0.6);
  l.exposure = uniform(rng, 1.0, 1.9);  // photographs' grey levels average about 0.4
  l.gamma = uniform(rng, 0.8, 1.25);
  return l;
}

// A camera on an arc in front of the objects, looking near their middle, slightly rolled.
PinholeCamera random_camera(Rng& rng, const Scene& s, double azimuth0, const RenderOptions& o) {
  Vector3d eye;
  do {
    const double azimuth = azimuth0 + uniform(rng, -0.6, 0.6);
    const double distance = uniform(rng, 5.5, 9.0);
    eye = Vector3d(distance * std::cos(azimuth), distance * std::sin(azimuth),
                   uniform(rng, 0.8, 3.5));
  } while (s.occupied(eye));
  const Vector3d target(uniform(rng, -1, 1), uniform(rng, -1, 1), uniform(rng, 0.3, 1.5));
  const Vector3d forward = (target - eye).normalized();
  const Vector3d right = forward.cross(Vector3d::UnitZ()).normalized();
  const Eigen::AngleAxisd roll(uniform(rng, -0.17, 0.17), forward);
  PinholeCamera c;
  c.pose.rotation.row(0) = (roll * right).transpose();
  c.pose.rotation.row(1) = (roll * forward.cross(right)).transpose();
  c.pose.rotation.row(2) = forward.transpose();
  c.pose.centre = eye;
  c.intrinsics << o.focal_px, 0, (o.width - 1) / 2.0, 0, o.focal_px, (o.height - 1) / 2.0, 0, 0, 1;
  c.width = o.width;
  c.height = o.height;
  return c;
}

// The world direction through pixel (x, y) scaled so that its camera-frame depth is 1: the
// distance along it is then the depth.
Vector3d ray(const PinholeCamera& c, double x, double y) {
  const Vector3d camera((x - c.intrinsics(0, 2)) / c.intrinsics(0, 0),
                        (y - c.intrinsics(1, 2)) / c.intrinsics(1, 1), 1.0);
  return c.pose.rotation.transpose() * camera;
}

// Lambertian shading with the sun's shadows, then exposure and gamma; in [0, 1].
double shade(const Scene& s, const Light& l, const Vector3d& origin, const Vector3d& dir,
             double sample_angle) {
  const Hit hit = s.cast(origin, dir);
  if (hit.paint == nullptr) return 0.0;
  const Paint& p = *hit.paint;
  const double length = dir.norm();
  const double facing = std::max(std::abs(hit.normal.dot(dir)) / length, 0.1);
  const double footprint = p.texels_per_metre * hit.t * length * sample_angle / facing;
  const double albedo =
      p.albedo * sample(s.textures[p.texture], p.offset_u + hit.u * p.texels_per_metre,
                        p.offset_v + hit.v * p.texels_per_metre, footprint);
  const Vector3d point = origin + hit.t * dir;
  double direct = std::max(0.0, hit.normal.dot(l.sun));
  if (direct > 0 && s.cast(point + 1e-4 * hit.normal, l.sun, true).paint != nullptr) direct = 0;
  const double radiance = l.exposure * albedo * (l.ambient + l.strength * direct);
  return std::pow(std::clamp(radiance, 0.0, 1.0), l.gamma);
}

RenderedView render_view(const Scene& s, const PinholeCamera& camera, const Light& light,
                         const RenderOptions& o, Rng& rng) {
  constexpr int kSamples = 2;  // per pixel side: anti-aliasing
  RenderedView v;
  v.camera = camera;
  v.image.create(o.height, o.width, CV_8UC1);
  v.depth.create(o.height, o.width, CV_32FC1);
  cv::Mat noise(o.height, o.width, CV_32FC1);
  cv::RNG(rng()).fill(noise, cv::RNG::NORMAL, 0.0, o.noise);
  const double sample_angle = 1.0 / (camera.intrinsics(0, 0) * kSamples);
  cv::parallel_for_(cv::Range(0, o.height), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y) {
      for (int x = 0; x < o.width; ++x) {
        double sum = 0;
        for (int sy = 0; sy < kSamples; ++sy) {
          for (int sx = 0; sx < kSamples; ++sx) {
            const double px = x + (sx + 0.5) / kSamples - 0.5;
            const double py = y + (sy + 0.5) / kSamples - 0.5;
            sum += shade(s, light, camera.pose.centre, ray(camera, px, py), sample_angle);
          }
        }
        const double grey = 255.0 * sum / (kSamples * kSamples) + noise.at<float>(y, x);
        v.image.at<unsigned char>(y, x) = cv::saturate_cast<unsigned char>(grey);
        const Hit centre = s.cast(camera.pose.centre, ray(camera, x, y));
        v.depth.at<float>(y, x) = centre.paint != nullptr ? static_cast<float>(centre.t) : 0.0F;
      }
    }
  });
  return v;
}

}  // namespace

std::vector<RenderedView> render_scene(const std::vector<cv::Mat>& textures, std::uint64_t seed,
                                       const RenderOptions& o) {
  if (textures.empty()) throw Error("a rendered scene needs at least one texture");
  if (o.width < 16 || o.height < 16 || o.views < 2 || !(o.focal_px > 0)) {
    throw Error("a rendered scene needs images of at least 16 x 16, two views and a focal length");
  }
  Rng rng(seed);
  const Scene scene = random_scene(rng, textures);
  const double azimuth0 = uniform(rng, 0, 2 * kPi);
  const Light shared = random_light(rng);
  std::vector<RenderedView> views;
  for (int k = 0; k < o.views; ++k) {
    const PinholeCamera camera = random_camera(rng, scene, azimuth0, o);
    const Light light = o.vary_light ? random_light(rng) : shared;
    views.push_back(render_view(scene, camera, light, o, rng));
  }
  return views;
}

void write_rendered_scene(const std::vector<RenderedView>& views, const std::string& dir) {
  const fs::path part = dir + ".part";
  fs::remove_all(part);
  fs::create_directories(part / "images");
  fs::create_directories(part / "gt");
  fs::create_directories(part / "depth");
  for (std::size_t k = 0; k < views.size(); ++k) {
    std::ostringstream stem;
    stem.width(4);
    stem.fill('0');
    stem << k;
    const std::string image = (part / "images" / (stem.str() + ".png")).string();
    const std::string depth = (part / "depth" / (stem.str() + ".tiff")).string();
    if (!cv::imwrite(image, views[k].image) || !cv::imwrite(depth, views[k].depth)) {
      throw Error("cannot write the rendered view " + stem.str() + " into '" + part.string() + "'");
    }
    write_strecha_camera((part / "gt" / (stem.str() + ".png.camera")).string(), views[k].camera);
  }
  fs::remove_all(dir);
  fs::rename(part, dir);
}

cv::Mat read_depth_map(const std::string& file) {
  cv::Mat depth = cv::imread(file, cv::IMREAD_UNCHANGED);
  if (depth.empty() || depth.type() != CV_32FC1) {
    throw Error("'" + file + "' is not a float depth map");
  }
  return depth;
}

}  // namespace featurebooster::train
