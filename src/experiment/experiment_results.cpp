// write_experiment_results: the runner's part of results.h5 (/runs
// attributes, /sources), on top of results_file.hpp's header, curves and
// summaries. Layout: docs/results_layout.md.
#include <map>

#include "qshape/experiment/experiment.hpp"
#include "qshape/experiment/results_file.hpp"
#include "qshape/io/run_file.hpp"

namespace qshape {

namespace {

using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

void write_run(const h5::Group& group, const GridConfig& grid, const RunSpec& run, const RunOutcome& out) {
  const CellSpec& cell = grid.cells[run.cell];
  group.set_attr_string("run_id", run.id);
  group.set_attr_string("cell", cell.name);
  group.set_attr_string("role", run.role == RunRole::Source ? "source" : "target");
  group.set_attr_string("algo", algo_name(cell.algo));
  group.set_attr_string("method", run.method);
  if (run.role == RunRole::Target) write_method_attributes(group, run.method);
  group.set_attr_int("seed", static_cast<std::int64_t>(run.seed));
  group.set_attr_string("task", run.task);
  group.set_attr_string("source_task", cell.source_task);
  group.set_attr_int("source_run", static_cast<std::int64_t>(run.source_run));
  group.set_attr_string("status", status_name(out.status));
  group.set_attr_string("message", out.message);
  group.set_attr_string("model_hash", out.model_hash);
  group.set_attr_string("config", out.config_toml);
  write_run_curves(group, out.curves);
  group.set_attr_double("wall_time", out.wall_time);  // the whole run, Z sampling included
}

// /sources/<cell>/seed<k>: the source networks and Z (its arrays, as a Z file's /z).
void write_source(const h5::Group& group, std::size_t run_index, const RunOutcome& out) {
  group.set_attr_int("run", static_cast<std::int64_t>(run_index));
  group.set_attr_string("model_hash", out.model_hash);
  const auto model = group.create_group("model");
  for (const auto& [name, net] : out.networks) save_mlp(model.create_group(name), net);
  if (!out.z) return;
  const ZSet& z = *out.z;
  const auto zg = group.create_group("z");
  const RowMajor e = z.embeddings.transpose();  // (|Z|, d), row i = e_i
  zg.write<float>("embeddings", {e.data(), static_cast<std::size_t>(e.size())}, static_cast<std::size_t>(e.rows()),
                  static_cast<std::size_t>(e.cols()));
  zg.write<float>("values", {z.values.data(), static_cast<std::size_t>(z.values.size())});
  zg.set_attr_string("model_hash", z.model_hash);
  zg.set_attr_string("network", z.network_name);
  zg.set_attr_string("source_task", z.source_task);
  if (out.z_rollout) {
    zg.write<std::int64_t>("episode", out.z_rollout->pair_episode);
    zg.write<std::int64_t>("step", out.z_rollout->pair_step);
    zg.set_attr_string("policy", out.z_rollout->policy);
    zg.set_attr_int("episodes", static_cast<std::int64_t>(out.z_rollout->episodes.size()));
    zg.set_attr_int("seed", static_cast<std::int64_t>(out.z_rollout->seed));
    zg.set_attr_double("mean_return", out.z_rollout->mean_return());
  }
}

}  // namespace

void write_experiment_results(const std::string& path, const GridConfig& grid, const std::vector<RunOutcome>& outcomes,
                              const GridTiming& timing) {
  if (outcomes.size() != grid.runs.size())
    throw std::invalid_argument("write_experiment_results: " + std::to_string(outcomes.size()) + " outcomes for " +
                                std::to_string(grid.runs.size()) + " runs");
  h5::AtomicFileWriter writer(path);
  const auto root = writer.root();
  write_results_header(root, grid.name, grid.text);
  root.set_attr_double("grid_wall_time", timing.wall_time);
  root.set_attr_int("jobs", timing.jobs);
  if (timing.gemm_gflops > 0) root.set_attr_double("gemm_gflops", timing.gemm_gflops);
  if (!timing.gemm_samples.empty()) {
    const std::size_t n = timing.gemm_samples.size();
    std::vector<double> time(n), gflops(n);
    std::vector<std::int64_t> worker(n);
    for (std::size_t i = 0; i < n; ++i) {
      time[i] = timing.gemm_samples[i].time;
      worker[i] = timing.gemm_samples[i].worker;
      gflops[i] = timing.gemm_samples[i].gflops;
    }
    const auto samples = root.create_group("gemm_samples");
    samples.write<double>("time", time);
    samples.write<std::int64_t>("worker", worker);
    samples.write<double>("gflops", gflops);
  }
  if (timing.cpu_time >= 0) root.set_attr_double("grid_cpu_time", timing.cpu_time);
  if (timing.steal_time >= 0 && timing.cpus > 0) {
    root.set_attr_double("host_steal_time", timing.steal_time);
    root.set_attr_int("cpus", timing.cpus);
  }
  std::int64_t resumed = 0;
  for (const auto& out : outcomes) resumed += out.resumed;
  root.set_attr_int("resumed_runs", resumed);  // loaded from checkpoints: not part of grid_wall_time
  const auto runs = root.create_group("runs");
  for (std::size_t i = 0; i < grid.runs.size(); ++i) write_run(runs.create_group(std::to_string(i)), grid, grid.runs[i], outcomes[i]);
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    const RunSpec& run = grid.runs[i];
    if (run.role != RunRole::Source || outcomes[i].status != RunOutcome::Status::Complete) continue;
    write_source(root.create_group("sources/" + grid.cells[run.cell].name + "/seed" + std::to_string(run.seed)), i,
                 outcomes[i]);
  }
  // Summaries of the complete runs, per cell and method (sources as "source").
  std::map<std::pair<std::size_t, std::string>, MethodCurves> groups;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    const RunSpec& run = grid.runs[i];
    auto& g = groups[{run.cell, run.method}];
    g.cell = grid.cells[run.cell].name;
    g.method = run.method;
    if (outcomes[i].status == RunOutcome::Status::Complete) g.runs.push_back(&outcomes[i].curves);
  }
  std::vector<MethodCurves> list;
  for (auto& [key, g] : groups) list.push_back(std::move(g));
  write_summary(root, list, SummaryOptions{}, &grid);
  writer.commit();
}

}  // namespace qshape
