// What every training run records, whatever the algorithm: the learning
// curve (raw environment returns of training episodes), periodic greedy
// evaluations, and progress reports for long runs.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/core/env_columns.hpp"
#include "qshape/core/state_archive.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"

namespace qshape {

// One finished training episode.
struct EpisodeRecord {
  double episode_return;  // raw environment return (never the shaped reward)
  std::int64_t length;    // steps in the episode
  std::int64_t end_step;  // total environment steps of the run when it ended
  double wall_time;       // seconds since the run started, when it ended
};

// One evaluation: K deterministic episodes at a point of training.
struct EvalRecord {
  std::int64_t step;             // total environment steps when evaluated
  std::vector<double> returns;   // [K] raw returns
  double mean() const;
};

struct TrainCurves {
  std::vector<EpisodeRecord> episodes;
  std::vector<EvalRecord> evals;  // the last one is the final evaluation
  double wall_time = 0;           // seconds for the whole run
  std::int64_t steps = 0;         // environment steps taken
  std::int64_t updates = 0;       // gradient steps taken
};

// A snapshot for a progress line.
struct Progress {
  std::int64_t steps;
  std::int64_t total_steps;
  std::int64_t episodes;
  double recent_mean_return;  // mean of the last 100 training episodes (NaN before the first)
  double elapsed_seconds;
  std::int64_t updates;  // gradient steps so far
};

using ProgressFn = std::function<void(const Progress&)>;

// The bookkeeping every training loop shares (dqn.cpp, actor_critic.cpp):
// the run's clock, each finished training episode (into curves.episodes, and
// the last 100 returns for progress lines), the schedule of the periodic
// evaluations, and progress reports at most twice a second.
class TrainingLog {
 public:
  // The run's clock starts here.
  TrainingLog(TrainCurves& curves, ProgressFn progress, std::int64_t total_timesteps, std::int64_t eval_freq);
  double seconds() const;  // since the run started

  // After a vector step of n envs that brought the run to num_timesteps:
  // next_obs ([obs_dim][n]) <- each transition's s', that is the step's obs,
  // or the kept final observation where an episode ended (never the reset
  // one); each ended episode is recorded. Returns how many ended.
  std::size_t record_step(const EnvColumns<float>& out, std::size_t n, std::int64_t num_timesteps,
                          std::vector<float>& next_obs);
  // Whether a periodic evaluation is due at num_timesteps (SB3
  // EvalCallback), moving the schedule on if so. Never at the end of the
  // run: the final evaluation, of the network the run returns, is the
  // caller's, after its last training phase.
  bool evaluation_due(std::int64_t num_timesteps);
  // After a training phase: a progress report if half a second has passed since the last one.
  void phase_done(std::int64_t num_timesteps);
  // The end of the run: curves.steps and curves.wall_time, and a last report.
  void finish(std::int64_t num_timesteps);

  // The curves so far and the schedules, as entries `prefix`/...; a restored
  // log continues them, its clock from the saved run's elapsed time.
  void save_state(StateArchive& archive, const std::string& prefix) const;
  void restore_state(const StateArchive& archive, const std::string& prefix);

 private:
  void report(std::int64_t num_timesteps) const;

  using Clock = std::chrono::steady_clock;
  TrainCurves& curves_;
  ProgressFn progress_;
  std::int64_t total_timesteps_;
  std::int64_t eval_freq_;
  std::int64_t next_eval_;
  Clock::time_point start_;
  double elapsed_before_ = 0;  // seconds the run had taken before it was resumed
  double last_report_ = 0;
  std::deque<double> recent_;  // the last 100 training returns
};

// A run whose loss, weights or actions became non-finite: which network, and
// at which step (-1 until the training loop adds it).
class DivergedError : public std::runtime_error {
 public:
  DivergedError(std::string network, const std::string& what, std::int64_t step = -1)
      : std::runtime_error("diverged" + (step >= 0 ? " at step " + std::to_string(step) : std::string()) + ": " +
                           network + " " + what),
        network_(std::move(network)), what_(what), step_(step) {}
  DivergedError at_step(std::int64_t step) const { return {network_, what_, step}; }
  const std::string& network() const { return network_; }
  std::int64_t step() const { return step_; }

 private:
  std::string network_, what_;
  std::int64_t step_;
};

// A network's parameters and an optimiser's moments and step count, as entries of a run's saved state.
template <class Scalar>
void save_network(StateArchive& archive, const std::string& name, const Mlp<Scalar>& net) {
  archive.put(name, std::span<const Scalar>(net.parameters().data(), static_cast<std::size_t>(net.parameter_count())));
}
template <class Scalar>
void restore_network(const StateArchive& archive, const std::string& name, Mlp<Scalar>& net) {
  archive.get(name, std::span<Scalar>(net.parameters().data(), static_cast<std::size_t>(net.parameter_count())));
}
template <class Scalar>
void save_optimizer(StateArchive& archive, const std::string& name, const Adam<Scalar>& adam) {
  const auto n = static_cast<std::size_t>(adam.parameter_count());
  archive.put(name + "/exp_avg", std::span<const Scalar>(adam.first_moment().data(), n));
  archive.put(name + "/exp_avg_sq", std::span<const Scalar>(adam.second_moment().data(), n));
  archive.put_int(name + "/step", adam.step_count());
}
template <class Scalar>
void restore_optimizer(const StateArchive& archive, const std::string& name, Adam<Scalar>& adam) {
  AdamState<Scalar> state{typename Adam<Scalar>::Vector(adam.parameter_count()),
                          typename Adam<Scalar>::Vector(adam.parameter_count()), archive.get_int(name + "/step")};
  const auto n = static_cast<std::size_t>(adam.parameter_count());
  archive.get(name + "/exp_avg", std::span<Scalar>(state.first_moment.data(), n));
  archive.get(name + "/exp_avg_sq", std::span<Scalar>(state.second_moment.data(), n));
  adam.set_state(state);
}

// Mean, sample standard deviation, min and max of returns.
struct ReturnStats {
  double mean, std, min, max;
};
ReturnStats return_stats(const std::vector<double>& returns);

}  // namespace qshape
