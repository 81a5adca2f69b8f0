// Run files: one HDF5 file per training run, with the final model, the
// learning and evaluation curves, the full config and, on request, the
// replay buffer. Layout: docs/hdf5_layout.md, "Run file".
#pragma once

#include <cstdint>
#include <string>

#include "qshape/hdf5_io.hpp"
#include "qshape/mlp.hpp"
#include "qshape/replay_buffer.hpp"
#include "qshape/training.hpp"

namespace qshape {

inline constexpr std::string_view kRunFormat = "qshape-run";
inline constexpr std::int64_t kRunFormatVersion = 1;

// Identity of a run, stored as root attributes.
struct RunInfo {
  std::string task;
  std::string algo;
  std::string method = "scratch";
  std::uint64_t seed = 0;
  std::string config_toml;  // every setting, as TOML
};

// Writes an MLP as a self-describing group: attribute layer_sizes, the
// activations, the embedding layer, and per Linear layer k the datasets
// layer_<k>/weight (out, in) and layer_<k>/bias (out,), so that h5py can
// recompute y = W x + b without qshape.
void save_mlp(const h5::Group& group, const Mlp<float>& net);
// Reads an MLP written by save_mlp; throws naming the group on a malformed one.
Mlp<float> load_mlp(const h5::Group& group);

// Writes a run file atomically (a temporary name renamed on success).
// `networks` lists (name, net) pairs stored under /model/<name>.
void write_run_file(const std::string& path, const RunInfo& info, const TrainCurves& curves,
                    const std::vector<std::pair<std::string, const Mlp<float>*>>& networks,
                    const ReplayBuffer* replay);

// The identity and one network of a run file; throws naming the file if it
// is not a qshape run file of a supported version.
struct LoadedModel {
  RunInfo info;
  Mlp<float> net;
};
LoadedModel load_run_model(const std::string& path, const std::string& network);

}  // namespace qshape
