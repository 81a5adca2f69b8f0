// The Z file: the set Z and the source trajectories it was sampled from
// (qshape/transfer/z_sampling.hpp), the trajectories in Minari's episode
// layout (qshape/io/minari_dataset.hpp writes a real Minari dataset from
// them), the Z arrays under /z (layout: docs/hdf5_layout.md, "Z file").
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/transfer/z_sampling.hpp"

namespace qshape {

inline constexpr std::string_view kZFormat = "qshape-z";
// Version 2: actor-critic embeddings read scaled actions; /z/states and
// /z/actions hold each pair's s and a.
inline constexpr std::int64_t kZFormatVersion = 2;

// Writes a Z file atomically (a temporary renamed on success). Throws if the
// rollout does not describe `z` (|Z| and the pair indices), or on I/O errors.
void write_z_file(const std::string& path, const ZSet& z, const ZRollout& rollout);

// A Z file read back whole.
struct ZFile {
  ZSet z;
  ZRollout rollout;
};

// Reads the Z arrays of a Z file; throws std::runtime_error naming the file
// if it is not a qshape-z file of versions 1 to 2 or is malformed (an
// actor-critic Z of version 1 is refused: its embeddings read torques).
ZSet load_z_file(const std::string& path);
// Reads the Z arrays and the trajectories; throws as load_z_file.
ZFile read_z_file(const std::string& path);

// HDF5 helpers beyond hdf5_io.hpp, for the Z and potential files (written
// with untracked times and missing intermediate groups created, as
// hdf5_io.hpp writes). Candidates for hdf5_io.hpp.
// One episode's Minari arrays and attributes id, total_steps into g:
// observations (T + 1, obs_dim), actions (T,) int64 indices if discrete else
// (T, 1) torques, rewards, terminations, truncations (T,).
void write_episode(const h5::Group& g, const ZEpisode& e, std::size_t obs_dim, bool discrete);

namespace h5x {
// Writes a 1-D bool dataset as h5py and numpy store bool (an int8 enum
// {FALSE = 0, TRUE = 1}); values are 0/1.
void write_bool(const h5::Group& group, const std::string& name, std::span<const std::uint8_t> values);
// Reads a 1-D bool dataset written as write_bool (or by h5py); throws
// naming the dataset on another type.
std::vector<std::uint8_t> read_bool(const h5::Group& group, const std::string& name);
// Writes a float32 dataset of any rank from row-major values.
void write_float_array(const h5::Group& group, const std::string& name, std::span<const float> values,
                       const h5::Shape& shape);
}  // namespace h5x

}  // namespace qshape
