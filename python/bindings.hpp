#pragma once
// The parts of the module, defined in one file each and called from module.cpp.
#include <pybind11/pybind11.h>

namespace featurebooster::python {

namespace py = pybind11;

// f() with the GIL released: the library's work touches no Python object (callbacks into Python
// take the GIL back themselves), so other Python threads run meanwhile.
template <typename F>
auto without_gil(F&& f) {
  const py::gil_scoped_release released;
  return f();
}

void add_booster(py::module_& m);
void add_match(py::module_& m);
void add_database(py::module_& m);

}  // namespace featurebooster::python
