// The COLMAP database verbs as functions: boost_database, restore_database, match_database.
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include <featurebooster/colmap/steps.hpp>
#include <optional>

#include "bindings.hpp"

namespace featurebooster::python {
namespace {

using namespace pybind11::literals;

// A Python callable(done, total) run from the library's worker: it takes the GIL for the call;
// what it raises cancels the work (the database is left as it was).
Progress progress_from(const std::optional<py::function>& callback) {
  if (!callback) return {};
  return [callback](std::size_t done, std::size_t total) {
    py::gil_scoped_acquire acquired;
    (*callback)(done, total);
  };
}

py::dict state_dict(const DescriptorState& s) {
  py::object match = py::none();
  if (s.match) {
    py::dict m;
    if (s.match->max_ratio) m["max_ratio"] = *s.match->max_ratio;
    if (s.match->max_distance) m["max_distance"] = *s.match->max_distance;
    match = m;
  }
  return py::dict("kind"_a = s.kind, "model"_a = s.model, "width"_a = s.width, "match"_a = match);
}

py::dict boost_database(const std::string& database_path, const std::string& model,
                        const std::optional<std::string>& output_database_path,
                        const std::optional<std::string>& config, int num_threads,
                        const std::string& backend, const std::optional<py::function>& progress) {
  BoostDatabaseOptions o;
  o.database_path = database_path;
  o.output_database_path = output_database_path.value_or("");
  o.model = model;
  o.model_config = config.value_or("");
  o.num_threads = num_threads;
  o.backend = backend;
  o.progress = progress_from(progress);
  const BoostDatabaseSummary s = without_gil([&] { return featurebooster::boost_database(o); });
  return py::dict("num_images"_a = s.num_images, "num_keypoints"_a = s.num_keypoints,
                  "num_featureless_images"_a = s.num_featureless_images, "seconds"_a = s.seconds,
                  "state"_a = state_dict(s.state));
}

std::size_t restore_database(const std::string& database_path) {
  return without_gil([&] { return featurebooster::restore_database(database_path); });
}

py::dict match_database(const std::string& database_path, const std::string& match_type,
                        const std::optional<std::string>& match_list_path,
                        std::optional<double> max_ratio, std::optional<double> max_distance,
                        bool cross_check, const std::string& raw_feature, int num_threads,
                        const std::optional<py::function>& progress,
                        const std::string& float_product) {
  MatchDatabaseOptions o;
  o.database_path = database_path;
  o.match_type = match_type;
  o.match_list_path = match_list_path.value_or("");
  o.max_ratio = max_ratio;
  o.max_distance = max_distance;
  o.cross_check = cross_check;
  o.raw_feature = raw_feature;
  o.float_product = parse_float_product(float_product);
  o.num_threads = num_threads;
  o.progress = progress_from(progress);
  const MatchDatabaseSummary s = without_gil([&] { return featurebooster::match_database(o); });
  return py::dict("num_pairs"_a = s.pairs.size(), "num_matches"_a = s.num_matches,
                  "num_featureless_pairs"_a = s.num_featureless_pairs,
                  "num_duplicate_pairs"_a = s.num_duplicate_pairs, "binary"_a = s.binary,
                  "max_ratio"_a = s.options.max_ratio, "max_distance"_a = s.options.max_distance,
                  "float_product"_a = float_product_name(s.options.product),
                  "seconds"_a = s.seconds);
}

}  // namespace

void add_database(py::module_& m) {
  m.def("boost_database", &boost_database, "database_path"_a, "model"_a,
        "output_database_path"_a = py::none(), "config"_a = py::none(), "num_threads"_a = 0,
        "backend"_a = "fast", "progress"_a = py::none(),
        "Boost every image's SIFT in a COLMAP database in one transaction, as `colmap_boost "
        "boost` does (the original SIFT is kept for restore_database). output_database_path: "
        "write a boosted copy instead. progress: callable(images_done, images); what it raises "
        "cancels, leaving the database as it was. Returns a summary dict.");
  m.def("restore_database", &restore_database, "database_path"_a,
        "Put the original SIFT back into a boosted database; returns the images restored.");
  m.def("match_database", &match_database, "database_path"_a, "match_type"_a = "exhaustive",
        "match_list_path"_a = py::none(), "max_ratio"_a = py::none(), "max_distance"_a = py::none(),
        "cross_check"_a = true, "raw_feature"_a = "sift", "num_threads"_a = 0,
        "progress"_a = py::none(), "float_product"_a = "exact",
        "Match a database's pairs ('exhaustive', or 'pairs' with match_list_path lines "
        "'NAME1 NAME2') and write COLMAP's matches table in one transaction, as `colmap_boost "
        "match` does without its geometric verification (run COLMAP's afterwards). max_ratio / "
        "max_distance: None for the registry's defaults of what the database holds; "
        "float_product: as for match. Returns a summary dict.");
}

}  // namespace featurebooster::python
