#include "qshape/io/run_file.hpp"

#include "qshape/core/algo.hpp"
#include "qshape/io/replay_file.hpp"

#include <limits>
#include <stdexcept>

namespace qshape {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using RowMajorMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

std::string layer_name(int k) { return "layer_" + std::to_string(k); }

// /task: the task's definition (docs/hdf5_layout.md, "Task: /task").
void save_task(const h5::Group& group, const Task& task) {
  group.set_attr_string("name", task.name);
  group.set_attr_string("env", task.family_name());
  const ActionSpace& space = task.action_space;
  group.set_attr_string("kind", space.is_discrete() ? "discrete" : "continuous");
  if (space.is_discrete()) {
    group.write<double>("torques", space.torques());
  } else {
    std::vector<double> bounds;  // [n x 2], row-major: low, high of each interval
    for (const auto& [low, high] : space.intervals()) bounds.insert(bounds.end(), {low, high});
    group.write<double>("intervals", bounds, space.intervals().size(), 2);
    group.set_attr_string("action_map", action_map_name(task.action_map));
  }
}

Task load_task(const h5::Group& group) {
  const std::string name = group.attr_string("name");
  const EnvFamily family = env_family_by_name(group.attr_string("env"));
  const std::string kind = group.attr_string("kind");
  if (kind == "discrete") return make_task(name, family, ActionSpace::discrete(group.read_1d<double>("torques")));
  if (kind != "continuous")
    throw std::runtime_error(group.describe() + ": kind is '" + kind + "', expected \"discrete\" or \"continuous\"");
  const auto bounds = group.read_2d<double>("intervals");
  if (bounds.cols != 2)
    throw std::runtime_error(group.describe() + ": intervals has " + std::to_string(bounds.cols) +
                             " columns, expected 2 (low, high)");
  std::vector<TorqueInterval> intervals;
  for (std::size_t i = 0; i < bounds.rows; ++i) intervals.push_back({bounds.values[2 * i], bounds.values[2 * i + 1]});
  // Files written before action maps were data always rescaled.
  const ActionMapKind map =
      group.has_attr("action_map") ? action_map_by_name(group.attr_string("action_map")) : ActionMapKind::Rescale;
  return make_task(name, family, ActionSpace::continuous(std::move(intervals)), map);
}

}  // namespace

namespace {

// layer_<k>/weight (out, in) and layer_<k>/bias (out,) of every Linear layer of net.
void write_layer_arrays(const h5::Group& group, const Mlp<float>& net) {
  for (int k = 0; k < net.num_layers(); ++k) {
    const auto layer = group.create_group(layer_name(k));
    const RowMajorMatrix w = net.weight(k);  // (out, in), row-major as HDF5 stores it
    layer.write<float>("weight", {w.data(), static_cast<std::size_t>(w.size())}, static_cast<std::size_t>(w.rows()),
                       static_cast<std::size_t>(w.cols()));
    const auto b = net.bias(k);
    layer.write<float>("bias", {b.data(), static_cast<std::size_t>(b.size())});
  }
}

// Reads what write_layer_arrays wrote into net (whose sizes say the shapes); throws on non-finite values.
void read_layer_arrays(const h5::Group& group, Mlp<float>& net) {
  const auto& sizes = net.sizes();
  for (int k = 0; k < net.num_layers(); ++k) {
    const auto out = static_cast<std::size_t>(sizes[k + 1]), in = static_cast<std::size_t>(sizes[k]);
    RowMajorMatrix w(out, in);
    group.read_into<float>(layer_name(k) + "/weight", {w.data(), out * in}, {out, in});
    net.weight(k) = w;
    auto b = net.bias(k);
    group.read_into<float>(layer_name(k) + "/bias", {b.data(), out}, {out});
    if (!w.allFinite() || !b.allFinite())
      throw std::runtime_error(group.describe() + ": " + layer_name(k) + " holds non-finite values (NaN or inf)");
  }
}

}  // namespace

void save_mlp(const h5::Group& group, const Mlp<float>& net) {
  std::vector<std::int64_t> sizes(net.sizes().begin(), net.sizes().end());
  group.set_attr_ints("layer_sizes", sizes);
  group.set_attr_string("hidden_activation", "relu");
  group.set_attr_string("output_activation", "linear");
  // Index of the activation that is the embedding: the last hidden layer,
  // i.e. the output of Linear layer num_layers - 2 after its ReLU.
  group.set_attr_int("embedding_layer", net.num_layers() - 2);
  write_layer_arrays(group, net);
}

