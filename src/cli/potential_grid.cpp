// qshape potential --model SOURCE.h5 --z Z.h5 --task TASK --out PHI.h5 [--grid N] [--actions M]
//
// Evaluates the shaping potential Phi of a source model and its Z over a grid
// of target-task states (and, for actor-critic sources, torques), in the
// folded and the explicit form, and writes a potential file
// (docs/hdf5_layout.md, "Potential file"); tools/plot_potential.py draws it.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "conventions.hpp"
#include "qshape/agents/actor_critic.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/experiment/resources.hpp"
#include "qshape/nn/potential_model.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/z_file.hpp"

namespace qshape::cli {

namespace {

inline constexpr std::string_view kPotentialFormat = "qshape-potential";
inline constexpr std::int64_t kPotentialFormatVersion = 1;
// Queries evaluated per chunk: bounds the memory of the embeddings (d x chunk floats).
constexpr Eigen::Index kChunk = 8192;

struct PotentialOptions {
  std::string model;
  std::string z;
  std::string task;
  std::vector<std::string> task_files;  // user-defined tasks
  std::string out;
  std::int64_t grid = 101;
  std::int64_t actions = 9;
  bool force = false;
};

// One axis of the 2-D state grid.
struct Axis {
  std::string name;   // dataset attribute `name`, e.g. "theta"
  std::string label;  // axis label with units, for plots
  std::vector<double> values;
};

// n points from low to high inclusive (n >= 2), low + (high - low) k / (n - 1).
std::vector<double> linspace(double low, double high, std::size_t n) {
  std::vector<double> v(n);
  for (std::size_t k = 0; k < n; ++k) v[k] = low + (high - low) * static_cast<double>(k) / static_cast<double>(n - 1);
  v.back() = high;
  return v;
}

// The M torques of an actor-critic grid: y_k = -1 + 2k / (M - 1) (y = 0 for
// M = 1) placed by the rescale map, so they are evenly spaced along the union
// of the target intervals laid end to end, whatever the target's own map.
std::vector<double> grid_torques(Task target, std::size_t m) {
  target.action_map = ActionMapKind::Rescale;
  const UnitActionMap map(target);
  std::vector<double> torques(m);
  for (std::size_t k = 0; k < m; ++k)
    torques[k] = map.torque(m == 1 ? 0.0 : -1.0 + 2.0 * static_cast<double>(k) / static_cast<double>(m - 1));
  return torques;
}

void run_potential(const PotentialOptions& o) {
  std::vector<std::string> inputs{o.model, o.z};
  inputs.insert(inputs.end(), o.task_files.begin(), o.task_files.end());
  check_output("--out", o.out, inputs, o.force);
  const Task target = find_task(o.task, read_task_files(o.task_files));
  SourceModel source = load_source_model(o.model);
  {
    // The states and both potentials, their copy in the file being written, and Z as read.
    const double n = static_cast<double>(o.grid), m = source.takes_action() ? static_cast<double>(o.actions) : 1;
    const double bytes = 2 * 4 * n * n * (static_cast<double>(target.obs_dim()) + 2 * m) +
                         2 * static_cast<double>(input_file_bytes(o.z));
    check_memory(static_cast<std::uint64_t>(bytes), "qshape potential: a grid of " + std::to_string(o.grid) + " x " +
                 std::to_string(o.grid) + (source.takes_action() ? " states x " + std::to_string(o.actions) + " torques" : " states"),
                 "lower --grid or --actions");
  }
  const ZSet z = load_z_file(o.z);
  ShapingPotential potential(source, z, target);  // refuses a Z of another model, or a task that does not fit
  PotentialModel explicit_model(z.embeddings, z.values);

  // The 2-D state grid (axis 0 varies slowest) and its observations.
  const auto n = static_cast<std::size_t>(o.grid);
  const std::size_t obs_dim = target.obs_dim();
  Axis a0, a1;
  std::string slice;
  std::vector<float> states;  // (N * N) x obs_dim, row-major
  states.reserve(n * n * obs_dim);
  if (target.family == EnvFamily::Pendulum) {
    const double max_speed = PendulumParams{}.max_speed;
    a0 = {"theta", "pendulum angle theta (rad, 0 = upright)", linspace(-std::numbers::pi, std::numbers::pi, n)};
    a1 = {"thdot", "angular velocity (rad/s)", linspace(-max_speed, max_speed, n)};
    slice = "the whole Pendulum state space: obs = [cos theta, sin theta, thdot]";
    for (const double th : a0.values)
      for (const double thdot : a1.values)
        states.insert(states.end(), {static_cast<float>(std::cos(th)), static_cast<float>(std::sin(th)),
                                     static_cast<float>(thdot)});
  } else {
    a0 = {"theta1", "first joint angle theta1 (rad, 0 = hanging down)", linspace(-std::numbers::pi, std::numbers::pi, n)};
    a1 = {"theta2", "second joint angle theta2 (rad, relative to link 1)",
          linspace(-std::numbers::pi, std::numbers::pi, n)};
    slice = "Acrobot slice at rest: dtheta1 = dtheta2 = 0, obs = [cos t1, sin t1, cos t2, sin t2, 0, 0]";
    for (const double t1 : a0.values)
      for (const double t2 : a1.values)
        states.insert(states.end(), {static_cast<float>(std::cos(t1)), static_cast<float>(std::sin(t1)),
                                     static_cast<float>(std::cos(t2)), static_cast<float>(std::sin(t2)), 0.0f, 0.0f});
  }
  const bool with_actions = potential.takes_action();
  const std::vector<double> torques = with_actions ? grid_torques(target, static_cast<std::size_t>(o.actions))
                                                   : std::vector<double>{};
  const std::size_t m = with_actions ? torques.size() : 1;

  // Query q = (i * N + j) * M + k: state (i, j), torque k; phi in that order is (N, N, M) row-major.
  const std::size_t points = n * n, queries = points * m;
  std::vector<float> phi(queries), phi_explicit(queries);
  Eigen::MatrixXf obs, torque_row, unit_row, embeddings, out;
  MlpScratch<float> scratch;
  for (std::size_t start = 0; start < queries; start += kChunk) {
    const auto count = static_cast<Eigen::Index>(std::min<std::size_t>(kChunk, queries - start));
    obs.resize(static_cast<Eigen::Index>(obs_dim), count);
    torque_row.resize(1, count);
    unit_row.resize(with_actions ? 1 : 0, count);
    for (Eigen::Index c = 0; c < count; ++c) {
      const std::size_t q = start + static_cast<std::size_t>(c);
      obs.col(c) = Eigen::Map<const Eigen::VectorXf>(states.data() + (q / m) * obs_dim,
                                                     static_cast<Eigen::Index>(obs_dim));
      torque_row(0, c) = with_actions ? static_cast<float>(torques[q % m]) : 0.0f;
      if (with_actions) unit_row(0, c) = source.unit_action(torques[q % m]);
    }
    potential.evaluate(obs, torque_row, Eigen::Map<Eigen::VectorXf>(phi.data() + start, count));
    potential.source().embed(obs, unit_row, embeddings, out, scratch);
    explicit_model.explicit_form(Eigen::Map<Eigen::VectorXf>(phi_explicit.data() + start, count), embeddings);
  }
  double max_difference = 0;
  for (std::size_t q = 0; q < queries; ++q)
    max_difference = std::max(max_difference, std::abs(static_cast<double>(phi[q]) - phi_explicit[q]));
  // The two forms' bounds of potential.hpp added: (d + 8) u S + (1.5 d + 4) u S, S = mean |q_i|.
  const double d = static_cast<double>(z.embeddings.rows());
  const double s = z.values.cast<double>().cwiseAbs().mean();
  const double bound = (2.5 * d + 12) * 0x1.0p-24 * s;

  h5::AtomicFileWriter writer(o.out);
  const h5::Group root = writer.root();
  h5::write_format(root, kPotentialFormat, kPotentialFormatVersion);
  root.set_attr_string("model_hash", source.model_hash);
  root.set_attr_string("source_model", o.model);
  root.set_attr_string("z_file", o.z);
  root.set_attr_string("source_task", source.task.name);
  root.set_attr_string("task", target.name);
  root.set_attr_string("action_space", target.action_space.describe());
  root.set_attr_string("algo", algo_name(source.info.algo));
  root.set_attr_string("network", source.network_name);
  root.set_attr_int("embedding_layer", source.embedding_net.num_layers() - 2);
  root.set_attr_int("z_size", z.embeddings.cols());
  root.set_attr_int("embedding_dim", z.embeddings.rows());
  root.set_attr_int("grid", o.grid);
  root.set_attr_int("takes_action", with_actions ? 1 : 0);
  root.set_attr_string("slice", slice);
  root.set_attr_string(
      "formula",
      std::string("phi[i, j") + (with_actions ? ", k" : "") + "] = Phi(states[i * N + j]" +
          (with_actions ? ", torques[k]" : "") + ") = (1/|Z|) sum_n cos(z, e_n) q_n with z = " +
          (with_actions ? "z(s, a): the ReLU output of layer embedding_layer of /model/critic_0 on [obs; torque]"
                        : "z(s): the ReLU output of layer embedding_layer of /model/q_network on obs") +
          " of source_model, (e_n, q_n) = rows of /z/embeddings and /z/values of z_file, cos(x, 0) = 0; "
          "phi by the folded form <z, w> / ||z||, w = (1/|Z|) sum_n q_n e_n / ||e_n||; phi_explicit by the "
          "explicit normalised matrix product");
  root.set_attr_double("max_abs_difference", max_difference);
  root.set_attr_double("difference_bound", bound);
  for (const auto& [key, axis] : {std::pair<std::string, const Axis*>{"axis_0", &a0}, {"axis_1", &a1}}) {
    const h5::Dataset ds = root.write<double>(key, axis->values);
    ds.set_attr_string("name", axis->name);
    ds.set_attr_string("label", axis->label);
  }
  root.write<float>("states", states, points, obs_dim);
  h5::Shape shape{n, n};
  if (with_actions) {
    std::vector<float> torque_values(torques.begin(), torques.end()), unit_values;
    for (const double torque : torques) unit_values.push_back(source.unit_action(torque));
    root.write<float>("torques", torque_values);
    root.write<float>("source_actions", unit_values);
    shape.push_back(m);
  }
  h5x::write_float_array(root, "phi", phi, shape);
  h5x::write_float_array(root, "phi_explicit", phi_explicit, shape);
  writer.commit();

  const auto [lo, hi] = std::minmax_element(phi.begin(), phi.end());
  const std::string over = "(" + a0.name + ", " + a1.name + ")" + (with_actions ? " x " + std::to_string(m) + " torques" : "");
  std::printf("%s: Phi of %s (%s) on %s over %zu x %zu %s: min %.4g max %.4g; |folded - explicit| <= %.3g (bound %.3g)\n",
              o.out.c_str(), source.model_hash.c_str(), source.network_name.c_str(), target.name.c_str(), n, n,
              over.c_str(), *lo, *hi, max_difference, bound);
}

}  // namespace

void add_potential_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("potential", "Evaluate the shaping potential of a source model and its Z over a "
                                              "grid of target-task states (and torques) and write it to HDF5");
  auto o = std::make_shared<PotentialOptions>();
  cmd->add_option("--model", o->model, "source run file written by qshape train")->required();
  cmd->add_option("--z", o->z, "Z file written by qshape sample-z from that model")->required();
  cmd->add_option("--task", o->task, "target task (its family must be the source's): " + joined(task_names()) + ", or one of a --tasks file")->required();
  cmd->add_option("--tasks", o->task_files, "TOML file of user-defined tasks (repeatable)")->check(CLI::ExistingFile);
  cmd->add_option("--out", o->out, "potential file to write")->required();
  // Bounded so that the N^2 M queries are counted without overflow.
  cmd->add_option("--grid", o->grid, "grid points per state axis (N x N states)")
      ->transform(integer_in(2, 1 << 16))
      ->capture_default_str();
  cmd->add_option("--actions", o->actions, "torques spanning the target action space (actor-critic sources)")
      ->transform(integer_in(1, 1 << 16))
      ->capture_default_str();
  cmd->add_flag("--force", o->force, "replace an existing --out file");
  cmd->callback([o] { run_potential(*o); });
}

}  // namespace qshape::cli
