// Peak memory of each command that allocates much, estimated before any work
// and checked against what the machine and the process's limits leave
// (qshape/core/memory.hpp): a grid's concurrent runs, one training run, an
// evaluation batch, a Z rollout, a potential grid.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

#include "qshape/core/memory.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/experiment/experiment_config.hpp"

namespace qshape {

// Peak bytes of one training run of `config` on `task`: its replay buffer
// (with potentials for shaping), its networks with their targets, gradients
// and Adam moments, its environment batch and minibatch, plus `z_bytes` for
// the Z a shaping learner holds.
std::uint64_t estimate_training_bytes(const AlgoConfig& config, const Task& task, bool shaping, std::uint64_t z_bytes);
// Bytes of a Z sampled over `episodes` source episodes (500 steps at most
// each) with embeddings of `embedding_dim` floats, with its trajectories.
std::uint64_t estimate_z_bytes(std::int64_t episodes, std::int64_t embedding_dim, std::size_t obs_dim);
// Peak bytes of `episodes` environments run as one batch through a network
// of `layer_sizes` (evaluation, or sampling Z): every layer's activations.
std::uint64_t estimate_batch_bytes(std::int64_t episodes, const std::vector<std::int64_t>& layer_sizes,
                                   std::size_t obs_dim);

// The size of an input file read whole (0 if it cannot be known; its reader then says why).
std::uint64_t input_file_bytes(const std::filesystem::path& path);

// Peak bytes one run of `grid` holds: its training and, for a source or a
// shaping target, Z (an upper bound: 500 steps per episode).
std::uint64_t estimate_run_bytes(const GridConfig& grid, const RunSpec& run);
// Throws std::runtime_error if the `jobs` largest runs at once would need
// more than `room` (default: what is left now), naming both.
void check_grid_memory(const GridConfig& grid, int jobs, const std::optional<MemoryRoom>& room = memory_room());

}  // namespace qshape
