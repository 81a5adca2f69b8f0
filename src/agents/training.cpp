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

double TrainingLog::seconds() const {
  return elapsed_before_ + std::chrono::duration<double>(Clock::now() - start_).count();
}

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

void TrainingLog::save_state(StateArchive& archive, const std::string& prefix) const {
  std::vector<double> returns, times;
  std::vector<std::int64_t> lengths, ends;
  for (const EpisodeRecord& e : curves_.episodes) {
    returns.push_back(e.episode_return);
    lengths.push_back(e.length);
    ends.push_back(e.end_step);
    times.push_back(e.wall_time);
  }
  archive.put(prefix + "/episode_return", std::span<const double>(returns));
  archive.put(prefix + "/episode_length", std::span<const std::int64_t>(lengths));
  archive.put(prefix + "/episode_end_step", std::span<const std::int64_t>(ends));
  archive.put(prefix + "/episode_wall_time", std::span<const double>(times));
  std::vector<std::int64_t> eval_steps, eval_sizes;
  std::vector<double> eval_returns;
  for (const EvalRecord& e : curves_.evals) {
    eval_steps.push_back(e.step);
    eval_sizes.push_back(static_cast<std::int64_t>(e.returns.size()));
    eval_returns.insert(eval_returns.end(), e.returns.begin(), e.returns.end());
  }
  archive.put(prefix + "/eval_step", std::span<const std::int64_t>(eval_steps));
  archive.put(prefix + "/eval_episodes", std::span<const std::int64_t>(eval_sizes));
  archive.put(prefix + "/eval_returns", std::span<const double>(eval_returns));
  archive.put_int(prefix + "/updates", curves_.updates);
  archive.put_int(prefix + "/next_eval", next_eval_);
  const std::vector<double> recent(recent_.begin(), recent_.end());
  archive.put(prefix + "/recent_returns", std::span<const double>(recent));
  const double elapsed = seconds();
  archive.put(prefix + "/elapsed_seconds", std::span<const double>(&elapsed, 1));
}

void TrainingLog::restore_state(const StateArchive& archive, const std::string& prefix) {
  const auto& returns = archive.doubles(prefix + "/episode_return");
  const std::size_t episodes = returns.size();
  const auto& lengths = archive.ints(prefix + "/episode_length", episodes);
  const auto& ends = archive.ints(prefix + "/episode_end_step", episodes);
  const auto& times = archive.doubles(prefix + "/episode_wall_time", episodes);
  curves_.episodes.clear();
  for (std::size_t i = 0; i < episodes; ++i) curves_.episodes.push_back({returns[i], lengths[i], ends[i], times[i]});
  const auto& eval_steps = archive.ints(prefix + "/eval_step");
  const auto& eval_sizes = archive.ints(prefix + "/eval_episodes", eval_steps.size());
  const auto& eval_returns = archive.doubles(prefix + "/eval_returns");
  curves_.evals.clear();
  std::size_t at = 0;
  for (std::size_t i = 0; i < eval_steps.size(); ++i) {
    const auto k = static_cast<std::size_t>(eval_sizes[i]);
    if (eval_sizes[i] < 0 || at + k > eval_returns.size())
      throw std::runtime_error("the saved state's evaluations hold fewer returns than their sizes say");
    curves_.evals.push_back({eval_steps[i], {eval_returns.begin() + at, eval_returns.begin() + at + k}});
    at += k;
  }
  curves_.updates = archive.get_int(prefix + "/updates");
  next_eval_ = archive.get_int(prefix + "/next_eval");
  const auto& recent = archive.doubles(prefix + "/recent_returns");
  recent_.assign(recent.begin(), recent.end());
  elapsed_before_ = archive.doubles(prefix + "/elapsed_seconds", 1)[0];
  start_ = Clock::now();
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
