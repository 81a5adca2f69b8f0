#include "qshape/experiment/progress.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <variant>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/envs/pendulum.hpp"

namespace qshape {

double planned_updates(std::int64_t total_timesteps, std::int64_t learning_starts, std::int64_t train_freq,
                       std::int64_t gradient_steps, std::int64_t n_envs, double episode_steps) {
  const double total = static_cast<double>(total_timesteps);
  const double phase = std::max(1.0, static_cast<double>(train_freq) * episode_steps * static_cast<double>(n_envs));
  const double phases = std::ceil(total / phase);
  // Phase k (from 1) ends at k * phase steps and trains if that is past learning_starts.
  const double idle = std::min(phases, std::floor(static_cast<double>(learning_starts) / phase));
  const double training = phases - idle;
  if (training <= 0) return 0;
  return gradient_steps >= 0 ? training * static_cast<double>(gradient_steps)
                             : std::max(0.0, total - idle * phase);  // one per step collected while training
}

RunWork planned_work(const AlgoConfig& config, double episode_steps) {
  if (const auto* c = std::get_if<DqnConfig>(&config))
    return {static_cast<double>(c->total_timesteps),
            planned_updates(c->total_timesteps, c->learning_starts, c->train_freq, c->gradient_steps, c->n_envs)};
  const auto& c = std::get<ActorCriticConfig>(config);
  const double unit = c.train_freq_unit == "episode" ? episode_steps : 1;
  return {static_cast<double>(c.total_timesteps),
          planned_updates(c.total_timesteps, c.learning_starts, c.train_freq, c.gradient_steps, c.n_envs, unit)};
}

RunWork planned_work(const GridConfig& grid, const RunSpec& run) {
  const CellSpec& cell = grid.cells[run.cell];
  // Actor-critic runs are on Pendulum, whose episodes all last its time limit.
  return planned_work(run.role == RunRole::Source ? cell.source_config : cell.target_config,
                      PendulumParams{}.time_limit);
}

void WorkRate::add(const RunWork& w, double seconds) {
  if (!(seconds >= 0) || w.steps < 0 || w.updates < 0) return;
  ss_ += w.steps * w.steps;
  su_ += w.steps * w.updates;
  uu_ += w.updates * w.updates;
  st_ += w.steps * seconds;
  ut_ += w.updates * seconds;
  total_steps_ += w.steps;
  total_updates_ += w.updates;
  total_seconds_ += seconds;
  ++pieces_;
  solved_ = false;
}

void WorkRate::solve() const {
  if (solved_) return;
  solved_ = true;
  a_ = b_ = 0;
  if (!known()) return;
  // Normal equations of t = a s + b u; well posed only if the pieces mix
  // steps and updates in different proportions (the determinant is then a
  // fair share of ss * uu) and the fit is physical (a, b >= 0).
  const double det = ss_ * uu_ - su_ * su_;
  if (det > 1e-6 * ss_ * uu_) {
    const double a = (st_ * uu_ - ut_ * su_) / det, b = (ut_ * ss_ - st_ * su_) / det;
    if (a >= 0 && b >= 0) {
      a_ = a;
      b_ = b;
      return;
    }
  }
  a_ = b_ = total_seconds_ / (total_steps_ + total_updates_);
}

double WorkRate::per_step() const { return solve(), a_; }
double WorkRate::per_update() const { return solve(), b_; }
double WorkRate::seconds(const RunWork& w) const { return per_step() * w.steps + per_update() * w.updates; }

double grid_seconds_left(const std::vector<double>& run_seconds, double running_seconds, int jobs) {
  if (run_seconds.empty()) return 0;
  double seconds = 0;
  for (const double t : run_seconds) {
    if (t < 0) return -1;
    seconds += t;
  }
  const auto workers = std::min<std::size_t>(static_cast<std::size_t>(std::max(jobs, 1)), run_seconds.size());
  return std::max(0.0, seconds - running_seconds) / static_cast<double>(workers);
}

GridEta::GridEta(const GridConfig& grid, const RunShare& share, int jobs)
    : grid_(grid), jobs_(jobs), planned_(grid.runs.size()), left_(grid.runs.size(), 0),
      cell_rates_(grid.cells.size()) {
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    if (!share.owns(grid.runs[i])) continue;
    planned_[i] = planned_work(grid, grid.runs[i]);
    left_[i] = 1;
    total_ += planned_[i].steps + planned_[i].updates;
  }
}

void GridEta::finished(const ExperimentProgress& p) {
  if (p.last == nullptr || p.last_outcome == nullptr) return;
  const auto i = static_cast<std::size_t>(p.last - grid_.runs.data());
  if (i >= left_.size() || !left_[i]) return;
  left_[i] = 0;
  done_ += planned_[i].steps + planned_[i].updates;
  const RunOutcome& o = *p.last_outcome;
  if (o.status != RunOutcome::Status::Complete) return;
  const RunWork work{static_cast<double>(o.curves.steps), static_cast<double>(o.curves.updates)};
  cell_rates_[p.last->cell].add(work, o.wall_time);
  grid_rate_.add(work, o.wall_time);
  if (!o.resumed) steps_here_ += static_cast<double>(o.curves.steps);
}

double GridEta::seconds_left(double running_seconds) const {
  std::vector<double> left;
  for (std::size_t i = 0; i < left_.size(); ++i) {
    if (!left_[i]) continue;
    const WorkRate& cell = cell_rates_[grid_.runs[i].cell];
    const WorkRate& rate = cell.known() ? cell : grid_rate_;
    left.push_back(rate.known() ? rate.seconds(planned_[i]) : -1);
  }
  return grid_seconds_left(left, running_seconds, jobs_);
}

double GridEta::fraction_done() const { return total_ > 0 ? std::clamp(done_ / total_, 0.0, 1.0) : 1.0; }

std::string format_duration(double seconds) {
  if (!(seconds >= 0)) return "?";
  const auto s = static_cast<long long>(std::llround(seconds));
  char text[48];
  if (seconds < 9.95)
    std::snprintf(text, sizeof text, "%.1f s", seconds);
  else if (s < 60)
    std::snprintf(text, sizeof text, "%lld s", s);
  else if (s < 3600)
    std::snprintf(text, sizeof text, "%lld min %02lld s", s / 60, s % 60);
  else
    std::snprintf(text, sizeof text, "%lld h %02lld min", s / 3600, (s % 3600) / 60);
  return text;
}

std::string format_count(double x) {
  const char* suffix[] = {"", "k", "M", "G", "T"};
  std::size_t k = 0;
  while (std::abs(x) >= 999.5 && k + 1 < std::size(suffix)) x /= 1000, ++k;
  char text[32];
  std::snprintf(text, sizeof text, std::abs(x) >= 99.95 || k == 0 ? "%.0f%s" : "%.3g%s", x, suffix[k]);
  return text;
}

std::string progress_bar(double fraction, std::size_t width) {
  fraction = std::isfinite(fraction) ? std::clamp(fraction, 0.0, 1.0) : 0.0;
  const auto full = static_cast<std::size_t>(std::floor(fraction * static_cast<double>(width)));
  std::string bar(width + 2, ' ');  // filled in place: GCC 12 warns falsely (-Wstringop-overflow) on "[" + ...
  bar.front() = '[';
  bar.back() = ']';
  std::fill_n(bar.begin() + 1, full, '=');
  if (full < width) bar[full + 1] = '>';
  return bar;
}

}  // namespace qshape
