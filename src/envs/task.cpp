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
#include "io/task_toml.hpp"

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
  };
}

std::string format_number(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

bool is_builtin(const std::string& name) {
  const auto names = task_names();
  return std::find(names.begin(), names.end(), name) != names.end();
}

}  // namespace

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

namespace {

// Throws unless `name` is a usable task name (it goes on command lines and into file attributes).
void check_task_name(const std::string& name) {
  const bool name_ok = !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' || c == '_';
  });
  if (!name_ok)
    throw std::invalid_argument("task name '" + name + "' must be non-empty and hold only letters, digits, '-' and '_'");
}

}  // namespace

Task make_task(const std::string& name, EnvFamily family, ActionSpace space, ActionMapKind action_map) {
  check_task_name(name);
  Task task{name, family, std::move(space), action_map};
  if (family == EnvFamily::Acrobot && !task.action_space.is_discrete())
    throw std::invalid_argument("task '" + name + "': env acrobot needs a torque table (torques = [...]), got " +
                                task.action_space.describe());
  if (family == EnvFamily::Pendulum) {
    if (task.action_space.is_discrete())
      throw std::invalid_argument("task '" + name + "': env pendulum needs torque intervals (intervals = [[low, high], ...]), got " +
                                  task.action_space.describe());
    const double limit = pendulum_torque_limit();
    for (const auto& [low, high] : task.action_space.intervals()) {
      std::ostringstream text;  // (a stream: GCC 12 flags "[" + std::string with a false -Wrestrict)
      text << "[" << low << ", " << high << "]";
      const std::string interval = text.str();
      if (!(low < high))
        throw std::invalid_argument("task '" + name + "': interval " + interval +
                                    " holds a single torque; low must be below high");
      if (low < -limit || high > limit)
        throw std::invalid_argument("task '" + name + "': interval " + interval + " leaves the pendulum's torque range [" +
                                    format_number(-limit) + ", " + format_number(limit) +
                                    "] (max_torque; Gymnasium would silently clip it)");
    }
  }
  return task;
}

