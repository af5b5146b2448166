// featurebooster.match: the library's matcher on numpy descriptors.
#include <pybind11/stl.h>

#include <featurebooster/core/matcher.hpp>
#include <optional>

#include "bindings.hpp"
#include "numpy_arrays.hpp"

namespace featurebooster::python {
namespace {

using namespace pybind11::literals;

// float32 rows, or uint8 rows of packed bits.
MatchableDescriptors matchable(const py::handle& descriptors, const std::string& name) {
  MatchableDescriptors m;
  if (py::isinstance<py::array>(descriptors) &&
      py::reinterpret_borrow<py::array>(descriptors).dtype().equal(py::dtype::of<std::uint8_t>())) {
    m.binary = true;
    m.bits = map_rows<std::uint8_t>(rows_of<std::uint8_t>(descriptors, name));
  } else {
    m.floats = map_rows<float>(rows_of<float>(descriptors, name + " (float32 or packed uint8)"));
  }
  return m;
}

py::tuple match(const py::handle& first, const py::handle& second, std::optional<double> max_ratio,
                std::optional<double> max_distance, bool cross_check,
                const std::string& float_product) {
  const MatchableDescriptors a = matchable(first, "desc1");
  const MatchableDescriptors b = matchable(second, "desc2");
  MatchOptions options;
  options.max_ratio = max_ratio;
  options.max_distance = max_distance;
  options.cross_check = cross_check;
  options.product = parse_float_product(float_product);
  const MatchList matches = without_gil([&] { return match_descriptors(a, b, options); });
  const std::vector<double> distances = without_gil([&] { return match_distances(a, b, matches); });
  py::array_t<std::int32_t> pairs({static_cast<py::ssize_t>(matches.size()), py::ssize_t{2}});
  auto p = pairs.mutable_unchecked<2>();
  for (std::size_t k = 0; k < matches.size(); ++k) {
    const auto r = static_cast<py::ssize_t>(k);
    p(r, 0) = static_cast<std::int32_t>(matches[k][0]);
    p(r, 1) = static_cast<std::int32_t>(matches[k][1]);
  }
  return py::make_tuple(
      pairs, py::array_t<double>(static_cast<py::ssize_t>(distances.size()), distances.data()));
}

}  // namespace

void add_match(py::module_& m) {
  m.def("match", &match, "desc1"_a, "desc2"_a, "max_ratio"_a = py::none(),
        "max_distance"_a = py::none(), "cross_check"_a = true, "float_product"_a = "exact",
        "Nearest-neighbour matching, the same code as `colmap_boost match`. float32 rows: L2 "
        "distance; uint8 rows: packed bits, Hamming distance. max_ratio: Lowe's ratio test "
        "(None: off); max_distance: keep distances <= it (None: off); cross_check: mutual "
        "nearest neighbours only; float_product: 'exact', or 'bf16' / 'int8' products on CPUs with "
        "AVX512-BF16 / VNNI, candidates re-measured exactly (nearly every match the same, faster). "
        "Returns (matches, distances): an M x 2 int32 array of (index in desc1, index in desc2), "
        "ordered by the first index, and M float64 distances (bits for binary). A Booster's "
        "defaults are in its config['match'].");
}

}  // namespace featurebooster::python
