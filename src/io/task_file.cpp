#include "qshape/io/task_file.hpp"

#include <algorithm>
#include <fstream>
#include <iterator>
#include <sstream>
#include <stdexcept>

#include "io/task_toml.hpp"
#include "qshape/core/text.hpp"
#include "qshape/core/toml_text.hpp"

namespace qshape {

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
  if (is_builtin_task(name))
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
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument("cannot open task file '" + path + "'");
  return parse_task_toml({std::istreambuf_iterator<char>(in), {}}, path);
}

std::vector<Task> parse_task_toml(const std::string& text, const std::string& origin) {
  if (const auto hazard = find_toml_hazard(text))
    throw std::invalid_argument(origin + ":" + std::to_string(hazard->line) + ": " + hazard->message);
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    rethrow_parse_error(e, origin);
  }
  return tasks_of_document(root, origin);
}

std::vector<Task> read_task_files(const std::vector<std::string>& paths) {
  std::vector<Task> tasks;
  for (const auto& path : paths) {
    auto more = read_task_file(path);
    tasks.insert(tasks.end(), more.begin(), more.end());
  }
  return tasks;
}

}  // namespace qshape
