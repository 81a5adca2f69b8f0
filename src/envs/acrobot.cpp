#include "qshape/envs/acrobot.hpp"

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
    s << "acrobot: " << name << " must be finite and positive, got " << value;
    throw std::invalid_argument(s.str());
  }
}

// Fewest envs per chunk, so that a chunk's work outweighs the fork and join
// of the step's two parallel regions (about 1 us each with two threads): one
// env-step takes about 6 ns in the fast float kernel (512 envs: 3 us) and
// 700 ns in the double reference (64 envs: 45 us), on one core.
template <class Real>
constexpr std::size_t kMinChunk = std::is_same_v<Real, float> ? 512 : 64;

}  // namespace

void AcrobotParams::validate() const {
  require_positive("dt", dt);
  require_positive("link_length_1", link_length_1);
  require_positive("link_mass_1", link_mass_1);
  require_positive("link_mass_2", link_mass_2);
  require_positive("link_com_1", link_com_1);
  require_positive("link_com_2", link_com_2);
  require_positive("link_moi", link_moi);
  require_positive("max_vel_1", max_vel_1);
  require_positive("max_vel_2", max_vel_2);
  if (!std::isfinite(g)) throw std::invalid_argument("acrobot: g must be finite, got " + std::to_string(g));
  if (time_limit <= 0)
    throw std::invalid_argument("acrobot: time_limit must be positive, got " + std::to_string(time_limit));
}

template <class Real>
AcrobotBatch<Real>::AcrobotBatch(std::size_t num_envs, std::uint64_t seed, const AcrobotParams& params)
    : AcrobotBatch(num_envs, seed, params, AcrobotSpec::action_space()) {}

template <class Real>
AcrobotBatch<Real>::AcrobotBatch(std::size_t num_envs, std::uint64_t seed, const AcrobotParams& params,
                                 ActionSpace space)
    : theta1(num_envs), theta2(num_envs), dtheta1(num_envs), dtheta2(num_envs), out(num_envs, kObsDim, AcrobotSpec::kStateDim),
      n_(num_envs), seed_(seed), params_(params), space_(std::move(space)), torque_(num_envs) {
  if (num_envs == 0) throw std::invalid_argument("acrobot: batch size must be positive, got 0");
  params_.validate();
  if (!space_.is_discrete())
    throw std::invalid_argument("acrobot: needs a discrete action space (a torque table), got " + space_.describe());
  for (double t : space_.torques()) torque_table_.push_back(static_cast<Real>(t));
  reset();
}

template <class Real>
void AcrobotBatch<Real>::reset() {
  auto v = view();
  for (std::size_t i = 0; i < n_; ++i) kernels::acrobot_reset_env(v, i);
}

template <class Real>
void AcrobotBatch<Real>::set_state(std::size_t i, double t1, double t2, double dt1, double dt2) {
  if (i >= n_) throw std::out_of_range("acrobot: env " + std::to_string(i) + " is not in a batch of " + std::to_string(n_));
  theta1[i] = static_cast<Real>(t1);
  theta2[i] = static_cast<Real>(t2);
  dtheta1[i] = static_cast<Real>(dt1);
  dtheta2[i] = static_cast<Real>(dt2);
  out.episode_step[i] = 0;
  out.episode_return[i] = 0;
  kernels::acrobot_write_obs(view(), i);
}

template <class Real>
void AcrobotBatch<Real>::step(const std::int32_t* actions) {
  const auto num_actions = static_cast<std::uint32_t>(torque_table_.size());
  const Real* table = torque_table_.data();
  // An unsigned compare catches negative indices too; look-ups are clamped so
  // that a bad index never reads outside the table before we report it.
  // The look-up runs over the same chunks and threads as the step below, so
  // each thread steps torques already in its cache; within a chunk it is one
  // vectorised pass with an integer OR reduction for the check.
  std::atomic<bool> invalid{false};
  Real* torque_out = torque_.data();
  detail::parallel_chunks(n_, kMinChunk<Real>, [&](std::size_t begin, std::size_t end) {
    // Locals: read through the closure, GCC would gather them in every lane.
    const std::int32_t* index = actions;
    const Real* lookup = table;
    Real* out = torque_out;
    const std::uint32_t count = num_actions;
    unsigned bad_chunk = 0;
#pragma omp simd reduction(| : bad_chunk)
    for (std::size_t i = begin; i < end; ++i) {
      const auto a = static_cast<std::uint32_t>(index[i]);
      const bool bad = a >= count;
      bad_chunk |= bad;
      out[i] = lookup[bad ? 0 : a];
    }
    if (bad_chunk) invalid.store(true, std::memory_order_relaxed);
  });
  if (invalid.load(std::memory_order_relaxed)) {
    for (std::size_t i = 0; i < n_; ++i)
      if (static_cast<std::uint32_t>(actions[i]) >= num_actions)
        throw std::out_of_range("acrobot: action " + std::to_string(actions[i]) + " of env " + std::to_string(i) +
                                " is not in the action space " + space_.describe() + " (valid indices 0.." +
                                std::to_string(num_actions - 1) + ")");
  }
  const auto v = view();
  const Real* torque = torque_.data();
  detail::parallel_chunks(n_, kMinChunk<Real>, [&](std::size_t begin, std::size_t end) {
    if constexpr (std::is_same_v<Real, float>)
      kernels::acrobot_step_fast(v, torque, params_, begin, end);
    else
      kernels::acrobot_step_reference(v, torque, params_, begin, end);
  });
}

template class AcrobotBatch<float>;
template class AcrobotBatch<double>;

}  // namespace qshape
