#include "qshape/task.hpp"

#include <stdexcept>

#include "qshape/acrobot.hpp"
#include "qshape/pendulum.hpp"

namespace qshape {

namespace {

std::vector<Task> builtin_tasks() {
  const PendulumParams pendulum;
  return {
      {"acrobot", EnvFamily::Acrobot, AcrobotSpec::action_space()},
      {"acrobot-restricted", EnvFamily::Acrobot, ActionSpace::discrete({-1, 1})},
      {"acrobot-expanded", EnvFamily::Acrobot, ActionSpace::discrete({-1, -0.5, 0, 0.5, 1})},
      {"pendulum", EnvFamily::Pendulum, PendulumSpec::action_space(pendulum)},
      {"pendulum-restricted", EnvFamily::Pendulum, ActionSpace::continuous({{0, 2}})},
      {"pendulum-disjoint", EnvFamily::Pendulum, ActionSpace::continuous({{-2, -1}, {1, 2}})},
  };
}

std::string joined_names() {
  std::string s;
  for (const auto& name : task_names()) s += (s.empty() ? "" : ", ") + name;
  return s;
}

}  // namespace

std::size_t Task::obs_dim() const {
  return family == EnvFamily::Acrobot ? AcrobotSpec::kObsDim : PendulumSpec::kObsDim;
}

std::string Task::family_name() const { return family == EnvFamily::Acrobot ? "acrobot" : "pendulum"; }

Task task_by_name(const std::string& name) {
  for (auto& task : builtin_tasks())
    if (task.name == name) return task;
  throw std::invalid_argument("unknown task '" + name + "'; known tasks: " + joined_names());
}

std::vector<std::string> task_names() {
  std::vector<std::string> names;
  for (const auto& task : builtin_tasks()) names.push_back(task.name);
  return names;
}

EnvFamily env_family_by_name(const std::string& name) {
  if (name == "acrobot") return EnvFamily::Acrobot;
  if (name == "pendulum") return EnvFamily::Pendulum;
  throw std::invalid_argument("unknown environment '" + name + "'; known environments: acrobot, pendulum");
}

}  // namespace qshape
