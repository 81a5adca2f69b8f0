// What the two halves of the extension _qshape share (docs/python.md):
// vec_env.cpp (the environment batches, and the module itself) and
// potential.cpp (the shaping potential of a trained source).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstdint>
#include <string>
#include <vector>

#include "qshape/envs/task.hpp"

namespace qshape::python {

namespace py = pybind11;

// Defines qshape.Potential in `m`.
void bind_potential(py::module_& m);

// The task called `name`: a built-in one, or one of the task files `tasks`
// (None, a path, or a list of paths). Throws py::value_error naming the
// unknown name, or a task file's error.
Task resolve_task(const std::string& name, const py::object& tasks);

// "(3, 4)" for an array of that shape.
std::string shape_text(const py::array& array);

// A seed from a Python integer; py::value_error outside [0, 2**64).
std::uint64_t seed_value(const py::handle& seed);

// Raises FileNotFoundError naming `what` unless `path` is an existing file.
void require_file(const std::string& path, const std::string& what);

}  // namespace qshape::python
