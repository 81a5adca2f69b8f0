// qshape experiment GRID.toml --out results.h5 [--jobs N] [--checkpoints DIR], in one process or
// over the ranks of an MPI launch (mpiexec -n N qshape experiment ...)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "conventions.hpp"
#include "exit_codes.hpp"
#include "mpi_world.hpp"
#include "qshape/experiment/experiment.hpp"
#include "qshape/experiment/experiment_checkpoint.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/io/output_guard.hpp"
#include "qshape/experiment/progress.hpp"

namespace qshape::cli {

namespace {

struct ExperimentOptions {
  std::string grid;
  std::string out;
  std::string checkpoints;  // default: <out>.runs
  int jobs = 1;
  bool quiet = false;
  bool force = false;
};

// A grid's progress on stderr, after every finished run. ETA: the work
// left (steps and updates of the runs left) at the rates the finished runs
// took (progress.hpp, GridEta). On a terminal (and one process), a bar
// redrawn in place, with a line of its own for each run that failed or was
// skipped; else a line per run, prefixed by the rank when the grid is spread
// over MPI ranks (rank >= 0).
class GridProgress {
 public:
  GridProgress(const GridConfig& grid, const RunShare& share, int jobs, int rank)
      : eta_(grid, share, jobs), rank_(rank), terminal_(rank < 0 && stderr_is_terminal()) {}
  GridProgress(const GridProgress&) = delete;
  GridProgress& operator=(const GridProgress&) = delete;
  ~GridProgress() {
    if (drawn_) std::fputc('\n', stderr);
  }

  void operator()(const ExperimentProgress& p) {
    eta_.finished(p);
    const double left = eta_.seconds_left(p.running_seconds);
    const double rate = p.elapsed_seconds > 0 ? eta_.steps_done_here() / p.elapsed_seconds : 0;
    const RunOutcome& o = *p.last_outcome;
    const bool bad = o.status != RunOutcome::Status::Complete;
    if (terminal_) {
      if (bad || !o.message.empty()) std::fprintf(stderr, "\r\033[K%s\n", run_line(p).c_str());
      char text[160];
      std::snprintf(text, sizeof text, " %3.0f%%  %zu/%zu runs  %zu failed  %s steps/s  ETA %s",
                    100 * eta_.fraction_done(), p.done, p.total, p.failed, format_count(rate).c_str(),
                    format_duration(left).c_str());
      std::fprintf(stderr, "\r%s\033[K", fit_terminal(progress_bar(eta_.fraction_done(), 20) + text).c_str());
      drawn_ = p.done < p.total;
      if (!drawn_) std::fputc('\n', stderr);
    } else {
      const std::string prefix = rank_ >= 0 ? "rank " + std::to_string(rank_) + " " : "";
      std::fprintf(stderr, "%s%s  |  %zu failed, elapsed %s, ETA %s\n", prefix.c_str(), run_line(p).c_str(),
                   p.failed, format_duration(p.elapsed_seconds).c_str(), format_duration(left).c_str());
    }
    std::fflush(stderr);
  }

 private:
  static std::string run_line(const ExperimentProgress& p) {
    const RunOutcome& o = *p.last_outcome;
    std::string latest = status_name(o.status);
    if (o.status == RunOutcome::Status::Complete && !o.curves.evals.empty()) {
      char text[64];
      std::snprintf(text, sizeof text, "final return %.1f", o.curves.evals.back().mean());
      latest = text;
    }
    if (o.resumed) latest += " (from the checkpoint)";
    if (!o.message.empty()) latest += ": " + o.message;
    char head[64];
    std::snprintf(head, sizeof head, "[%zu/%zu] ", p.done, p.total);
    char took[32];
    std::snprintf(took, sizeof took, " (%.1f s): ", o.wall_time);
    return head + p.last->id + took + latest;
  }

