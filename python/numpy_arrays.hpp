#pragma once
// Checked numpy <-> library conversions shared by the bindings. Inputs must have the dtype the
// library works in (no silent casts); a non-contiguous array is copied once.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <featurebooster/core/error.hpp>
#include <featurebooster/core/types.hpp>
#include <string>

#include "bindings.hpp"

namespace featurebooster::python {

// numpy's name of a dtype, e.g. "float64".
inline std::string type_name(const py::dtype& dtype) {
  return py::str(static_cast<const py::handle&>(dtype)).cast<std::string>();
}

// A C-contiguous view of `object` as a 2-D array of T, `columns` wide unless negative.
template <typename T>
py::array_t<T, py::array::c_style> rows_of(const py::handle& object, const std::string& name,
                                           py::ssize_t columns = -1) {
  if (!py::isinstance<py::array>(object)) {
    throw Error(name + " must be a numpy array, got " +
                py::str(py::type::of(object).attr("__name__")).cast<std::string>());
  }
  const auto array = py::reinterpret_borrow<py::array>(object);
  const py::dtype expected = py::dtype::of<T>();
  if (!array.dtype().equal(expected)) {
    throw Error(name + " must have dtype " + type_name(expected) + ", got " +
                type_name(array.dtype()));
  }
  if (array.ndim() != 2) {
    throw Error(name + " must be 2-D (rows x columns), got " + std::to_string(array.ndim()) +
                " dimensions");
  }
  if (columns >= 0 && array.shape(1) != columns) {
    throw Error(name + " must have " + std::to_string(columns) + " columns, got " +
                std::to_string(array.shape(1)));
  }
  return py::array_t<T, py::array::c_style>::ensure(array);
}

template <typename T>
using RowMap = Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;

template <typename T>
RowMap<T> map_rows(const py::array_t<T, py::array::c_style>& a) {
  return RowMap<T>(a.data(), a.shape(0), a.shape(1));
}

// A new numpy array holding a copy of `m`.
template <typename Matrix>
py::array_t<typename Matrix::Scalar> to_numpy(const Matrix& m) {
  py::array_t<typename Matrix::Scalar> out(
      {static_cast<py::ssize_t>(m.rows()), static_cast<py::ssize_t>(m.cols())});
  Eigen::Map<
      Eigen::Matrix<typename Matrix::Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      out.mutable_data(), m.rows(), m.cols()) = m;
  return out;
}

}  // namespace featurebooster::python