Task find_task(const std::string& name, const std::vector<Task>& user_tasks) {
  if (is_builtin(name)) return task_by_name(name);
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

// ---- Task files ---------------------------------------------------------------

namespace detail {

std::string toml_where(const std::string& origin, const toml::node& node) {
  return origin + ":" + std::to_string(node.source().begin.line);
}

namespace {

std::string toml_type(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "a list";
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    default: return "a date or time";
  }
}

[[noreturn]] void fail_at(const std::string& where, const std::string& task, const std::string& why) {
  throw std::invalid_argument(where + ": task '" + task + "': " + why);
}

// The number at `node` (integer or float), or an error naming `what` and its line.
double number_at(const toml::node& node, const std::string& origin, const std::string& task, const std::string& what) {
  if (const auto* i = node.as_integer()) return static_cast<double>(i->get());
  if (const auto* d = node.as_floating_point()) return d->get();
  fail_at(toml_where(origin, node), task, what + " must be a number, got " + toml_type(node));
}

// The non-empty list at `node`, or an error naming `key`.
const toml::array& list_at(const toml::node& node, const std::string& origin, const std::string& task,
                           const std::string& key, const std::string& example) {
  const auto* list = node.as_array();
  if (!list) fail_at(toml_where(origin, node), task, key + " must be a list, e.g. " + example + ", got " + toml_type(node));
  if (list->empty()) fail_at(toml_where(origin, node), task, key + " must not be empty, e.g. " + example);
  return *list;
}

ActionSpace torque_table(const toml::node& node, const std::string& origin, const std::string& task) {
  const auto& list = list_at(node, origin, task, "torques", "[-1.0, 0.0, 1.0]");
  std::vector<double> torques;
  for (std::size_t k = 0; k < list.size(); ++k)
    torques.push_back(number_at(list[k], origin, task, "torque " + std::to_string(k)));
  try {
    return ActionSpace::discrete(std::move(torques));
  } catch (const std::invalid_argument& e) {
    fail_at(toml_where(origin, node), task, e.what());
  }
}

ActionSpace interval_union(const toml::node& node, const std::string& origin, const std::string& task) {
  const auto& list = list_at(node, origin, task, "intervals", "[[0.0, 2.0]]");
  std::vector<TorqueInterval> intervals;
  for (std::size_t k = 0; k < list.size(); ++k) {
    const std::string what = "interval " + std::to_string(k);
    const auto* pair = list[k].as_array();
    if (!pair || pair->size() != 2)
      fail_at(toml_where(origin, list[k]), task, what + " must be a [low, high] pair of numbers, got " +
                                                     (pair ? "a list of " + std::to_string(pair->size()) : toml_type(list[k])));
    intervals.push_back({number_at((*pair)[0], origin, task, what + " low"),
                         number_at((*pair)[1], origin, task, what + " high")});
  }
  try {
    return ActionSpace::continuous(std::move(intervals));
  } catch (const std::invalid_argument& e) {
    fail_at(toml_where(origin, node), task, e.what());
  }
}

}  // namespace

Task task_from_toml(const std::string& name, const toml::table& table, const std::string& origin) {
  const std::string where = toml_where(origin, table);
  try {
    check_task_name(name);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(where + ": " + e.what());
  }
  if (is_builtin(name))
    throw std::invalid_argument(where + ": task '" + name +
                                "' shadows the built-in task of that name; choose another name (built-in tasks: " +
                                joined(task_names()) + ")");
  for (const auto& [key, node] : table) {
    const std::string k(key.str());
    if (k != "env" && k != "torques" && k != "intervals" && k != "action_map")
      throw std::invalid_argument(origin + ":" + std::to_string(key.source().begin.line) + ": task '" + name +
                                  "': unknown key '" + k + "'; known keys: env, torques, intervals, action_map");
  }
  const toml::node* env = table.get("env");
  if (!env) fail_at(where, name, "needs env = \"acrobot\" or env = \"pendulum\"");
  const auto* env_name = env->as_string();
  if (!env_name) fail_at(toml_where(origin, *env), name, "env must be a string (\"acrobot\" or \"pendulum\"), got " + toml_type(*env));
  EnvFamily family;
  try {
    family = env_family_by_name(env_name->get());
  } catch (const std::invalid_argument& e) {
    fail_at(toml_where(origin, *env), name, e.what());
  }
  const toml::node* torques = table.get("torques");
  const toml::node* intervals = table.get("intervals");
  if (torques && intervals)
    fail_at(toml_where(origin, *intervals), name, "has both torques (a discrete space) and intervals (a continuous one); give one");
  if (!torques && !intervals)
    fail_at(where, name, "needs torques = [...] (discrete) or intervals = [[low, high], ...] (continuous)");
  const toml::node& space_node = torques ? *torques : *intervals;
  const std::string space_where = toml_where(origin, space_node);
  if (family == EnvFamily::Pendulum && torques)
    fail_at(space_where, name, "env pendulum is continuous: give intervals = [[low, high], ...], not torques");
  if (family == EnvFamily::Acrobot && intervals)
    fail_at(space_where, name, "env acrobot is discrete: give torques = [...], not intervals");
  ActionSpace space = torques ? torque_table(*torques, origin, name) : interval_union(*intervals, origin, name);
  ActionMapKind action_map = ActionMapKind::Clip;
  if (const toml::node* map = table.get("action_map")) {
    const auto* map_name = map->as_string();
    if (!map_name) fail_at(toml_where(origin, *map), name, "action_map must be a string (\"clip\" or \"rescale\"), got " + toml_type(*map));
    if (torques) fail_at(toml_where(origin, *map), name, "action_map applies to continuous tasks (intervals) only");
    try {
      action_map = action_map_by_name(map_name->get());
    } catch (const std::invalid_argument& e) {
      fail_at(toml_where(origin, *map), name, e.what());
    }
  }
  try {
    return make_task(name, family, std::move(space), action_map);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(space_where + ": " + e.what());
  }
}

std::vector<Task> tasks_from_toml(const toml::node& task_table, const std::string& origin) {
  const auto* table = task_table.as_table();
  if (!table)
    throw std::invalid_argument(toml_where(origin, task_table) + ": 'task' must hold tables [task.<name>], got " +
                                toml_type(task_table));
  // toml++ orders a table by key; keep the file's line order instead.
  std::vector<std::pair<std::uint32_t, Task>> tasks;
  for (const auto& [key, node] : *table) {
    const std::string name(key.str());
    const auto* definition = node.as_table();
    if (!definition)
      throw std::invalid_argument(toml_where(origin, node) + ": task '" + name +
                                  "' must be a table ([task." + name + "] with env and torques or intervals), got " +
                                  toml_type(node));
    tasks.push_back({node.source().begin.line, task_from_toml(name, *definition, origin)});
  }
  std::stable_sort(tasks.begin(), tasks.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<Task> result;
  for (auto& [line, task] : tasks) result.push_back(std::move(task));
  return result;
}

}  // namespace detail

namespace {

std::vector<Task> tasks_of_document(const toml::table& root, const std::string& origin) {
  for (const auto& [key, node] : root)
    if (key.str() != "task")
      throw std::invalid_argument(origin + ":" + std::to_string(key.source().begin.line) + ": unknown key '" +
                                  std::string(key.str()) + "'; a task file holds only [task.<name>] tables");
  const toml::node* task = root.get("task");
  if (!task) throw std::invalid_argument(origin + ":1: defines no task; expected [task.<name>] tables");
  auto tasks = detail::tasks_from_toml(*task, origin);
  if (tasks.empty())
    throw std::invalid_argument(detail::toml_where(origin, *task) + ": defines no task; expected [task.<name>] tables");
  return tasks;
}

[[noreturn]] void rethrow_parse_error(const toml::parse_error& e, const std::string& origin) {
  throw std::invalid_argument(origin + ":" + std::to_string(e.source().begin.line) + ": " + std::string(e.description()));
}

}  // namespace

std::vector<Task> read_task_file(const std::string& path) {
  if (!std::ifstream(path)) throw std::invalid_argument("cannot open task file '" + path + "'");
  toml::table root;
  try {
    root = toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    rethrow_parse_error(e, path);
  }
  return tasks_of_document(root, path);
}

std::vector<Task> parse_task_toml(const std::string& text, const std::string& origin) {
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    rethrow_parse_error(e, origin);
  }
  return tasks_of_document(root, origin);
}

}  // namespace qshape