  GridEta eta_;
  int rank_;
  bool terminal_;
  bool drawn_ = false;
};

// The sum over the ranks of the host steal time of each rank's machine,
// counted once per machine (ranks on one machine share its /proc/stat); -1
// if a machine does not report it. `cpus` gets the machines' CPUs.
double steal_over_machines(const MpiWorld& world, double steal, int& cpus) {
  const auto names = world.gather_all(world.processor_name());
  const bool first_on_machine =
      std::find(names.begin(), names.end(), names[static_cast<std::size_t>(world.rank())]) - names.begin() ==
      world.rank();
  cpus = static_cast<int>(world.sum(first_on_machine ? std::thread::hardware_concurrency() : 0));
  if (world.sum(steal < 0 ? 1 : 0) > 0) return -1;
  return world.sum(first_on_machine ? steal : 0);
}

// Every rank's GEMM samples, on every rank; worker w of rank r becomes
// worker r * jobs + w.
std::vector<GemmSample> gemm_samples_over_ranks(const MpiWorld& world, const std::vector<GemmSample>& mine, int jobs) {
  std::vector<double> flat;
  for (const auto& s : mine)
    flat.insert(flat.end(), {s.time, static_cast<double>(world.rank() * jobs + s.worker), s.gflops});
  const std::vector<double> all = world.gather_all(flat);
  std::vector<GemmSample> samples;
  for (std::size_t i = 0; i + 2 < all.size(); i += 3)
    samples.push_back({all[i], static_cast<std::int64_t>(all[i + 1]), all[i + 2]});
  return samples;
}

// True if `out` already holds the finished results of `grid`: said so, and
// the leftover checkpoints removed. Throws if `out` exists with anything else
// and --force was not given; results of this grid with runs still to do
// are replaced by the resumed grid's.
bool already_finished(const ExperimentOptions& o, const GridConfig& grid, const std::filesystem::path& checkpoints) {
  std::error_code error;
  if (o.force || !std::filesystem::exists(o.out, error)) return false;
  bool finished = false, same_grid = false;
  try {
    finished = results_are_finished(o.out, grid);
    same_grid = finished || h5::File::open(o.out).root().attr_string("grid_config") == grid.text;
  } catch (const std::exception&) {
    same_grid = false;  // not a results file of ours: refused below
  }
  if (finished) {
    std::printf("%s: already holds the finished results of grid '%s' (%zu runs); nothing to do (--force runs the "
                "grid again)\n", o.out.c_str(), grid.name.c_str(), grid.runs.size());
    remove_run_checkpoints(checkpoints);  // left by a grid stopped while removing them
    return true;
  }
  if (!same_grid)
    throw std::invalid_argument("--out '" + o.out + "' exists and holds no results of this grid; pass --force to "
                                "replace it");
  return false;
}

// One process, or one MPI rank of a launch: rank r runs the runs of the
// sources r, r + N, ... (RunShare) and saves them in the checkpoint
// directory, which must be one the ranks share (a shared filesystem across
// machines); rank 0 then loads them all from it and writes the results file.
void run_on(const ExperimentOptions& o, const MpiWorld& world) {
  const bool root = world.rank() == 0, distributed = world.size() > 1;
  const GridConfig grid = load_grid_config(o.grid);
  const std::filesystem::path checkpoints =
      o.checkpoints.empty() ? default_checkpoint_dir(o.out) : std::filesystem::path(o.checkpoints);
  // Before hours of work, not after: the output can be written, is no
  // input, and no other process writes it or the checkpoints.
  std::optional<OutputLock> out_lock, checkpoint_lock;
  int finished = 0;
  if (root) {
    check_writable_output("--out", o.out);
    check_not_an_input("--out", o.out, {o.grid});
    check_not_an_input("--checkpoints", checkpoints, {o.grid, o.out});
    out_lock.emplace(o.out);
    checkpoint_lock.emplace(checkpoints);
    finished = already_finished(o, grid, checkpoints);
    if (!distributed) {  // (over MPI, a temporary's pid may be another machine's)
      remove_stale_temporaries(o.out);
      remove_stale_temporaries_in(checkpoints);
    }
  }
  if (world.sum(finished) > 0) return;
  if (root && !o.quiet)
    std::fprintf(stderr, "qshape experiment: grid '%s', %zu cells, %zu seeds, %zu runs, %d jobs x %d ranks; "
                 "checkpoints in %s\n", grid.name.c_str(), grid.cells.size(), grid.seeds.size(), grid.runs.size(),
                 o.jobs, world.size(), checkpoints.c_str());
  const int rank = distributed ? world.rank() : -1;
  std::optional<GridProgress> shown;
  if (!o.quiet) shown.emplace(grid, RunShare{world.rank(), world.size()}, o.jobs, rank);
  const ExperimentProgressFn progress =
      o.quiet ? ExperimentProgressFn{} : [&shown](const ExperimentProgress& p) { (*shown)(p); };

  // The machine's own limit, sampled all through the grid (shared machines
  // drift): `jobs` single-thread GEMMs at once as it starts and as it ends
  // (about 0.2 s each time), and between runs a 0.05 s GEMM on each worker
  // at most every 30 s (under 0.2% of the workers' time). And what the runs
  // got of it: the process's CPU time and the time the host took from the
  // machine's CPUs (steal) while the grid ran.
  GemmSampler gemm(static_cast<std::size_t>(o.jobs));
  gemm.add_all(concurrent_gemm_gflops(o.jobs));
  const auto start = std::chrono::steady_clock::now();
  const double cpu_start = process_cpu_seconds(), steal_start = host_steal_seconds();
  auto outcomes = run_experiment(grid, o.jobs, progress, checkpoints, RunShare{world.rank(), world.size()},
                                 [&gemm](std::size_t worker) { gemm.between_runs(worker); });
  if (distributed) {
    // Collective, so it returns once every rank has its runs saved.
    std::vector<std::uint8_t> resumed(grid.runs.size());
    for (std::size_t i = 0; i < grid.runs.size(); ++i) resumed[i] = outcomes[i].resumed;
    world.max_each(resumed);
    if (root) {
      // Every complete run loads; a failed or skipped one (never saved) runs
      // again here and ends as it did on its rank.
      outcomes = run_experiment(grid, o.jobs, [&](const ExperimentProgress& p) {
        if (progress && !p.last_outcome->resumed) progress(p);
      }, checkpoints);
      for (std::size_t i = 0; i < grid.runs.size(); ++i) outcomes[i].resumed = outcomes[i].resumed && resumed[i];
    }
  }
  shown.reset();  // ends the bar's line
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double cpu_end = process_cpu_seconds(), steal_end = host_steal_seconds();
  gemm.add_all(concurrent_gemm_gflops(o.jobs));
  const std::vector<GemmSample> samples = gemm_samples_over_ranks(world, gemm.samples(), o.jobs);
  GridTiming timing{.wall_time = wall,
                    .jobs = o.jobs * world.size(),
                    .gemm_gflops = time_averaged_gflops(samples),
                    .gemm_samples = samples,
                    .cpu_time = world.sum(cpu_end - cpu_start),
                    .steal_time = -1,
                    .cpus = 0};
  timing.steal_time =
      steal_over_machines(world, steal_start >= 0 && steal_end >= 0 ? steal_end - steal_start : -1, timing.cpus);

  std::size_t bad = 0, resumed = 0;
  if (root) {
    write_experiment_results(o.out, grid, outcomes, timing);
    for (const auto& outcome : outcomes) {
      bad += outcome.status != RunOutcome::Status::Complete;
      resumed += outcome.resumed;
    }
    if (!o.quiet)
      std::printf("%s: %zu runs in %.1f s with %d jobs x %d ranks (%zu from checkpoints), %zu complete, %zu failed "
                  "or skipped; single-thread GEMM %.1f GFLOP/s per job (%zu samples)\n",
                  o.out.c_str(), outcomes.size(), wall, o.jobs, world.size(), resumed, outcomes.size() - bad, bad,
                  timing.gemm_gflops, samples.size());
    // results.h5 now holds everything the checkpoints held; they are kept
    // only while some run is still to be done (running the grid again redoes those).
    if (bad == 0) remove_run_checkpoints(checkpoints);
    std::size_t unsaved = 0;
    for (const auto& outcome : outcomes) unsaved += !outcome.checkpoint_error.empty();
    if (unsaved > 0)
      std::fprintf(stderr, "qshape: warning: %zu of %zu checkpoints could not be saved (first: %s); the results file "
                   "has every run, but a resumed grid would run those again\n", unsaved, outcomes.size(),
                   std::find_if(outcomes.begin(), outcomes.end(), [](const RunOutcome& x) {
                     return !x.checkpoint_error.empty();
                   })->checkpoint_error.c_str());
    for (std::size_t i = 0; i < outcomes.size(); ++i)
      if (outcomes[i].status != RunOutcome::Status::Complete)
        std::fprintf(stderr, "  %s %s: %s\n", grid.runs[i].id.c_str(), status_name(outcomes[i].status).c_str(),
                     outcomes[i].message.c_str());
  }
  // Every rank exits as rank 0 does.
  if (world.sum(static_cast<double>(bad)) > 0) throw ExitCode{exit_code::kRunsFailed};
}

void run(const ExperimentOptions& o) {
  const MpiWorld world;
  world.check_launcher();
  if (world.size() == 1) return run_on(o, world);
  try {
    run_on(o, world);
  } catch (const ExitCode&) {
    throw;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "qshape: error on rank %d of %d: %s\n", world.rank(), world.size(), e.what());
    world.abort(1);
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
      ->transform(integer_in(1, 1024))
      ->capture_default_str();
  cmd->add_option("--checkpoints", o->checkpoints,
                  "directory where each finished run is saved at once; a stopped grid run again with it resumes "
                  "(default: <out>.runs, removed once every run is complete)");
  cmd->add_flag("--quiet", o->quiet, "print nothing but errors (failed runs and failed checkpoint saves are listed)");
  cmd->add_flag("--force", o->force, "replace an existing --out file, even the finished results of this grid");
  cmd->callback([o] { run(*o); });
}

}  // namespace qshape::cli
