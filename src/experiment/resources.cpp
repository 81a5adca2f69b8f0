#include "qshape/experiment/resources.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "qshape/agents/replay_buffer.hpp"
#include "qshape/transfer/method.hpp"

namespace qshape {

namespace {

// Estimates are summed in double and saturate at 2^64 - 1 bytes.
std::uint64_t saturated(double bytes) {
  constexpr auto kMax = std::numeric_limits<std::uint64_t>::max();
  return bytes >= static_cast<double>(kMax) ? kMax : static_cast<std::uint64_t>(bytes);
}

// Parameters of an MLP of layer sizes {input, hidden..., output}.
double parameters(std::int64_t input, const std::vector<std::int64_t>& hidden, std::int64_t output) {
  double count = 0, in = static_cast<double>(input);
  for (const auto width : hidden) {
    count += (in + 1) * static_cast<double>(width);
    in = static_cast<double>(width);
  }
  return count + (in + 1) * static_cast<double>(output);
}

double sum(const std::vector<std::int64_t>& widths) {
  double s = 0;
  for (const auto w : widths) s += static_cast<double>(w);
  return s;
}

std::int64_t widest(const std::vector<std::int64_t>& widths) {
  return widths.empty() ? 0 : *std::max_element(widths.begin(), widths.end());
}

}  // namespace

std::uint64_t estimate_training_bytes(const AlgoConfig& config, const Task& task, bool shaping, std::uint64_t z_bytes) {
  const auto obs = static_cast<std::int64_t>(task.obs_dim());
  ReplaySpec spec{.obs_dim = task.obs_dim(), .potentials = shaping};
  double params = 0, activations = 0;  // activations: floats per minibatch sample
  std::int64_t batch = 0, envs = 0;
  if (const auto* dqn = std::get_if<DqnConfig>(&config)) {
    spec.capacity = static_cast<std::size_t>(dqn->buffer_size);
    params = parameters(obs, dqn->net_arch, static_cast<std::int64_t>(task.action_space.num_actions()));
    activations = sum(dqn->net_arch);
    batch = dqn->batch_size;
    envs = dqn->n_envs;
  } else {
    const auto& ac = std::get<ActorCriticConfig>(config);
    spec.capacity = static_cast<std::size_t>(ac.buffer_size);
    spec.action_kind = ActionKind::continuous;
    params = parameters(obs, ac.net_arch_actor, 1) +
             static_cast<double>(ac.num_critics()) * parameters(obs + 1, ac.net_arch_critic, 1);
    activations = sum(ac.net_arch_actor) + static_cast<double>(ac.num_critics()) * sum(ac.net_arch_critic);
    batch = ac.batch_size;
    envs = ac.n_envs;
  }
  // Networks: weights, targets, gradients and two Adam moments; a minibatch
  // holds each layer's activations and their gradients for the networks and targets.
  const double networks = 5 * 4 * params;
  const double minibatch = 4 * 4 * activations * static_cast<double>(batch);
  const double environments = static_cast<double>(envs) * (256 + 16 * static_cast<double>(obs));
  return saturated(static_cast<double>(ReplayBuffer::bytes_needed(spec)) + networks + minibatch + environments +
                   static_cast<double>(z_bytes));
}

std::uint64_t estimate_z_bytes(std::int64_t episodes, std::int64_t embedding_dim, std::size_t obs_dim) {
  // Per pair: its embedding and value, its state and action, the trajectory
  // step it came from (observation, action, reward, flags) and its indices.
  const double pairs = static_cast<double>(episodes) * 500;
  return saturated(pairs * (4 * static_cast<double>(embedding_dim) + 8 * static_cast<double>(obs_dim) + 40));
}

std::uint64_t estimate_batch_bytes(std::int64_t episodes, const std::vector<std::int64_t>& layer_sizes,
                                   std::size_t obs_dim) {
  // Per environment: its columns, and two floats per layer output (activations, scratch).
  return saturated(static_cast<double>(episodes) * (256 + 16 * static_cast<double>(obs_dim) + 8 * sum(layer_sizes)));
}

std::uint64_t input_file_bytes(const std::filesystem::path& path) {
  std::error_code error;
  const auto bytes = std::filesystem::file_size(path, error);
  return error ? 0 : bytes;
}

std::uint64_t estimate_run_bytes(const GridConfig& grid, const RunSpec& run) {
  const CellSpec& cell = grid.cells[run.cell];
  const AlgoConfig& config = run.role == RunRole::Source ? cell.source_config : cell.target_config;
  const Task task = find_task(run.task, grid.user_tasks);
  const bool shaping = run.role == RunRole::Target && parse_method(run.method).uses_shaping();
  const std::vector<std::int64_t>& arch = std::holds_alternative<DqnConfig>(config)
                                              ? std::get<DqnConfig>(config).net_arch
                                              : std::get<ActorCriticConfig>(config).net_arch_critic;
  // Z of a source (and the copy a shaping target holds); a source samples it as one batch.
  std::uint64_t z_bytes = 0;
  if (run.role == RunRole::Source || shaping) z_bytes = 2 * estimate_z_bytes(grid.z.episodes, widest(arch), task.obs_dim());
  if (run.role == RunRole::Source) z_bytes += estimate_batch_bytes(grid.z.episodes, arch, task.obs_dim());
  return estimate_training_bytes(config, task, shaping, z_bytes);
}

void check_grid_memory(const GridConfig& grid, int jobs, const std::optional<MemoryRoom>& room) {
  std::vector<std::pair<std::uint64_t, std::size_t>> sizes;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) sizes.push_back({estimate_run_bytes(grid, grid.runs[i]), i});
  std::sort(sizes.rbegin(), sizes.rend());
  const std::size_t concurrent = std::min<std::size_t>(sizes.size(), static_cast<std::size_t>(std::max(jobs, 1)));
  std::uint64_t peak = 0;
  for (std::size_t k = 0; k < concurrent; ++k) peak += sizes[k].first;
  if (sizes.empty()) return;
  check_memory(peak,
               "grid '" + grid.name + "': its " + std::to_string(concurrent) + " largest runs at once (--jobs " +
                   std::to_string(jobs) + ", the largest " + grid.runs[sizes[0].second].id + " of " +
                   gigabytes(sizes[0].first) + ": replay buffers, networks and Z)",
               "lower --jobs or buffer_size", room);
}

}  // namespace qshape
