// Progress that tells the truth: the time left of a training run or a grid,
// estimated from the work left (environment steps and gradient updates) and
// what the work done so far took, and the text of a progress bar.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "qshape/experiment/experiment.hpp"
#include "qshape/experiment/experiment_config.hpp"

namespace qshape {

// Work of a run, or of part of one.
struct RunWork {
  double steps = 0;    // environment steps
  double updates = 0;  // gradient steps
};

// The gradient steps a run of these settings takes (the training loops of
// dqn.cpp and actor_critic.cpp: a phase of train_freq vector steps, then
// gradient_steps updates, or one per collected step if gradient_steps < 0,
// once past learning_starts). `episode_steps` is the length of an episode,
// for a train_freq counted in episodes. An estimate for the ETA only.
double planned_updates(std::int64_t total_timesteps, std::int64_t learning_starts, std::int64_t train_freq,
                       std::int64_t gradient_steps, std::int64_t n_envs, double episode_steps = 1);
RunWork planned_work(const AlgoConfig& config, double episode_steps);
// The planned work of a run of the grid (its cell's source or target settings).
RunWork planned_work(const GridConfig& grid, const RunSpec& run);

// Seconds per step and per update, fitted by least squares, t = a s + b u,
// to measured pieces of work. With pieces all of one mix of steps and
// updates the two cannot be told apart, so a and b then share the time in
// proportion (t = c (s + u)).
class WorkRate {
 public:
  void add(const RunWork& work, double seconds);
  bool known() const { return pieces_ > 0 && (total_steps_ + total_updates_) > 0; }
  double per_step() const;
  double per_update() const;
  // The predicted seconds of `work` (0 until known()).
  double seconds(const RunWork& work) const;

 private:
  void solve() const;
  double ss_ = 0, su_ = 0, uu_ = 0, st_ = 0, ut_ = 0;  // sums of the normal equations
  double total_steps_ = 0, total_updates_ = 0, total_seconds_ = 0;
  std::size_t pieces_ = 0;
  mutable bool solved_ = false;
  mutable double a_ = 0, b_ = 0;
};

// The seconds left of a grid: the predicted seconds of each run left, less
// what the runs in progress have run already (`running_seconds`), shared
// among min(jobs, runs left) workers. 0 when nothing is left; negative
// (unknown) if a prediction is (negative).
double grid_seconds_left(const std::vector<double>& run_seconds, double running_seconds, int jobs);

// The ETA of a grid's progress reports. Every run this process owns starts
// as work left; a finished run leaves it, and if complete, its wall time
// and actual work train the rate of its cell (an update of one network costs
// what an update of another does not) and the rate of the whole grid, used
// for cells none of whose runs has finished. Runs loaded from a checkpoint
// train them too: their stored times measure this grid's runs, where a
// count of runs loaded would only make the rest look quick.
class GridEta {
 public:
  GridEta(const GridConfig& grid, const RunShare& share, int jobs);
  void finished(const ExperimentProgress& p);
  double seconds_left(double running_seconds) const;
  double fraction_done() const;        // of the work, in [0, 1]
  double steps_done_here() const { return steps_here_; }  // env steps of the runs finished in this process
 private:
  const GridConfig& grid_;
  int jobs_;
  std::vector<RunWork> planned_;
  std::vector<char> left_;  // owned and not finished
  std::vector<WorkRate> cell_rates_;
  WorkRate grid_rate_;
  double total_ = 0, done_ = 0;  // planned work (steps + updates)
  double steps_here_ = 0;
};

// "4.2 s", "42 s", "3 min 05 s", "2 h 07 min"; "?" for a negative (unknown) time.
std::string format_duration(double seconds);
// "1.2k", "35.6M": a rate or count in three significant figures.
std::string format_count(double x);
// "[=========>          ]" of `width` cells between the brackets, fraction in [0, 1].
std::string progress_bar(double fraction, std::size_t width);

}  // namespace qshape