Mlp<float> load_mlp(const h5::Group& group) {
  const auto sizes64 = group.attr_ints("layer_sizes");
  if (sizes64.size() < 2) throw std::runtime_error(group.describe() + ": layer_sizes needs at least two entries");
  std::vector<Eigen::Index> sizes(sizes64.begin(), sizes64.end());
  // Bounded before anything is allocated: a small file must not claim gigabytes.
  constexpr Eigen::Index kMaxWidth = 1 << 16, kMaxWeights = Eigen::Index{1} << 26;
  if (sizes.size() > 64) throw std::runtime_error(group.describe() + ": layer_sizes has more than 64 entries");
  for (auto s : sizes)
    if (s < 1 || s > kMaxWidth)
      throw std::runtime_error(group.describe() + ": layer_sizes entries must be in [1, " + std::to_string(kMaxWidth) +
                               "], got " + std::to_string(s));
  for (std::size_t k = 0; k + 1 < sizes.size(); ++k)
    if (sizes[k] * sizes[k + 1] > kMaxWeights)
      throw std::runtime_error(group.describe() + ": layer " + std::to_string(k) + " would hold " +
                               std::to_string(sizes[k] * sizes[k + 1]) + " weights, more than " +
                               std::to_string(kMaxWeights));
  std::size_t weights = 0;
  for (std::size_t k = 0; k + 1 < sizes.size(); ++k) weights += static_cast<std::size_t>((sizes[k] + 1) * sizes[k + 1]);
  h5::check_claim({weights}, 3 * sizeof(float), group.describe() + " (layer_sizes)");  // parameters, gradients, a copy
  Mlp<float> net(sizes);
  read_layer_arrays(group, net);
  return net;
}

void save_adam_state(const h5::Group& group, const Mlp<float>& net, const AdamState<float>& state) {
  if (state.first_moment.size() != net.parameters().size() || state.second_moment.size() != net.parameters().size())
    throw std::invalid_argument("save_adam_state " + group.describe() + ": the moments do not fit the network");
  group.set_attr_int("step", state.step_count);
  write_layer_arrays(group.create_group("exp_avg"), Mlp<float>(net.sizes(), state.first_moment));
  write_layer_arrays(group.create_group("exp_avg_sq"), Mlp<float>(net.sizes(), state.second_moment));
}

AdamState<float> load_adam_state(const h5::Group& group, const Mlp<float>& net) {
  AdamState<float> state;
  state.step_count = group.attr_int("step");
  if (state.step_count < 0)
    throw std::runtime_error(group.describe() + ": step is " + std::to_string(state.step_count) + ", must be >= 0");
  Mlp<float> arena(net.sizes());
  read_layer_arrays(group.open_group("exp_avg"), arena);
  state.first_moment = arena.parameters();
  read_layer_arrays(group.open_group("exp_avg_sq"), arena);
  if ((arena.parameters().array() < 0).any())
    throw std::runtime_error(group.describe() + ": exp_avg_sq holds negative values");
  state.second_moment = arena.parameters();
  return state;
}

void write_run_curves(const h5::Group& run, const TrainCurves& curves) {
  const auto train = run.create_group("curves/train");
  const std::size_t e = curves.episodes.size();
  std::vector<double> returns(e), wall(e);
  std::vector<std::int64_t> lengths(e), end_steps(e);
  for (std::size_t i = 0; i < e; ++i) {
    returns[i] = curves.episodes[i].episode_return;
    lengths[i] = curves.episodes[i].length;
    end_steps[i] = curves.episodes[i].end_step;
    wall[i] = curves.episodes[i].wall_time;
  }
  train.write<double>("episode_return", returns);
  train.write<std::int64_t>("episode_length", lengths);
  train.write<std::int64_t>("end_step", end_steps);
  train.write<double>("wall_time", wall);

  const auto eval = run.create_group("curves/eval");
  const std::size_t k = curves.evals.empty() ? 0 : curves.evals.front().returns.size();
  std::vector<std::int64_t> steps;
  std::vector<double> means, all;
  for (const auto& r : curves.evals) {
    if (r.returns.size() != k)
      throw std::invalid_argument("write_run_curves: evaluations have different episode counts (" +
                                  std::to_string(r.returns.size()) + " and " + std::to_string(k) + ")");
    steps.push_back(r.step);
    means.push_back(r.returns.empty() ? kNaN : r.mean());
    all.insert(all.end(), r.returns.begin(), r.returns.end());
  }
  eval.write<std::int64_t>("step", steps);
  eval.write<double>("mean_return", means);
  eval.write<double>("returns", all, curves.evals.size(), k);

  run.set_attr_int("total_steps", curves.steps);
  run.set_attr_int("updates", curves.updates);
  run.set_attr_double("wall_time", curves.wall_time);
}

