#include "qshape/envs/task.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "qshape/envs/acrobot.hpp"
#include "qshape/core/text.hpp"
#include "qshape/envs/pendulum.hpp"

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
      {"pendulum-restricted-rescale", EnvFamily::Pendulum, ActionSpace::continuous({{0, 2}}), ActionMapKind::Rescale},
      {"pendulum-disjoint-rescale", EnvFamily::Pendulum, ActionSpace::continuous({{-2, -1}, {1, 2}}),
       ActionMapKind::Rescale},
      {"pendulum-discrete", EnvFamily::Pendulum, ActionSpace::discrete({-2, -1, 0, 1, 2})},
  };
}

std::string format_number(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

}  // namespace

bool is_builtin_task(const std::string& name) {
  const auto names = task_names();
  return std::find(names.begin(), names.end(), name) != names.end();
}

std::string action_map_name(ActionMapKind kind) { return kind == ActionMapKind::Clip ? "clip" : "rescale"; }

ActionMapKind action_map_by_name(const std::string& name) {
  if (name == "clip") return ActionMapKind::Clip;
  if (name == "rescale") return ActionMapKind::Rescale;
  throw std::invalid_argument("unknown action map '" + name + "'; known action maps: clip, rescale");
}

std::size_t Task::obs_dim() const {
  return family == EnvFamily::Acrobot ? AcrobotSpec::kObsDim : PendulumSpec::kObsDim;
}

bool Task::operator==(const Task& other) const {
  // Field by field: ActionSpace's defaulted == cannot see TorqueInterval's == (a hidden friend).
  const ActionSpace &a = action_space, &b = other.action_space;
  if (!a.is_discrete() && action_map != other.action_map) return false;
  return name == other.name && family == other.family && a.kind() == b.kind() && a.torques() == b.torques() &&
         std::equal(a.intervals().begin(), a.intervals().end(), b.intervals().begin(), b.intervals().end(),
                    [](const TorqueInterval& x, const TorqueInterval& y) { return x.low == y.low && x.high == y.high; });
}

std::string Task::family_name() const { return family == EnvFamily::Acrobot ? "acrobot" : "pendulum"; }

Task task_by_name(const std::string& name) {
  for (auto& task : builtin_tasks())
    if (task.name == name) return task;
  throw std::invalid_argument("unknown task '" + name + "'; known tasks: " + joined(task_names()));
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

double pendulum_torque_limit() { return PendulumParams{}.max_torque; }

void check_task_name(const std::string& name) {
  const bool name_ok = !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' || c == '_';
  });
  if (!name_ok)
    throw std::invalid_argument("task name '" + name + "' must be non-empty and hold only letters, digits, '-' and '_'");
}

Task make_task(const std::string& name, EnvFamily family, ActionSpace space, ActionMapKind action_map) {
  check_task_name(name);
  Task task{name, family, std::move(space), action_map};
  if (family == EnvFamily::Acrobot && !task.action_space.is_discrete())
    throw std::invalid_argument("task '" + name + "': env acrobot needs a torque table (torques = [...]), got " +
                                task.action_space.describe());
  if (family == EnvFamily::Pendulum) {
    const double limit = pendulum_torque_limit();
    const auto range = [&] {
      std::ostringstream text;  // (a stream: GCC 12 flags "[" + std::string with a false -Wstringop-overflow)
      text << "[" << -limit << ", " << limit << "]";
      return text.str();
    };
    if (task.action_space.is_discrete()) {
      // A torque table on the pendulum: each torque inside its range.
      for (const double t : task.action_space.torques())
        if (!(t >= -limit && t <= limit))
          throw std::invalid_argument("task '" + name + "': torque " + format_number(t) +
                                      " leaves the pendulum's torque range " + range() +
                                      " (max_torque; Gymnasium would silently clip it)");
      return task;
    }
    for (const auto& [low, high] : task.action_space.intervals()) {
      std::ostringstream text;  // (a stream: GCC 12 flags "[" + std::string with a false -Wrestrict)
      text << "[" << low << ", " << high << "]";
      const std::string interval = text.str();
      if (!(low < high))
        throw std::invalid_argument("task '" + name + "': interval " + interval +
                                    " holds a single torque; low must be below high");
      if (low < -limit || high > limit)
        throw std::invalid_argument("task '" + name + "': interval " + interval + " leaves the pendulum's torque range " +
                                    range() + " (max_torque; Gymnasium would silently clip it)");
    }
  }
  return task;
}

Task find_task(const std::string& name, const std::vector<Task>& user_tasks) {
  if (is_builtin_task(name)) return task_by_name(name);
  for (const auto& task : user_tasks)
    if (task.name == name) return task;
  auto names = task_names();
  for (const auto& task : user_tasks) names.push_back(task.name);
  throw std::invalid_argument("unknown task '" + name + "'; known tasks: " + joined(names));
}

UnitActionMap::UnitActionMap(const Task& task)
    : kind_(task.action_map), max_torque_(pendulum_torque_limit()) {
  if (task.action_space.is_discrete())
    throw std::invalid_argument("task '" + task.name + "' is discrete (" + task.action_space.describe() +
                                "); a scaled action needs a continuous task");
  intervals_ = task.action_space.intervals();
  for (const auto& interval : intervals_) {
    starts_.push_back(total_length_);
    total_length_ += interval.high - interval.low;
  }
}

double UnitActionMap::torque(double y) const {
  y = std::clamp(y, -1.0, 1.0);
  if (kind_ == ActionMapKind::Clip) return max_torque_ * y;
  const double s = (y + 1.0) * 0.5 * total_length_;
  std::size_t k = 0;
  while (k + 1 < intervals_.size() && s > starts_[k] + (intervals_[k].high - intervals_[k].low)) ++k;
  return std::clamp(intervals_[k].low + (s - starts_[k]), intervals_[k].low, intervals_[k].high);
}

double UnitActionMap::unit(double torque) const {
  if (kind_ == ActionMapKind::Clip) return std::clamp(torque / max_torque_, -1.0, 1.0);
  // Project onto the union (ties to the lower interval), then invert the piece.
  std::size_t best = 0;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < intervals_.size(); ++k) {
    const double distance = torque < intervals_[k].low    ? intervals_[k].low - torque
                            : torque > intervals_[k].high ? torque - intervals_[k].high
                                                          : 0.0;
    if (distance < best_distance) best = k, best_distance = distance;
  }
  const double t = std::clamp(torque, intervals_[best].low, intervals_[best].high);
  const double s = starts_[best] + (t - intervals_[best].low);
  return std::clamp(2.0 * s / total_length_ - 1.0, -1.0, 1.0);
}

}  // namespace qshape
