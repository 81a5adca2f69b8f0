// Bookkeeping shared by every step kernel: episode counters and the sparse
// pass over the environments that finished.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>

#include "qshape/core/env_columns.hpp"

namespace qshape::kernels {

// Calls finish(i) for every env i in [begin, end) whose episode ended this
// step. Scans the flags eight at a time: finished episodes are rare (one in
// 200 steps or fewer), so the cost is a word load per eight lanes.
template <class Real, class Finish>
void for_each_finished(const EnvColumns<Real>& out, std::size_t begin, std::size_t end, Finish finish) {
  const std::uint8_t* terminated = out.terminated.data();
  const std::uint8_t* truncated = out.truncated.data();
  std::size_t i = begin;
  for (; i + 8 <= end; i += 8) {
    std::uint64_t a, b;
    std::memcpy(&a, terminated + i, 8);
    std::memcpy(&b, truncated + i, 8);
    if ((a | b) == 0) continue;
    for (std::size_t j = i; j < i + 8; ++j)
      if (terminated[j] | truncated[j]) finish(j);
  }
  for (; i < end; ++i)
    if (terminated[i] | truncated[i]) finish(i);
}

// Copies env i's observation, state (columns `state[0..state_dim)`), return
// and length into the final_* columns, and zeroes the episode counters.
template <class Real, std::size_t state_dim>
void keep_final(EnvColumns<Real>& out, std::size_t obs_dim, Real* const (&state)[state_dim], std::size_t n,
                std::size_t i) {
  for (std::size_t k = 0; k < obs_dim; ++k) out.final_obs[k * n + i] = out.obs[k * n + i];
  for (std::size_t k = 0; k < state_dim; ++k) out.final_state[k * n + i] = state[k][i];
  out.final_return[i] = out.episode_return[i];
  out.final_length[i] = out.episode_step[i];
  out.episode_return[i] = 0;
  out.episode_step[i] = 0;
}

}  // namespace qshape::kernels