TrainCurves read_run_curves(const h5::Group& run) {
  TrainCurves curves;
  const auto returns = run.read_1d<double>("curves/train/episode_return");
  const auto lengths = run.read_1d<std::int64_t>("curves/train/episode_length");
  const auto end_steps = run.read_1d<std::int64_t>("curves/train/end_step");
  const auto wall = run.read_1d<double>("curves/train/wall_time");
  const std::size_t e = returns.size();
  if (lengths.size() != e || end_steps.size() != e || wall.size() != e)
    throw std::runtime_error(run.describe() + ": curves/train datasets differ in length");
  for (std::size_t i = 0; i < e; ++i) curves.episodes.push_back({returns[i], lengths[i], end_steps[i], wall[i]});
  const auto steps = run.read_1d<std::int64_t>("curves/eval/step");
  const auto all = run.read_2d<double>("curves/eval/returns");
  if (all.rows != steps.size())
    throw std::runtime_error(run.describe() + ": curves/eval/returns has " + std::to_string(all.rows) +
                             " rows but step has " + std::to_string(steps.size()));
  for (std::size_t v = 0; v < steps.size(); ++v)
    curves.evals.push_back({steps[v], std::vector<double>(all.values.begin() + static_cast<std::ptrdiff_t>(v * all.cols),
                                                          all.values.begin() + static_cast<std::ptrdiff_t>((v + 1) * all.cols))});
  curves.steps = run.attr_int("total_steps");
  curves.updates = run.attr_int("updates");
  curves.wall_time = run.attr_double("wall_time");
  return curves;
}

void write_method_attributes(const h5::Group& group, const std::string& method_label) {
  const MethodSpec method = parse_method(method_label);
  group.set_attr_string("base_method", method_name(method.method));
  group.set_attr_string("potential", method.uses_shaping() ? potential_name(method.potential) : "");
  group.set_attr_string("terminal_potential", method.uses_shaping() ? terminal_potential_name(method.terminal) : "");
  group.set_attr_string("direct_optimizer", method.uses_source_weights() ? direct_optimizer_name(method.optimizer) : "");
}

void write_run_file(const std::string& path, const RunInfo& info, const TrainCurves& curves,
                    const std::vector<std::pair<std::string, const Mlp<float>*>>& networks,
                    const ReplayBuffer* replay, const std::vector<AdamState<float>>& optimizers) {
  write_run_file(path, info, task_by_name(info.task), curves, networks, replay, optimizers);
}

void write_run_file(const std::string& path, const RunInfo& info, const Task& task, const TrainCurves& curves,
                    const std::vector<std::pair<std::string, const Mlp<float>*>>& networks,
                    const ReplayBuffer* replay, const std::vector<AdamState<float>>& optimizers) {
  if (!optimizers.empty() && optimizers.size() != networks.size())
    throw std::invalid_argument("write_run_file " + path + ": " + std::to_string(optimizers.size()) +
                                " optimiser states for " + std::to_string(networks.size()) + " networks");
  if (task.name != info.task)
    throw std::invalid_argument("write_run_file " + path + ": run info names task '" + info.task +
                                "', the task definition is '" + task.name + "'");
  h5::AtomicFileWriter writer(path);
  const auto root = writer.root();
  h5::write_format(root, kRunFormat, kRunFormatVersion);
  root.set_attr_string("task", info.task);
  root.set_attr_string("algo", algo_name(info.algo));
  root.set_attr_string("method", info.method);
  write_method_attributes(root, info.method);
  root.set_attr_int("seed", static_cast<std::int64_t>(info.seed));
  root.set_attr_string("config", info.config_toml);
  root.set_attr_string("source_model", info.source_model);
  root.set_attr_string("source_hash", info.source_hash);
  root.set_attr_string("z_file", info.z_file);
  root.set_attr_string("status", "complete");

  save_task(root.create_group("task"), task);

  const auto model = root.create_group("model");
  for (const auto& [name, net] : networks) save_mlp(model.create_group(name), *net);
  if (!optimizers.empty()) {
    const auto optimizer = root.create_group("optimizer");
    for (std::size_t i = 0; i < networks.size(); ++i)
      save_adam_state(optimizer.create_group(networks[i].first), *networks[i].second, optimizers[i]);
  }

  write_run_curves(root, curves);

  if (replay) write_replay_buffer(root.create_group("replay"), *replay);
  writer.commit();
}

