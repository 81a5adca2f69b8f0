// Internal: task definitions read from parsed TOML (toml++), for the task
// file reader in task.cpp and for other readers of TOML files that embed
// [task.<name>] tables (an experiment grid). Kept out of include/ so that the
// public headers do not depend on toml++.
#pragma once

#include <toml++/toml.h>

#include <string>
#include <vector>

#include "qshape/envs/task.hpp"

namespace qshape::detail {

// "origin:line" of a node, for messages.
std::string toml_where(const std::string& origin, const toml::node& node);

// The task `name` defined by `table` (keys env, torques | intervals; see
// read_task_file in task.hpp). `origin` is the file name the table was parsed
// from; every error is a std::invalid_argument starting "origin:line: ".
Task task_from_toml(const std::string& name, const toml::table& table, const std::string& origin);

// Every task of a `task` table (the value of the top-level key "task"), in
// the file's line order; throws as task_from_toml does.
std::vector<Task> tasks_from_toml(const toml::node& task_table, const std::string& origin);

}  // namespace qshape::detail
