// Task files: user-defined tasks as TOML (the tasks themselves: qshape/envs/task.hpp).
#pragma once

#include <string>
#include <vector>

#include "qshape/envs/task.hpp"

namespace qshape {

// A task file: one TOML table per task,
//
//   [task.acrobot-strong]
//   env = "acrobot"
//   torques = [-2.0, 0.0, 2.0]      # discrete: the torque table, action k -> torques[k]
//
//   [task.pendulum-positive]
//   env = "pendulum"
//   intervals = [[0.5, 2.0]]        # continuous: increasing, disjoint [low, high] pairs
//   action_map = "clip"             # continuous only: "clip" (default) or "rescale"
//
// Exactly one of torques / intervals, and the one that fits env. Every error
// (TOML syntax, unknown key, wrong type, an empty or duplicate-valued list,
// a bound exceeded, a name that shadows a built-in task) is a
// std::invalid_argument whose message starts with "file:line: ".
// Example: data/tasks/example.toml.
std::vector<Task> read_task_file(const std::string& path);
// The same from TOML text; `origin` stands for the file name in messages.
std::vector<Task> parse_task_toml(const std::string& text, const std::string& origin);
// Every task of every file in `paths`, in order; throws as read_task_file does.
std::vector<Task> read_task_files(const std::vector<std::string>& paths);

}  // namespace qshape
