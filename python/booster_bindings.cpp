// featurebooster.Booster: load a model, boost numpy arrays or OpenCV keypoints.
#include <pybind11/stl.h>

#include <featurebooster/core/booster.hpp>
#include <featurebooster/core/recipes.hpp>
#include <opencv2/core.hpp>
#include <optional>

#include "bindings.hpp"
#include "numpy_arrays.hpp"

namespace featurebooster::python {
namespace {

using namespace pybind11::literals;

// The configuration as the registry writes it, as a Python dict.
py::dict config_dict(const Booster& booster) {
  return py::module_::import("json").attr("loads")(booster.config().to_json().dump());
}

Booster load(const std::string& model, const std::optional<std::string>& config,
             const std::string& backend, int num_threads) {
  if (num_threads < 0) throw Error("num_threads must be >= 0 (0: one per core)");
  EngineOptions engine;
  engine.backend = parse_backend(backend);
  engine.num_threads = num_threads;
  return without_gil([&] { return Booster::load(model, config.value_or(""), engine); });
}

py::array_t<float> boost_float(const Booster& booster, const py::handle& geometry,
                               const py::handle& descriptors) {
  const ModelConfig& c = booster.config();
  const auto g = rows_of<float>(geometry, "geometry", c.keypoint_dim);
  const auto d = rows_of<float>(descriptors, "descriptors", c.descriptor_dim);
  if (g.shape(0) != d.shape(0)) {
    throw Error("geometry has " + std::to_string(g.shape(0)) + " rows but descriptors have " +
                std::to_string(d.shape(0)));
  }
  py::array_t<float> out({g.shape(0), static_cast<py::ssize_t>(c.output_dim)});
  float* out_data = out.mutable_data();
  without_gil([&] {
    booster.boost(g.data(), d.data(), static_cast<std::size_t>(g.shape(0)), out_data);
    return 0;
  });
  return out;
}

py::array_t<std::uint8_t> boost_binary(const Booster& booster, const py::handle& geometry,
                                       const py::handle& descriptors) {
  if (!booster.config().binary) {
    throw Error("model '" + booster.config().name + "' gives float descriptors; use boost()");
  }
  const py::array_t<float> values = boost_float(booster, geometry, descriptors);
  return to_numpy(without_gil([&] { return pack_signs(map_rows<float>(values)); }));
}

// An OpenCV descriptor matrix over the numpy buffer (no copy): uint8 or float32 rows.
cv::Mat descriptor_mat(const py::handle& descriptors, py::array& keep_alive) {
  if (py::isinstance<py::array>(descriptors) &&
      py::reinterpret_borrow<py::array>(descriptors).dtype().equal(py::dtype::of<std::uint8_t>())) {
    auto a = rows_of<std::uint8_t>(descriptors, "descriptors");
    keep_alive = a;
    return {static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_8U,
            const_cast<std::uint8_t*>(a.data())};
  }
  auto a = rows_of<float>(descriptors, "descriptors (uint8 or float32)");
  keep_alive = a;
  return {static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_32F,
          const_cast<float*>(a.data())};
}

// cv2.KeyPoint objects (or anything with pt, size, angle, response, octave, class_id).
std::vector<cv::KeyPoint> opencv_keypoints(const py::handle& keypoints) {
  std::vector<cv::KeyPoint> out;
  for (const py::handle item : keypoints) {
    if (!py::hasattr(item, "pt") || !py::hasattr(item, "size") || !py::hasattr(item, "angle")) {
      throw Error("keypoints must be cv2.KeyPoint objects or a float32 array, got a " +
                  py::str(py::type::of(item).attr("__name__")).cast<std::string>());
    }
    const auto pt = item.attr("pt").cast<std::pair<float, float>>();
    out.emplace_back(pt.first, pt.second, item.attr("size").cast<float>(),
                     item.attr("angle").cast<float>(),
                     py::getattr(item, "response", py::float_(0.0)).cast<float>(),
                     py::getattr(item, "octave", py::int_(0)).cast<int>(),
                     py::getattr(item, "class_id", py::int_(-1)).cast<int>());
  }
  return out;
}

py::array mat_to_numpy(const cv::Mat& m) {
  if (m.type() == CV_8U) {
    return to_numpy(RowMap<std::uint8_t>(m.ptr<std::uint8_t>(), m.rows, m.cols));
  }
  return to_numpy(RowMap<float>(m.ptr<float>(), m.rows, m.cols));
}

py::array boost_keypoints(const Booster& booster, const py::handle& keypoints,
                          const py::handle& descriptors, std::pair<int, int> image_size) {
  py::array keep_alive;
  const cv::Mat d = descriptor_mat(descriptors, keep_alive);
  const cv::Size size(image_size.first, image_size.second);
  if (py::isinstance<py::array>(keypoints)) {
    const RowMatrixXf rows = map_rows<float>(rows_of<float>(keypoints, "keypoints"));
    return mat_to_numpy(without_gil([&] { return booster.boost_colmap(rows, d, size); }));
  }
  const std::vector<cv::KeyPoint> k = opencv_keypoints(keypoints);
  return mat_to_numpy(without_gil([&] { return booster.boost(k, d, size); }));
}

}  // namespace

void add_booster(py::module_& m) {
  py::class_<Booster>(m, "Booster",
                      "A loaded FeatureBooster network. Immutable: one Booster may be used from "
                      "many threads at once (boosting releases the GIL).")
      .def_static("load", &load, "model"_a, "config"_a = py::none(), "backend"_a = "fast",
                  "num_threads"_a = 1,
                  "Load a registry name (its installed weights, e.g. 'ORB+Boost-B'), a "
                  ".safetensors file, an authors' .pth checkpoint or a JSON configuration. "
                  "config: a registry name or JSON path overriding the configuration. backend: "
                  "'fast', 'reference', 'bf16' or 'int8'. num_threads: threads for one image "
                  "(0: one per core).")
      .def_property_readonly("config", &config_dict,
                             "The configuration as a dict (name, feature, dimensions, match "
                             "defaults, ...), as `colmap_boost models` prints it.")
      .def_property_readonly("engine", &Booster::engine_description,
                             "What runs, e.g. 'fast float32 (avx512)'.")
      .def("boost", &boost_float, "geometry"_a, "descriptors"_a,
           "Boost one image's keypoints. geometry: N x keypoint_dim float32, already in the "
           "network's input form (normalised x, y, scale, orientation); descriptors: N x "
           "descriptor_dim float32 in the network's input form. Returns N x output_dim float32 "
           "(L2-normalised, before binarisation).")
      .def("boost_binary", &boost_binary, "geometry"_a, "descriptors"_a,
           "As boost(), for binary models: the output thresholded at 0 and packed LSB-first, "
           "N x output_dim/8 uint8.")
      .def("boost_keypoints", &boost_keypoints, "keypoints"_a, "descriptors"_a, "image_size"_a,
           "Boost features as an extractor gives them, applying the model's input recipe. "
           "keypoints: a sequence of cv2.KeyPoint, or an N x 2/4/6 float32 array in COLMAP's "
           "layout (x, y from the image corner, scale, orientation in radians, or an affine "
           "shape). descriptors: N x D uint8 (SIFT or ORB bytes) or float32. image_size: "
           "(width, height). Returns uint8 N x output_dim/8 for binary models, float32 N x "
           "output_dim otherwise.")
      .def("__repr__", [](const Booster& b) {
        return "<featurebooster.Booster '" + b.config().name + "' on " + b.engine_description() +
               ">";
      });
}

}  // namespace featurebooster::python
