// qshape.Potential: the shaping potential Phi of a trained source and its Z
// on a target task, ShapingPotential of the library (docs/python.md).
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>

#include "bindings.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/z_file.hpp"
#include "qshape/transfer/method.hpp"
#include "qshape/transfer/source_model.hpp"

namespace qshape::python {

namespace {

std::string text_of(const py::handle& path) {
  return py::str(py::module_::import("os").attr("fspath")(path)).cast<std::string>();
}

class Potential {
 public:
  Potential(const py::object& run_file, const py::object& z_file, const std::string& target_task,
            const std::string& kind, const py::object& seed, const py::object& tasks)
      : target_(resolve_task(target_task, tasks)), kind_(potential_by_name(kind)), seed_(seed_value(seed)) {
    const std::string run_path = text_of(run_file);
    require_file(run_path, "run file");
    std::optional<std::string> z_path;
    if (!z_file.is_none()) {
      z_path = text_of(z_file);
      require_file(*z_path, "Z file");
    }
    if (kind_ == PotentialKind::SourceValue && z_path)
      throw py::value_error("potential source-value reads no Z; pass z_file=None");
    try {
      SourceModel source = load_source_model(run_path);
      std::optional<ZSet> z;
      if (z_path) z = load_z_file(*z_path);
      z_size_ = z ? z->values.size() : -1;
      potential_.emplace(std::move(source), z ? &*z : nullptr, target_, kind_, seed_);
    } catch (const std::runtime_error& e) {  // a file that is not what it should be
      throw py::value_error(e.what());
    }
  }

  // phi (B,) float32 = Phi(obs_j[, torque_j]) for obs (B, obs_dim).
  py::array_t<float> phi(const py::handle& obs, const py::object& actions) {
    const auto d = static_cast<py::ssize_t>(obs_dim());
    py::array given = py::array::ensure(obs);
    if (!given || given.dtype().kind() != 'f')
      throw py::value_error("obs must be a float array (B, " + std::to_string(d) + ")" +
                            (given ? ", got dtype " + py::str(given.dtype()).cast<std::string>() : std::string()));
    if (given.ndim() != 2 || given.shape(1) != d)
      throw py::value_error("obs must have shape (B, " + std::to_string(d) + ") for task '" + target_.name +
                            "', got " + shape_text(given) + (given.ndim() == 1 ? " (one observation: obs[None])" : ""));
    const auto b = given.shape(0);
    const auto o = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(given);
    for (py::ssize_t j = 0; j < b; ++j)
      for (py::ssize_t k = 0; k < d; ++k)
        if (!std::isfinite(o.data()[j * d + k]))
          throw py::value_error("obs[" + std::to_string(j) + "] is not finite (as float32): " +
                                py::repr(given[py::int_(j)]).cast<std::string>());
    py::array_t<float, py::array::c_style | py::array::forcecast> torques;
    const bool with_torques = potential_->takes_action();
    if (with_torques) {
      if (actions.is_none())
        throw py::value_error("the potential of an actor-critic source (" + algo_name(potential_->source().info.algo) +
                              ") reads actions: pass phi(obs, torques) with torques (B,)");
      py::array a = py::array::ensure(actions);
      if (!a || a.dtype().kind() != 'f')
        throw py::value_error("actions must be float torques (B,)" +
                              (a ? ", got dtype " + py::str(a.dtype()).cast<std::string>() : std::string()));
      const bool column = a.ndim() == 2 && a.shape(1) == 1;
      if (!(a.ndim() == 1 || column) || a.shape(0) != b)
        throw py::value_error("actions must have shape (" + std::to_string(b) + ",) or (" + std::to_string(b) +
                              ", 1), one torque per observation, got " + shape_text(a));
      torques = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(a);
      for (py::ssize_t j = 0; j < b; ++j)
        if (!std::isfinite(torques.data()[j]))
          throw py::value_error("torque " + std::to_string(j) + " is not finite (as float32)");
    } else if (!actions.is_none()) {
      throw py::value_error("the potential of a " + algo_name(potential_->source().info.algo) +
                            " source reads no actions: call phi(obs)");
    }
    py::array_t<float> phi(b);
    if (b == 0) return phi;
    float* const out = phi.mutable_data();
    const float* const obs_data = o.data();
    const float* const torque_data = with_torques ? torques.data() : nullptr;
    {
      py::gil_scoped_release release;
      const std::lock_guard<std::mutex> lock(mutex_);  // the potential's scratch memory
      const Eigen::Map<const Eigen::MatrixXf> obs_matrix(obs_data, d, b);
      const Eigen::Map<const Eigen::MatrixXf> torque_row(torque_data, torque_data ? 1 : 0, b);
      potential_->evaluate(obs_matrix, torque_row, Eigen::Map<Eigen::VectorXf>(out, b));
    }
    return phi;
  }

  std::size_t obs_dim() const { return target_.obs_dim(); }
  const ShapingPotential& potential() const { return *potential_; }
  const Task& target() const { return target_; }
  PotentialKind kind() const { return kind_; }
  std::uint64_t seed() const { return seed_; }
  py::object z_size() const { return z_size_ < 0 ? py::object(py::none()) : py::object(py::int_(z_size_)); }

 private:
  Task target_;
  PotentialKind kind_;
  std::uint64_t seed_;
  Eigen::Index z_size_ = -1;
  std::optional<ShapingPotential> potential_;
  std::mutex mutex_;
};

}  // namespace

void bind_potential(py::module_& m) {
  py::class_<Potential>(m, "Potential",
                        "The shaping potential Phi of a trained source (its run file) and its Z (a Z file) on a "
                        "target task; kind is 'z' (the paper's) or a control: 'constant', 'shuffled', "
                        "'random-embedding', 'source-value' (no Z).")
      .def(py::init<const py::object&, const py::object&, const std::string&, const std::string&, const py::object&,
                    const py::object&>(),
           py::arg("run_file"), py::arg("z_file"), py::arg("target_task"), py::arg("kind") = "z",
           py::arg("seed") = 0, py::arg("tasks") = py::none())
      .def("phi", &Potential::phi, py::arg("obs"), py::arg("actions") = py::none(),
           "Phi (B,) float32 for obs (B, obs_dim) and, for actor-critic sources, the torques (B,) the target "
           "learner commands.")
      .def_property_readonly("takes_action", [](const Potential& p) { return p.potential().takes_action(); })
      .def_property_readonly("kind", [](const Potential& p) { return potential_name(p.kind()); })
      .def_property_readonly("obs_dim", &Potential::obs_dim)
      .def_property_readonly("embedding_dim",
                             [](const Potential& p) { return p.potential().source().embedding_dim(); })
      .def_property_readonly("z_size", &Potential::z_size)
      .def_property_readonly("algo", [](const Potential& p) { return algo_name(p.potential().source().info.algo); })
      .def_property_readonly("source_task", [](const Potential& p) { return p.potential().source().task.name; })
      .def_property_readonly("target_task", [](const Potential& p) { return p.target().name; })
      .def_property_readonly("seed", [](const Potential& p) { return p.seed(); })
      .def_property_readonly("model_hash", [](const Potential& p) { return p.potential().source().model_hash; })
      .def("__repr__", [](const Potential& p) {
        return "qshape.Potential(source='" + p.potential().source().path + "' (" +
               algo_name(p.potential().source().info.algo) + " on " + p.potential().source().task.name +
               "), target_task='" + p.target().name + "', kind='" + potential_name(p.kind()) + "')";
      });
}

}  // namespace qshape::python
