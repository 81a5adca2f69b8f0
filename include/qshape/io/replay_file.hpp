// A replay buffer as an HDF5 group (layout: docs/hdf5_layout.md, "Replay buffer").
#pragma once

#include <cstdint>
#include <string_view>

#include "qshape/agents/replay_buffer.hpp"
#include "qshape/io/hdf5_io.hpp"

namespace qshape {

// Name and version of the layout write_replay_buffer writes.
inline constexpr std::string_view kReplayFormat = "qshape-replay";
inline constexpr std::int64_t kReplayFormatVersion = 1;

// Writes the filled slots of `buffer`, its position and shape into `group`.
void write_replay_buffer(const h5::Group& group, const ReplayBuffer& buffer);
// Reads a buffer written by write_replay_buffer; throws on another format,
// version or an inconsistent layout.
ReplayBuffer read_replay_buffer(const h5::Group& group);

}  // namespace qshape
