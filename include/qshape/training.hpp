// What every training run records, whatever the algorithm: the learning
// curve (raw environment returns of training episodes), periodic greedy
// evaluations, and progress reports for long runs.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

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
};

using ProgressFn = std::function<void(const Progress&)>;

// Mean, sample standard deviation, min and max of returns.
struct ReturnStats {
  double mean, std, min, max;
};
ReturnStats return_stats(const std::vector<double>& returns);

}  // namespace qshape
