// Any task's environments as one float batch, as learners, Z sampling and
// evaluations step them: the task's family gives the dynamics, its action
// space the actions. A discrete task steps with indices into its torque table
// (Acrobot takes them natively, Pendulum through the table); a continuous
// task with torques, which the environment projects onto the task's intervals.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "qshape/core/state_archive.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {

class EnvBatch {
 public:
  // num_envs environments of `task` seeded with `seed`; throws
  // std::invalid_argument naming the task if its family cannot take its
  // kind of action space (Acrobot has no continuous torques).
  EnvBatch(const Task& task, std::size_t num_envs, std::uint64_t seed);

  const Task& task() const { return task_; }
  std::size_t size() const;
  std::size_t obs_dim() const { return task_.obs_dim(); }
  bool discrete() const { return task_.action_space.is_discrete(); }

  // Discrete tasks: actions[i] is env i's index into the torque table.
  // Throws std::out_of_range naming the env and the index if one is not an
  // action (the batch is then unchanged), std::logic_error for a continuous task.
  void step(const std::int32_t* actions);
  // Continuous tasks: torques[i] is env i's torque (N m). Throws as the
  // family's batch does for non-finite torques, std::logic_error for a discrete task.
  void step(const float* torques);

  // Observations, rewards and episode ends of the last step (or reset).
  const EnvColumns<float>& out() const;

  // Every env's state, its episode so far and the last step's columns, as
  // entries `prefix`/...; restore_state makes the batch continue exactly as
  // the saved one would (same task, size and seed; throws otherwise).
  void save_state(StateArchive& archive, const std::string& prefix) const;
  void restore_state(const StateArchive& archive, const std::string& prefix);

 private:
  Task task_;
  std::variant<AcrobotBatch<float>, PendulumBatch<float>, PendulumTableBatch<float>> batch_;
};

}  // namespace qshape
