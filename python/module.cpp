// The extension featurebooster._featurebooster; featurebooster/__init__.py re-exports it.
#include <featurebooster/core/booster.hpp>
#include <featurebooster/core/error.hpp>

#include "bindings.hpp"

PYBIND11_MODULE(_featurebooster, m) {
  m.doc() =
      "FeatureBooster: boosts keypoint descriptors (SIFT, ORB) with a lightweight network, "
      "matches them, and boosts and matches COLMAP databases.";
  // Every library error (bad input, files, configurations) raises featurebooster.Error.
  auto& error = pybind11::register_exception<featurebooster::Error>(m, "Error", PyExc_RuntimeError);
  error.attr("__doc__") = "A library error: bad input, files or configurations (the C++ message).";
  m.def("cpu_isa", &featurebooster::cpu_isa_name,
        "The SIMD target the fast engine uses on this CPU: 'avx512', 'avx2' or 'generic'.");
  featurebooster::python::add_booster(m);
  featurebooster::python::add_match(m);
  featurebooster::python::add_database(m);
}
