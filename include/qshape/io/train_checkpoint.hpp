// A training run stopped between two phases, as an HDF5 file (layout:
// docs/hdf5_layout.md, "Train checkpoint"): the run's state and its replay
// buffer, and the identity of the run it belongs to.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

#include "qshape/agents/replay_buffer.hpp"
#include "qshape/core/state_archive.hpp"

namespace qshape {

inline constexpr std::string_view kTrainCheckpointFormat = "qshape-train-checkpoint";
inline constexpr std::int64_t kTrainCheckpointVersion = 1;

struct TrainCheckpoint {
  std::string identity;  // what the run is (task, algo, method, seed, inputs, settings): a resume must match it
  std::int64_t step = 0;  // environment steps taken
  StateArchive state;
  std::unique_ptr<ReplayBuffer> buffer;
};

// Writes the checkpoint atomically (a crash leaves the previous one); throws
// naming the file and the cause if it cannot.
void write_train_checkpoint(const std::filesystem::path& path, const std::string& identity, std::int64_t step,
                            const StateArchive& state, const ReplayBuffer& buffer);
// Reads one; throws std::runtime_error naming the file for anything that is not a complete checkpoint.
TrainCheckpoint read_train_checkpoint(const std::filesystem::path& path);

}  // namespace qshape
