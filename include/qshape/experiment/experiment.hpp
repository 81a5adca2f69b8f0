// Running an experiment grid: every run of a GridConfig, in
// parallel over runs, each run single-threaded and a pure function of its
// settings and seed, so the results are the same for any number of jobs.
//
// Order: runs start in the grid's order, every source (each followed by its
// Z, sample_z on the source task) before every target; a target that needs
// its source waits until that source has finished. A target run of method m in cell c with grid seed k
// learns from the source of (c, k). Seeds: a source run trains with seed k;
// Z is sampled with seed stream_key(k, cell, kZSeedDomain); every target run
// of (c, k) trains with seed k too, so scratch, direct and shaping start from
// the same initial networks and exploration streams (common random numbers:
// the methods' differences are paired, not blurred by initialisation).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "qshape/experiment/experiment_config.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/bench/nn_bench.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/agents/training.hpp"
#include "qshape/io/z_file.hpp"

namespace qshape {


// What one run of the grid produced.
struct RunOutcome {
  enum class Status { Pending, Complete, Failed, Diverged, Skipped };
  Status status = Status::Pending;
  std::string message;   // why it failed or was skipped
  std::string checkpoint_error;  // why its checkpoint could not be saved ("" if saved or none)
  bool resumed = false;  // loaded from a checkpoint (experiment_checkpoint.hpp), not run now
  TrainCurves curves;    // raw returns
  double wall_time = 0;  // seconds, the whole run (Z sampling included for sources)
  std::string model_hash;   // network_hash of the run's embedding network (q_network or critic_0)
  std::string config_toml;  // the run's resolved settings
  // Source runs only: the trained networks (name, net), their Adam states in the same order, and Z.
  std::vector<std::pair<std::string, Mlp<float>>> networks;
  std::vector<AdamState<float>> optimizers;
  std::optional<ZSet> z;
  std::optional<ZRollout> z_rollout;
};

// "pending", "complete", "failed", "diverged" (non-finite losses, weights or actions) or "skipped".
std::string status_name(RunOutcome::Status status);

// A progress snapshot, reported after every finished run.
struct ExperimentProgress {
  std::size_t done = 0;       // runs finished (any status)
  std::size_t total = 0;
  std::size_t failed = 0;     // failed, diverged or skipped
  double elapsed_seconds = 0;
  const RunSpec* last = nullptr;       // the run that just finished
  const RunOutcome* last_outcome = nullptr;
  double running_seconds = 0;  // how long the runs still in progress have run so far, summed (for an ETA)
};
using ExperimentProgressFn = std::function<void(const ExperimentProgress&)>;
using BetweenRunsFn = std::function<void(std::size_t worker)>;

// One process's share of a grid spread over `count` processes (MPI ranks),
// by source: the runs of source i (the source and every target that learns
// from it, scratch included) belong to process i % count. Sources are
// numbered cell by cell, seed by seed, so each cell's seeds spread evenly.
struct RunShare {
  int index = 0;
  int count = 1;
  bool owns(const RunSpec& run) const {
    return run.source_run % static_cast<std::size_t>(count) == static_cast<std::size_t>(index);
  }
};

// Runs every run of `grid` with `jobs` worker threads (>= 1), each run on
// one thread (OpenMP inside a run is set to one thread). A run that throws
// is recorded as Failed with its message; the targets of a failed source are
// Skipped (except scratch, which needs no source); the others go on.
// Returns one outcome per grid.runs entry, in order. `progress` is called
// after every run, from the worker that ran it, under a lock.
//
// With a `checkpoint_dir` (created if missing), every run that completes is
// saved there at once, and runs already saved there are loaded instead of
// run (experiment_checkpoint.hpp), reported through `progress` first. A
// damaged checkpoint is run again, with a warning on stderr. A save that
// fails is reported on stderr at once (whatever `progress` is) and in the
// run's checkpoint_error; the grid goes on, the run stays in memory for the
// results file, and only a resume would have to run it again.
//
// With a `share`, only the runs it owns are run (or loaded); the others stay
// Pending, and progress counts only the owned ones.
//
// `between_runs(w)` is called by worker w (0 <= w < min(jobs, runs)) before
// each run it takes, outside any lock: the CLI samples the machine's GEMM
// rate there (GemmSampler).
std::vector<RunOutcome> run_experiment(const GridConfig& grid, int jobs, const ExperimentProgressFn& progress = {},
                                       const std::filesystem::path& checkpoint_dir = {}, const RunShare& share = {},
                                       const BetweenRunsFn& between_runs = {});

// How long a grid took and what the machine gave it while it ran: root
// attributes of results.h5 (docs/results_layout.md), none of which the
// results depend on. Negative or zero values are "not measured" and not written.
struct GridTiming {
  double wall_time = 0;    // seconds for the whole grid
  int jobs = 1;
  // Single-thread GEMM rate (GFLOP/s) as the grid ran: the time average
  // (time_averaged_gflops) of the samples (GemmSampler).
  double gemm_gflops = 0;
  std::vector<GemmSample> gemm_samples;
  double cpu_time = -1;    // CPU seconds (user + system) the process got while the grid ran
  double steal_time = -1;  // seconds the host took from the machine's CPUs meanwhile (host_steal_seconds)
  int cpus = 0;            // the machine's CPUs (the steal time is summed over them)
};

// Writes results.h5 atomically (layout: docs/results_layout.md): the grid
// text, every run with its curves and attributes, each source's networks and
// Z, and per cell and method the summary curves across seeds, and `timing`
// as root attributes (`qshape report --compute` reads them).
void write_experiment_results(const std::string& path, const GridConfig& grid, const std::vector<RunOutcome>& outcomes,
                              const GridTiming& timing = {});

}  // namespace qshape
