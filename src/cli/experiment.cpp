// qshape experiment GRID.toml --out results.h5 [--jobs N] [--checkpoints DIR]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>

#include "commands.hpp"
#include "qshape/experiment.hpp"
#include "qshape/experiment_checkpoint.hpp"
#include "qshape/nn_bench.hpp"

namespace qshape::cli {

namespace {

struct ExperimentOptions {
  std::string grid;
  std::string out;
  std::string checkpoints;  // default: <out>.runs
  int jobs = 1;
  bool quiet = false;
};

void print_progress(const ExperimentProgress& p) {
  const double eta = p.done > 0 ? p.elapsed_seconds / p.done * (p.total - p.done) : 0;
  const RunOutcome& o = *p.last_outcome;
  std::string latest = status_name(o.status);
  if (o.status == RunOutcome::Status::Complete && !o.curves.evals.empty()) {
    char text[64];
    std::snprintf(text, sizeof text, "final return %.1f", o.curves.evals.back().mean());
    latest = text;
  }
  if (o.resumed) latest += " (from the checkpoint)";
  if (!o.message.empty()) latest += ": " + o.message;
  std::fprintf(stderr, "[%zu/%zu] %s (%.1f s): %s  |  %zu failed, elapsed %.0f s, ETA %.0f s\n", p.done, p.total,
               p.last->id.c_str(), o.wall_time, latest.c_str(), p.failed, p.elapsed_seconds, eta);
}

void run(const ExperimentOptions& o) {
  const GridConfig grid = load_grid_config(o.grid);
  check_output_path("--out", o.out);  // before hours of work, not after
  const std::filesystem::path checkpoints =
      o.checkpoints.empty() ? default_checkpoint_dir(o.out) : std::filesystem::path(o.checkpoints);
  std::fprintf(stderr, "qshape experiment: grid '%s', %zu cells, %zu seeds, %zu runs, %d jobs; checkpoints in %s\n",
               grid.name.c_str(), grid.cells.size(), grid.seeds.size(), grid.runs.size(), o.jobs,
               checkpoints.c_str());
  // The machine's own limit, as the grid starts and ends (shared machines
  // drift): `jobs` single-thread GEMMs at once, about 0.2 s each time.
  // And what the runs got of it: the process's CPU time and the time the
  // host took from the machine's CPUs (steal) while the grid ran.
  const double gemm_start = concurrent_gemm_gflops(o.jobs);
  const auto start = std::chrono::steady_clock::now();
  const double cpu_start = process_cpu_seconds(), steal_start = host_steal_seconds();
  const auto outcomes = run_experiment(grid, o.jobs, o.quiet ? ExperimentProgressFn{} : print_progress, checkpoints);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double cpu_end = process_cpu_seconds(), steal_end = host_steal_seconds();
  const double gemm_end = concurrent_gemm_gflops(o.jobs);
  write_experiment_results(o.out, grid, outcomes,
                           {.wall_time = wall,
                            .jobs = o.jobs,
                            .gemm_gflops = 0.5 * (gemm_start + gemm_end),
                            .cpu_time = cpu_end - cpu_start,
                            .steal_time = steal_start >= 0 && steal_end >= 0 ? steal_end - steal_start : -1,
                            .cpus = static_cast<int>(std::thread::hardware_concurrency())});
  std::size_t bad = 0, resumed = 0;
  for (const auto& outcome : outcomes) {
    bad += outcome.status != RunOutcome::Status::Complete;
    resumed += outcome.resumed;
  }
  std::printf("%s: %zu runs in %.1f s with %d jobs (%zu from checkpoints), %zu complete, %zu failed or skipped\n",
              o.out.c_str(), outcomes.size(), wall, o.jobs, resumed, outcomes.size() - bad, bad);
  // results.h5 now holds everything the checkpoints held; they are kept only
  // while some run is still to be done (running the grid again redoes those).
  if (bad == 0) remove_run_checkpoints(checkpoints);
  if (bad > 0) {
    for (std::size_t i = 0; i < outcomes.size(); ++i)
      if (outcomes[i].status != RunOutcome::Status::Complete)
        std::fprintf(stderr, "  %s %s: %s\n", grid.runs[i].id.c_str(), status_name(outcomes[i].status).c_str(),
                     outcomes[i].message.c_str());
    throw ExitCode{2};
  }
}

}  // namespace

void add_experiment_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("experiment", "Run an experiment grid (TOML) and write one results file (HDF5)");
  auto o = std::make_shared<ExperimentOptions>();
  cmd->add_option("grid", o->grid, "grid config (data/experiments/*.toml; format: docs/experiment_config.md)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", o->out, "results file to write")->required();
  cmd->add_option("--jobs", o->jobs, "runs in parallel (each single-threaded; results do not depend on it)")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  cmd->add_option("--checkpoints", o->checkpoints,
                  "directory where each finished run is saved at once; a stopped grid run again with it resumes "
                  "(default: <out>.runs, removed once every run is complete)");
  cmd->add_flag("--quiet", o->quiet, "no progress lines");
  cmd->callback([o] { run(*o); });
}

}  // namespace qshape::cli
