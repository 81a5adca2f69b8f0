#include "qshape/envs/pendulum.hpp"

#include <atomic>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "qshape/kernels/env_kernels.hpp"
#include "qshape/kernels/parallel_chunks.hpp"

namespace qshape {

namespace {

void require_positive(const char* name, double value) {
  if (!(std::isfinite(value) && value > 0)) {
    std::ostringstream s;
    s << "pendulum: " << name << " must be finite and positive, got " << value;
    throw std::invalid_argument(s.str());
  }
}

// Fewest envs per chunk, so that a chunk's work outweighs the fork and join
// of the step's two parallel regions (about 1 us each with two threads): one
// env-step takes about 1.1 ns in the fast float kernel (4096 envs: 4.5 us;
// measured, 4096 envs run faster on one thread than split in two) and 120 ns
// in the double reference (64 envs: 8 us), on one core.
template <class Real>
constexpr std::size_t kMinChunk = std::is_same_v<Real, float> ? 4096 : 64;

}  // namespace

void PendulumParams::validate() const {
  require_positive("m", m);
  require_positive("l", l);
  require_positive("dt", dt);
  require_positive("max_speed", max_speed);
  require_positive("max_torque", max_torque);
  if (!std::isfinite(g)) throw std::invalid_argument("pendulum: g must be finite, got " + std::to_string(g));
  if (time_limit <= 0)
    throw std::invalid_argument("pendulum: time_limit must be positive, got " + std::to_string(time_limit));
}

template <class Real>
PendulumBatch<Real>::PendulumBatch(std::size_t num_envs, std::uint64_t seed, const PendulumParams& params)
    : PendulumBatch(num_envs, seed, params, PendulumSpec::action_space(params)) {}

template <class Real>
PendulumBatch<Real>::PendulumBatch(std::size_t num_envs, std::uint64_t seed, const PendulumParams& params,
                                   ActionSpace space)
    : th(num_envs), thdot(num_envs), out(num_envs, kObsDim, PendulumSpec::kStateDim), n_(num_envs), seed_(seed), params_(params),
      space_(std::move(space)) {
  if (num_envs == 0) throw std::invalid_argument("pendulum: batch size must be positive, got 0");
  params_.validate();
  if (space_.is_discrete())
    throw std::invalid_argument("pendulum: needs a continuous action space, got " + space_.describe());
  if (space_.intervals().size() > 1) projected_.resize(num_envs);
  reset();
}

template <class Real>
void PendulumBatch<Real>::reset() {
  auto v = view();
  for (std::size_t i = 0; i < n_; ++i) kernels::pendulum_reset_env(v, i);
}

template <class Real>
void PendulumBatch<Real>::set_state(std::size_t i, double th_value, double thdot_value) {
  if (i >= n_) throw std::out_of_range("pendulum: env " + std::to_string(i) + " is not in a batch of " + std::to_string(n_));
  th[i] = static_cast<Real>(th_value);
  thdot[i] = static_cast<Real>(thdot_value);
  out.episode_step[i] = 0;
  out.episode_return[i] = 0;
  kernels::pendulum_write_obs(view(), i);
}

template <class Real>
void PendulumBatch<Real>::step(const Real* actions) {
  // A NaN or infinite action would silently poison the state: refuse it. The
  // check runs over the same chunks and threads as the step below, so each
  // thread steps actions already in its cache; within a chunk it is one
  // vectorised pass (an integer OR reduction).
  std::atomic<bool> non_finite{false};
  detail::parallel_chunks(n_, kMinChunk<Real>, [&](std::size_t begin, std::size_t end) {
    const Real* a = actions;  // a local: read through the closure, GCC would gather it
    unsigned bad = 0;
#pragma omp simd reduction(| : bad)
    for (std::size_t i = begin; i < end; ++i) bad |= !(std::abs(a[i]) <= std::numeric_limits<Real>::max());
    if (bad) non_finite.store(true, std::memory_order_relaxed);
  });
  if (non_finite.load(std::memory_order_relaxed)) {
    for (std::size_t i = 0; i < n_; ++i)
      if (!std::isfinite(actions[i])) {
        std::ostringstream s;
        s << "pendulum: action of env " << i << " is " << actions[i] << "; actions must be finite torques";
        throw std::invalid_argument(s.str());
      }
  }
  const Real* torque = actions;
  double low = std::max(space_.low(), -params_.max_torque);
  double high = std::min(space_.high(), params_.max_torque);
  if (!projected_.empty()) {  // several intervals: project onto the nearest one first
    for (std::size_t i = 0; i < n_; ++i) projected_[i] = static_cast<Real>(space_.project(actions[i]));
    torque = projected_.data();
  }
  const auto v = view();
  detail::parallel_chunks(n_, kMinChunk<Real>, [&](std::size_t begin, std::size_t end) {
    if constexpr (std::is_same_v<Real, float>)
      kernels::pendulum_step_fast(v, torque, params_, low, high, begin, end);
    else
      kernels::pendulum_step_reference(v, torque, params_, low, high, begin, end);
  });
}

template class PendulumBatch<float>;
template class PendulumBatch<double>;

template <class Real>
PendulumTableBatch<Real>::PendulumTableBatch(std::size_t num_envs, std::uint64_t seed, ActionSpace table,
                                             const PendulumParams& params)
    : PendulumBatch<Real>(num_envs, seed, params), table_(std::move(table)), torques_(num_envs) {
  if (!table_.is_discrete())
    throw std::invalid_argument("pendulum: a torque table batch needs a torque table, got " + table_.describe());
}

template <class Real>
void PendulumTableBatch<Real>::step(const std::int32_t* actions) {
  const auto& torques = table_.torques();
  const auto num_actions = static_cast<std::int32_t>(torques.size());
  for (std::size_t i = 0; i < torques_.size(); ++i) {
    if (actions[i] < 0 || actions[i] >= num_actions)
      throw std::out_of_range("pendulum: action " + std::to_string(actions[i]) + " of env " + std::to_string(i) +
                              " is not in the action space " + table_.describe() + " (valid indices 0.." +
                              std::to_string(num_actions - 1) + ")");
    torques_[i] = static_cast<Real>(torques[static_cast<std::size_t>(actions[i])]);
  }
  PendulumBatch<Real>::step(torques_.data());
}

template class PendulumTableBatch<float>;
template class PendulumTableBatch<double>;

}  // namespace qshape
