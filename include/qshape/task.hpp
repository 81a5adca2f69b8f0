// Tasks: an environment family plus an action space (DESIGN.md section 3).
// A target task is a source environment with a different action space, with
// its true shape. The built-in tasks are listed by task_names(); users define
// others as data in a TOML task file (read_task_file), without recompiling.
#pragma once

#include <string>
#include <vector>

#include "qshape/action_space.hpp"

namespace qshape {

enum class EnvFamily { Pendulum, Acrobot };

struct Task {
  std::string name;
  EnvFamily family;
  ActionSpace action_space;

  // Observation size of the family.
  std::size_t obs_dim() const;
  // "acrobot" or "pendulum".
  std::string family_name() const;
  // Same name, family and action space (kind, torques / interval bounds, exactly).
  bool operator==(const Task& other) const;
};

// The built-in task of that name; throws std::invalid_argument naming the
// unknown name and listing the known ones.
Task task_by_name(const std::string& name);
// Names of the built-in tasks.
std::vector<std::string> task_names();
// Family of a name ("acrobot", "pendulum"); throws for any other.
EnvFamily env_family_by_name(const std::string& name);

// Torque limit of the pendulum family (PendulumParams::max_torque = 2, as
// Gymnasium's Pendulum-v1, which clips any larger torque).
double pendulum_torque_limit();

// A task from its parts, validated as every user-defined task is: the
// family's kind of space (acrobot: a torque table; pendulum: intervals),
// pendulum intervals inside [-pendulum_torque_limit(), +limit] with
// low < high (a point interval would give the actor nothing to choose), and
// a name of letters, digits, '-' and '_'. Acrobot accepts any finite torque
// (Gymnasium's Acrobot-v1 applies the table value as it is). Throws
// std::invalid_argument naming the task and the offending value.
Task make_task(const std::string& name, EnvFamily family, ActionSpace space);

// A task file: one TOML table per task,
//
//   [task.acrobot-strong]
//   env = "acrobot"
//   torques = [-2.0, 0.0, 2.0]      # discrete: the torque table, action k -> torques[k]
//
//   [task.pendulum-positive]
//   env = "pendulum"
//   intervals = [[0.5, 2.0]]        # continuous: increasing, disjoint [low, high] pairs
//
// Exactly one of torques / intervals, and the one that fits env. Every error
// (TOML syntax, unknown key, wrong type, an empty or duplicate-valued list,
// a bound exceeded, a name that shadows a built-in task) is a
// std::invalid_argument whose message starts with "file:line: ".
// Example: data/tasks/example.toml.
std::vector<Task> read_task_file(const std::string& path);
// The same from TOML text; `origin` stands for the file name in messages.
std::vector<Task> parse_task_toml(const std::string& text, const std::string& origin);

// The task called `name`: a built-in one first, then the first of
// `user_tasks` with that name; throws std::invalid_argument listing every
// known name (built-in and user) if there is none.
Task find_task(const std::string& name, const std::vector<Task>& user_tasks = {});

}  // namespace qshape
