// What every training run records, whatever the algorithm: the learning
// curve (raw environment returns of training episodes), periodic greedy
// evaluations, and progress reports for long runs.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <vector>

#include "qshape/core/env_columns.hpp"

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

 private:
  void report(std::int64_t num_timesteps) const;

  using Clock = std::chrono::steady_clock;
  TrainCurves& curves_;
  ProgressFn progress_;
  std::int64_t total_timesteps_;
  std::int64_t eval_freq_;
  std::int64_t next_eval_;
  Clock::time_point start_;
  double last_report_ = 0;
  std::deque<double> recent_;  // the last 100 training returns
};

// Mean, sample standard deviation, min and max of returns.
struct ReturnStats {
  double mean, std, min, max;
};
ReturnStats return_stats(const std::vector<double>& returns);

}  // namespace qshape
