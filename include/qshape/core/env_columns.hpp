// The columns every environment batch publishes to its learner, with same-step auto-reset: a step that ends env i's
// episode also resets it, obs then holding the new episode's first observation and final_* the one that ended
// (docs/design.md, "Environment batches").
#pragma once

#include <cstddef>
#include <cstdint>

#include "qshape/core/aligned.hpp"
#include "qshape/core/rng.hpp"

namespace qshape {

template <class Real>
struct EnvColumns {
  EnvColumns(std::size_t num_envs, std::size_t obs_dim, std::size_t state_dim)
      : obs(num_envs * obs_dim), final_obs(num_envs * obs_dim), final_state(num_envs * state_dim), reward(num_envs), terminated(num_envs),
        truncated(num_envs), episode_step(num_envs), episode_return(num_envs), final_return(num_envs),
        final_length(num_envs), rng_counter(num_envs) {}

  Column<Real> obs;                   // [obs_dim][n] feature-major: obs[k * n + i]
  Column<Real> final_obs;             // [obs_dim][n], valid where terminated | truncated
  Column<Real> final_state;           // [state_dim][n], valid where terminated | truncated
  Column<Real> reward;                // [n] reward of the last step
  Column<std::uint8_t> terminated;    // [n] 0/1
  Column<std::uint8_t> truncated;     // [n] 0/1 (time limit)
  Column<std::int32_t> episode_step;  // [n] steps taken in the current episode
  Column<Real> episode_return;        // [n] raw return of the current episode so far
  Column<Real> final_return;          // [n] return of the episode that ended, valid where done
  Column<std::int32_t> final_length;  // [n] length of the episode that ended, valid where done
  Column<std::uint64_t> rng_counter;  // [n] draws taken from env i's reset stream
};


}  // namespace qshape
