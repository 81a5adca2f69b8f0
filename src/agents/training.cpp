#include "qshape/agents/training.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <utility>

namespace qshape {

double EvalRecord::mean() const { return return_stats(returns).mean; }

TrainingLog::TrainingLog(TrainCurves& curves, ProgressFn progress, std::int64_t total_timesteps,
                         std::int64_t eval_freq)
    : curves_(curves), progress_(std::move(progress)), total_timesteps_(total_timesteps), eval_freq_(eval_freq),
      next_eval_(eval_freq > 0 ? eval_freq : std::numeric_limits<std::int64_t>::max()), start_(Clock::now()) {}

double TrainingLog::seconds() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }

std::size_t TrainingLog::record_step(const EnvColumns<float>& out, std::size_t n, std::int64_t num_timesteps,
                                     std::vector<float>& next_obs) {
  std::copy(out.obs.begin(), out.obs.end(), next_obs.begin());
  const std::size_t obs_dim = next_obs.size() / n;
  std::size_t ended = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!(out.terminated[i] || out.truncated[i])) continue;
    for (std::size_t k = 0; k < obs_dim; ++k) next_obs[k * n + i] = out.final_obs[k * n + i];
    curves_.episodes.push_back({out.final_return[i], out.final_length[i], num_timesteps, seconds()});
    recent_.push_back(out.final_return[i]);
    if (recent_.size() > 100) recent_.pop_front();
    ++ended;
  }
  return ended;
}

bool TrainingLog::evaluation_due(std::int64_t num_timesteps) {
  if (num_timesteps < next_eval_ || num_timesteps >= total_timesteps_) return false;
  next_eval_ += eval_freq_;
  return true;
}

void TrainingLog::phase_done(std::int64_t num_timesteps) {
  if (seconds() - last_report_ < 0.5) return;
  last_report_ = seconds();
  report(num_timesteps);
}

void TrainingLog::finish(std::int64_t num_timesteps) {
  curves_.steps = num_timesteps;
  curves_.wall_time = seconds();
  report(num_timesteps);
}

void TrainingLog::report(std::int64_t num_timesteps) const {
  if (!progress_) return;
  const double mean = recent_.empty() ? std::nan("")
                                      : std::accumulate(recent_.begin(), recent_.end(), 0.0) / recent_.size();
  progress_({num_timesteps, total_timesteps_, static_cast<std::int64_t>(curves_.episodes.size()), mean, seconds(),
             curves_.updates});
}

ReturnStats return_stats(const std::vector<double>& returns) {
  if (returns.empty()) throw std::invalid_argument("return_stats: no returns");
  const double n = static_cast<double>(returns.size());
  const double mean = std::accumulate(returns.begin(), returns.end(), 0.0) / n;
  double squares = 0;
  for (double r : returns) squares += (r - mean) * (r - mean);
  const double std = returns.size() > 1 ? std::sqrt(squares / (n - 1)) : 0.0;
  const auto [min, max] = std::minmax_element(returns.begin(), returns.end());
  return {mean, std, *min, *max};
}

}  // namespace qshape
