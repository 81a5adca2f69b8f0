// Tasks: an environment family plus an action space (DESIGN.md section 3).
// A target task is a source environment with a different action space, with
// its true shape. The built-in tasks are listed by task_names(); others are
// defined as data (a torque table or a list of intervals).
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
};

// The built-in task of that name; throws std::invalid_argument naming the
// unknown name and listing the known ones.
Task task_by_name(const std::string& name);
// Names of the built-in tasks.
std::vector<std::string> task_names();
// Family of a name ("acrobot", "pendulum"); throws for any other.
EnvFamily env_family_by_name(const std::string& name);

}  // namespace qshape