namespace {

RunInfo run_info_of(const std::string& path, const h5::Group& root) {
  RunInfo info;
  try {
    info.format_version = h5::check_format(root, kRunFormat, 1, kRunFormatVersion);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not a qshape run file: " + e.what());
  }
  info.task = root.attr_string("task");
  try {
    info.algo = algo_by_name(root.attr_string("algo"));
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  info.method = root.attr_string("method");
  info.seed = static_cast<std::uint64_t>(root.attr_int("seed"));
  info.config_toml = root.attr_string("config");
  // Written since the transfer methods; absent from older (scratch) run files.
  for (auto [name, field] : {std::pair{"source_model", &info.source_model}, std::pair{"source_hash", &info.source_hash},
                             std::pair{"z_file", &info.z_file}})
    if (root.has_attr(name)) *field = root.attr_string(name);
  return info;
}

// The stored /task, or for older files the built-in task named by info.task.
Task run_task_of(const std::string& path, const h5::Group& root, const RunInfo& info) {
  if (!root.is_group("task")) {
    try {
      return task_by_name(info.task);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(path + ": has no /task definition (written before run files stored it) and " +
                               e.what());
    }
  }
  Task task = [&] {
    try {
      return load_task(root.open_group("task"));
    } catch (const std::exception& e) {
      throw std::runtime_error(path + ": malformed /task: " + e.what());
    }
  }();
  if (task.name != info.task)
    throw std::runtime_error(path + ": /task defines task '" + task.name + "', the root attribute task is '" +
                             info.task + "'");
  return task;
}

}  // namespace

RunInfo read_run_info(const std::string& path) {
  const auto file = h5::File::open(path);
  return run_info_of(path, file.root());
}

Task read_run_task(const std::string& path) {
  const auto file = h5::File::open(path);
  const auto root = file.root();
  return run_task_of(path, root, run_info_of(path, root));
}

LoadedModel load_run_model(const std::string& path, const std::string& network) {
  const auto file = h5::File::open(path);
  const auto root = file.root();
  RunInfo info = run_info_of(path, root);
  Task task = run_task_of(path, root, info);
  const std::string group = "model/" + network;
  if (!root.is_group(group)) throw std::runtime_error(path + ": has no network '" + network + "' (/" + group + ")");
  return {std::move(info), std::move(task), load_mlp(root.open_group(group))};
}

SourceModel load_source_model(const std::string& run_path) {
  RunInfo info = read_run_info(run_path);
  const Algo algo = info.algo;
  if (!algo_traits(algo).discrete && info.format_version < 2)
    throw std::runtime_error(run_path + ": a " + algo_name(algo) + " run of format version " +
                             std::to_string(info.format_version) +
                             ", whose critics read torques in N m; sources now read scaled actions in [-1, 1] "
                             "(SB3's units): retrain the source with this qshape");
  Task task = read_run_task(run_path);
  const std::vector<std::string>& names = algo_traits(algo).networks;
  std::vector<Mlp<float>> nets;
  for (const auto& name : names) nets.push_back(load_run_model(run_path, name).net);
  // /optimizer is optional (written since direct:carry); if present, it holds every network's state.
  std::vector<AdamState<float>> optimizers;
  const auto file = h5::File::open(run_path);
  const auto root = file.root();
  if (root.is_group("optimizer")) {
    for (std::size_t i = 0; i < names.size(); ++i) {
      if (!root.is_group("optimizer/" + names[i]))
        throw std::runtime_error(run_path + ": /optimizer has no state for network '" + names[i] + "'");
      optimizers.push_back(load_adam_state(root.open_group("optimizer/" + names[i]), nets[i]));
    }
  }
  std::vector<const Mlp<float>*> views;
  for (const auto& net : nets) views.push_back(&net);
  return SourceModel::from_networks(run_path, std::move(info), std::move(task), views, std::move(optimizers));
}

}  // namespace qshape
