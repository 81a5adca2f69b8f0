// Experiment grids as data: a TOML file that names the task pairs,
// algorithms, presets, budgets, transfer methods, seeds, evaluation schedule
// and Z settings of a study, parsed into plain structs and expanded into the
// list of runs. Format, with every key (docs/experiment_config.md):
//
//   [grid]
//   name = "quick"             # optional; default: the file's stem
//   seeds = 10                 # seeds 0..9, or an explicit list: seeds = [0, 1, 2]
//   [evaluation]               # optional; each key overrides the presets'
//   eval_freq = 5000           # env steps between greedy evaluations (0: only at the end)
//   eval_episodes = 10         # greedy episodes per evaluation (>= 1)
//   [task.<name>]              # optional, any number: user-defined tasks, as in a
//   env = "acrobot"            # task file (data/tasks/example.toml): env and
//   torques = [0.0, 1.0]       # torques, or env = "pendulum" and intervals
//   [z]                        # optional
//   episodes = 10              # source episodes rolled out to build Z (>= 1)
//   policy = "greedy"          # "greedy", "behaviour" (the source's training-time exploration),
//                              # or explicit: "epsilon:<eps>" (dqn), "gaussian:<std>" (td3, ddpg)
//   [[cell]]                   # one or more
//   name = "..."               # optional; default "<algo>:<source_task>-><target_task>"
//   algo = "dqn"               # dqn (discrete tasks), td3 or ddpg (continuous tasks)
//   source_task = "acrobot"
//   target_task = "acrobot-restricted"   # same environment family as the source
//   preset = "paper"           # data/presets/<algo>/<preset>.toml
//   source_steps = 200000      # total_timesteps of each source run
//   target_steps = 100000      # total_timesteps of each target run
//   methods = ["scratch", "direct", "shaping", "direct+shaping"]   # method labels (method.hpp),
//                              # e.g. "shaping:shuffled", "shaping:keep", "direct:carry"; default: the four
//   z_policy = "epsilon:0.05"  # optional: this cell's Z policy, over [z] policy
//   [cell.overrides]           # optional: settings over the preset, source and target runs
//   [cell.source_overrides]    # optional: over those, source runs only
//   [cell.target_overrides]    # optional: over those, target runs only
//
// Settings of a run, in order of precedence (later wins): the algorithm's
// defaults, the preset, [evaluation], overrides, source_/target_overrides,
// and total_timesteps = source_steps / target_steps. Everything is checked
// when the file is read; every error is std::invalid_argument starting with
// "<file>:<line>: " and naming the key and the problem.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/core/algo.hpp"
#include "qshape/core/settings.hpp"

namespace qshape {

// Settings of one run, resolved: DqnConfig for "dqn", ActorCriticConfig for
// "td3" and "ddpg" (its algo field says which).
using AlgoConfig = std::variant<DqnConfig, ActorCriticConfig>;

// The greedy evaluation schedule of [evaluation]; a value < 0 means "not set
// in the grid: keep the preset's".
struct EvalSchedule {
  std::int64_t eval_freq = -1;
  std::int64_t eval_episodes = -1;
};

// How Z is built from a trained source.
struct ZSettings {
  std::int64_t episodes = 10;     // source episodes rolled out
  // "greedy", "behaviour", or a SourcePolicy text ("epsilon:0.05" for dqn
  // cells, "gaussian:0.1" for td3/ddpg cells; checked against every cell).
  std::string policy = "greedy";
};

// One cell of the grid: an (algo, source task, target task, preset, budget)
// with its methods.
struct CellSpec {
  std::string name;  // unique in the grid, no '/'; HDF5 group name of the cell
  Algo algo = Algo::Dqn;
  std::string source_task;
  std::string target_task;
  std::string preset;
  std::int64_t source_steps = 0;
  std::int64_t target_steps = 0;
  std::vector<std::string> methods;  // canonical method labels, as listed (each once)
  std::string z_policy;              // the cell's Z policy ([z] policy unless the cell sets z_policy)
  // The override entries as written, each with its "file:line".
  std::vector<SettingEntry> overrides, source_overrides, target_overrides;
  // Fully resolved settings of the cell's source and target runs.
  AlgoConfig source_config;
  AlgoConfig target_config;
  std::string where;  // "file:line" of the [[cell]] header
};

enum class RunRole { Source, Target };

// One run of the expanded grid.
struct RunSpec {
  std::string id;            // "<cell>/source/seed<k>" or "<cell>/<method>/seed<k>"
  std::size_t cell = 0;      // index into GridConfig::cells
  RunRole role = RunRole::Source;
  std::string method;        // "source" for a source run, else the transfer method
  std::uint64_t seed = 0;    // the grid seed (the runner derives its streams from it)
  std::string task;          // the task trained on (source_task or target_task)
  std::size_t source_run = 0;  // index into GridConfig::runs of the source this run uses (itself for a source)
};

// A parsed, validated grid.
struct GridConfig {
  std::string name;
  std::string origin;  // the file path (or the origin given to parse_grid_config)
  std::string text;    // the full text of the file, as read (stored in results files)
  std::vector<std::uint64_t> seeds;
  std::vector<Task> user_tasks;  // the grid's [task.<name>] tables (task.hpp, "task files")
  EvalSchedule evaluation;
  ZSettings z;
  std::vector<CellSpec> cells;
  // Every run: first the sources (cell by cell, seed by seed), then the
  // targets (cell by cell, seed by seed, method by method in the cell's order).
  std::vector<RunSpec> runs;

  // Runs of one role, in the order of `runs`.
  std::vector<const RunSpec*> runs_of(RunRole role) const;
};

// Parses and validates grid text; `origin` names it in messages (a path).
GridConfig parse_grid_config(std::string_view text, const std::string& origin);
// Reads and parses a grid file; throws naming the path if it cannot be read.
GridConfig load_grid_config(const std::filesystem::path& path);

// The resolved settings as TOML text (SettingsSchema::to_toml of the variant).
std::string algo_config_toml(const AlgoConfig& config);

}  // namespace qshape
