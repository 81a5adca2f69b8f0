// Tasks: an environment family plus an action space (docs/design.md, "Tasks").
// A target task is a source environment with a different action space, with
// its true shape. The built-in tasks are listed by task_names(); users define
// others as data in a TOML task file (qshape/io/task_file.hpp), without recompiling.
#pragma once

#include <string>
#include <vector>

#include "qshape/core/action_space.hpp"

namespace qshape {

enum class EnvFamily { Pendulum, Acrobot };

// How a continuous learner's scaled action y in [-1, 1] becomes a torque
// (docs/design.md, "Action maps"):
//   clip     the learner keeps the family's full Box [-max, max] (torque =
//            max * y) and the environment clips the torque into the task's
//            intervals, as the paper restricts a Box;
//   rescale  y is mapped affinely onto the task's intervals laid end to end
//            (UnitActionMap), so every y is a torque of the task.
// Discrete tasks ignore it.
enum class ActionMapKind { Clip, Rescale };
// "clip" or "rescale"; action_map_by_name throws naming an unknown name.
std::string action_map_name(ActionMapKind kind);
ActionMapKind action_map_by_name(const std::string& name);

struct Task {
  std::string name;
  EnvFamily family;
  ActionSpace action_space;
  ActionMapKind action_map = ActionMapKind::Clip;

  // Observation size of the family.
  std::size_t obs_dim() const;
  // "acrobot" or "pendulum".
  std::string family_name() const;
  // Same name, family, action space (kind, torques / interval bounds, exactly)
  // and, for continuous tasks, action map.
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

// Throws std::invalid_argument unless `name` is a usable task name: letters,
// digits, '-' and '_' (it goes on command lines and into file attributes).
void check_task_name(const std::string& name);
// True if `name` is one of task_names().
bool is_builtin_task(const std::string& name);

// A task from its parts, validated as every user-defined task is: the
// family's kind of space (acrobot: a torque table; pendulum: intervals or a
// torque table), pendulum torques inside [-pendulum_torque_limit(), +limit],
// intervals with low < high (a point interval would give the actor nothing
// to choose), and
// a name of letters, digits, '-' and '_'. Acrobot accepts any finite torque
// (Gymnasium's Acrobot-v1 applies the table value as it is). Throws
// std::invalid_argument naming the task and the offending value.
Task make_task(const std::string& name, EnvFamily family, ActionSpace space,
               ActionMapKind action_map = ActionMapKind::Clip);

// The task called `name`: a built-in one first, then the first of
// `user_tasks` with that name; throws std::invalid_argument listing every
// known name (built-in and user) if there is none.
Task find_task(const std::string& name, const std::vector<Task>& user_tasks = {});

// A continuous task's map between the learner's scaled action y in [-1, 1]
// and the torque it commands (ActionMapKind):
//   clip     torque = max_torque * y; the environment then clips it into the
//            task's intervals;
//   rescale  the intervals [l_k, h_k] are laid end to end on one line of
//            length L = sum_k (h_k - l_k), y is mapped affinely onto [0, L]
//            and the point placed into its interval (torque = l_k + s -
//            start_k); for one interval, l + (y + 1) / 2 (h - l). A point
//            where two pieces meet goes to the lower interval's upper end.
class UnitActionMap {
 public:
  // Throws std::invalid_argument for a discrete task.
  explicit UnitActionMap(const Task& task);
  // The torque y commands (y clamped to [-1, 1] first).
  double torque(double y) const;
  // The scaled action that commands `torque`, the inverse of torque():
  // clip: torque / max_torque clamped to [-1, 1]; rescale: the torque is
  // first projected onto the task's intervals.
  double unit(double torque) const;
  ActionMapKind kind() const { return kind_; }
  // d torque / d y on every piece: max_torque (clip), L / 2 (rescale).
  double slope() const { return kind_ == ActionMapKind::Clip ? max_torque_ : total_length_ / 2; }
  // L, the summed length of the intervals.
  double total_length() const { return total_length_; }

 private:
  ActionMapKind kind_;
  double max_torque_;
  std::vector<TorqueInterval> intervals_;
  std::vector<double> starts_;  // [intervals] where interval k's piece starts on the line [0, L]
  double total_length_ = 0;
};

}  // namespace qshape
