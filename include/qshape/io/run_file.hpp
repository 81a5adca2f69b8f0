// Run files: one HDF5 file per training run, with the final model, the
// learning and evaluation curves, the full config and, on request, the
// replay buffer. Layout: docs/hdf5_layout.md, "Run file".
#pragma once

#include <cstdint>
#include <string>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/nn/adam.hpp"
#include "qshape/nn/mlp.hpp"
#include "qshape/agents/replay_buffer.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/agents/training.hpp"
#include "qshape/transfer/method.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/core/run_info.hpp"

namespace qshape {

inline constexpr std::string_view kRunFormat = "qshape-run";
// Version 2: actor-critic networks read and store actions in the scaled
// space [-1, 1] of their Box (version 1: torques in N m); continuous tasks
// record their action map.
inline constexpr std::int64_t kRunFormatVersion = 2;


// Writes an MLP as a self-describing group: attribute layer_sizes, the
// activations, the embedding layer, and per Linear layer k the datasets
// layer_<k>/weight (out, in) and layer_<k>/bias (out,), so that h5py can
// recompute y = W x + b without qshape.
void save_mlp(const h5::Group& group, const Mlp<float>& net);
// Reads an MLP written by save_mlp; throws naming the group on a malformed one.
Mlp<float> load_mlp(const h5::Group& group);

// Writes the Adam state of `net` as attribute step and the groups exp_avg
// and exp_avg_sq, each laid out like save_mlp's layers (layer_<k>/weight,
// layer_<k>/bias: torch's per-parameter exp_avg and exp_avg_sq).
void save_adam_state(const h5::Group& group, const Mlp<float>& net, const AdamState<float>& state);
// Reads what save_adam_state wrote for a network of net's shape; throws
// naming the group if it is malformed, non-finite or has a negative step or v.
AdamState<float> load_adam_state(const h5::Group& group, const Mlp<float>& net);

// Writes one run's curves under `run`: curves/train/{episode_return,
// episode_length, end_step, wall_time} and curves/eval/{step, mean_return,
// returns} (docs/hdf5_layout.md, "Learning curve" and "Evaluations") and the
// attributes total_steps, updates and wall_time of `run`: the root of a run
// file, or one run's group in a results file.
void write_run_curves(const h5::Group& run, const TrainCurves& curves);
// Reads what write_run_curves wrote; throws naming the group if malformed.
TrainCurves read_run_curves(const h5::Group& run);

// The attributes base_method, potential, terminal_potential and
// direct_optimizer ("fresh" or "carry") of a method label ("" where one does
// not apply).
void write_method_attributes(const h5::Group& group, const std::string& method_label);

// Writes a run file atomically (a temporary name renamed on success).
// `networks` lists (name, net) pairs stored under /model/<name>, and
// `optimizers` (none, or one per network) their Adam states under
// /optimizer/<name> (save_adam_state). The task's
// definition goes to /task (name, env, kind, torques or intervals), so that
// the file is self-describing for user-defined tasks; task.name must equal
// info.task (std::invalid_argument otherwise).
void write_run_file(const std::string& path, const RunInfo& info, const Task& task, const TrainCurves& curves,
                    const std::vector<std::pair<std::string, const Mlp<float>*>>& networks,
                    const ReplayBuffer* replay, const std::vector<AdamState<float>>& optimizers = {});
// The same for a built-in task: the definition is task_by_name(info.task),
// which throws for any other name (use the overload above for user tasks).
void write_run_file(const std::string& path, const RunInfo& info, const TrainCurves& curves,
                    const std::vector<std::pair<std::string, const Mlp<float>*>>& networks,
                    const ReplayBuffer* replay, const std::vector<AdamState<float>>& optimizers = {});

// The identity, task and one network of a run file; throws naming the file if
// it is not a qshape run file of a supported version.
struct LoadedModel {
  RunInfo info;
  Task task;  // as read_run_task
  Mlp<float> net;
};
LoadedModel load_run_model(const std::string& path, const std::string& network);
// The identity of a run file alone; throws as load_run_model does.
RunInfo read_run_info(const std::string& path);
// The task a run trained on: the stored /task definition, validated as a
// user task is (make_task); for files without /task (written before it was
// stored) the built-in task named by the root attribute `task`. Throws
// naming the file if neither works, or if /task's name differs from `task`.
Task read_run_task(const std::string& path);

// A trained source agent from a run file, with its optimiser states if the
// file has /optimizer; throws naming the file if it is not one, if its algo
// is unknown or a network (or, under /optimizer, a state) is missing, or if it is an
// actor-critic run of format version 1 (whose critics read torques, not
// scaled actions).
SourceModel load_source_model(const std::string& run_path);

}  // namespace qshape
