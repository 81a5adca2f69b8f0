#include "qshape/experiment/experiment_config.hpp"

#include "qshape/core/algo.hpp"

#include "io/task_toml.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

#include "qshape/transfer/method.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/core/text.hpp"
#include "qshape/core/toml_text.hpp"
#include "qshape/io/z_file.hpp"

namespace qshape {

namespace {

// Upper bound on the number of seeds of a grid (a typo guard: 10^9 seeds is never meant).
constexpr std::int64_t kMaxSeeds = 1'000'000;


bool contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

std::string type_name(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return "a table";
    default: return "a date or time";
  }
}

std::int64_t learning_starts_of(const AlgoConfig& config) {
  return std::visit([](const auto& c) { return c.learning_starts; }, config);
}

// Reads one grid text; every message starts with "<origin>:<line>: ".
class Parser {
 public:
  explicit Parser(std::string origin) : origin_(std::move(origin)) {}
  // The grid's [task.<name>] tasks, once parsed (task_of looks there after the built-ins).
  const std::vector<Task>* user_tasks_ = nullptr;

  std::string where(const toml::node& node) const { return where(node.source().begin.line); }
  std::string where(std::uint32_t line) const { return origin_ + ":" + std::to_string(line); }

  [[noreturn]] void fail(const toml::node& node, const std::string& message) const {
    throw std::invalid_argument(where(node) + ": " + message);
  }

  // The members of a table in the file's line order (toml++ orders by key).
  static std::vector<std::pair<std::string, const toml::node*>> ordered(const toml::table& table) {
    std::vector<std::pair<std::string, const toml::node*>> members;
    for (const auto& [key, node] : table) members.push_back({std::string(key.str()), &node});
    std::stable_sort(members.begin(), members.end(), [](const auto& a, const auto& b) {
      const auto& sa = a.second->source().begin;
      const auto& sb = b.second->source().begin;
      return sa.line != sb.line ? sa.line < sb.line : sa.column < sb.column;
    });
    return members;
  }

  // Throws at the first key of `table` that is not in `known`.
  void check_keys(const toml::table& table, const std::vector<std::string>& known, const std::string& context) const {
    for (const auto& [key, node] : ordered(table))
      if (!contains(known, key))
        fail(*node, "unknown key '" + key + "' in " + context + "; known keys: " + joined(known));
  }

  const toml::table& table_of(const toml::node& node, const std::string& what) const {
    const auto* table = node.as_table();
    if (!table) fail(node, what + " must be a table, got " + type_name(node));
    return *table;
  }

  std::string string_of(const toml::node& node, const std::string& what) const {
    const auto* s = node.as_string();
    if (!s) fail(node, what + " must be a string, got " + type_name(node));
    for (const unsigned char c : s->get())
      if (c < 0x20 || c == 0x7f) fail(node, what + " must not hold control characters (a NUL, a newline, ...)");
    return s->get();
  }

  std::int64_t integer_of(const toml::node& node, const std::string& what) const {
    const auto* i = node.as_integer();
    if (!i) fail(node, what + " must be an integer, got " + type_name(node));
    return i->get();
  }

  // A required member of `table` (the table's header line names a missing one).
  const toml::node& required(const toml::table& table, const std::string& key, const std::string& context,
                             const std::string& why = "") const {
    const toml::node* node = table.get(key);
    if (!node) fail(table, context + " has no '" + key + "'" + (why.empty() ? "" : " (" + why + ")"));
    return *node;
  }

  SettingEntry setting_of(const std::string& key, const toml::node& node) const {
    SettingValue v{{}, where(node)};
    if (const auto* b = node.as_boolean()) v.value = b->get();
    else if (const auto* i = node.as_integer()) v.value = i->get();
    else if (const auto* d = node.as_floating_point()) v.value = d->get();
    else if (const auto* s = node.as_string()) v.value = s->get();
    else if (const auto* a = node.as_array()) {
      std::vector<std::int64_t> list;
      for (const auto& e : *a) {
        const auto* i = e.as_integer();
        if (!i) fail(node, "setting '" + key + "' must be a list of integers");
        list.push_back(i->get());
      }
      v.value = std::move(list);
    } else {
      fail(node, "setting '" + key + "' must be a number, string, boolean or list of integers, got " + type_name(node));
    }
    return {key, std::move(v)};
  }

  // The entries of an overrides table, in line order.
  std::vector<SettingEntry> overrides_of(const toml::table& cell, const std::string& key) const {
    std::vector<SettingEntry> entries;
    const toml::node* node = cell.get(key);
    if (!node) return entries;
    const auto& table = table_of(*node, "[cell." + key + "]");
    for (const auto& [name, value] : ordered(table)) {
      if (name == "total_timesteps")
        fail(*value, "total_timesteps cannot be overridden: set the cell's source_steps and target_steps instead");
      if (name == "algo") fail(*value, "algo cannot be overridden: it is the cell's algo");
      entries.push_back(setting_of(name, *value));
    }
    return entries;
  }

  std::vector<std::uint64_t> seeds_of(const toml::node& node) const {
    std::vector<std::uint64_t> seeds;
    if (const auto* count = node.as_integer()) {
      const std::int64_t n = count->get();
      if (n <= 0) fail(node, "empty grid: seeds = " + std::to_string(n) + " (give a count >= 1 or a list of seeds)");
      if (n > kMaxSeeds) fail(node, "seeds = " + std::to_string(n) + " is more than " + std::to_string(kMaxSeeds));
      for (std::int64_t s = 0; s < n; ++s) seeds.push_back(static_cast<std::uint64_t>(s));
      return seeds;
    }
    const auto* list = node.as_array();
    if (!list) fail(node, "seeds must be a count (integer) or a list of integers, got " + type_name(node));
    if (list->empty()) fail(node, "empty grid: seeds = [] (give a count >= 1 or a list of seeds)");
    if (static_cast<std::int64_t>(list->size()) > kMaxSeeds)
      fail(node, "seeds lists more than " + std::to_string(kMaxSeeds) + " seeds");
    for (const auto& e : *list) {
      const auto* i = e.as_integer();
      if (!i) fail(node, "seeds must be a list of integers, got an entry that is " + type_name(e));
      if (i->get() < 0) fail(node, "seed " + std::to_string(i->get()) + " is negative (seeds are >= 0)");
      const auto seed = static_cast<std::uint64_t>(i->get());
      if (std::find(seeds.begin(), seeds.end(), seed) != seeds.end())
        fail(node, "seed " + std::to_string(seed) + " is listed twice");
      seeds.push_back(seed);
    }
    return seeds;
  }

  GridConfig parse(std::string_view text) {
    if (const auto hazard = find_toml_hazard(text)) throw std::invalid_argument(where(hazard->line) + ": " + hazard->message);
    toml::table root;
    try {
      root = toml::parse(text, origin_);
    } catch (const toml::parse_error& e) {
      throw std::invalid_argument(where(e.source().begin.line) + ": " + std::string(e.description()));
    }
    GridConfig grid;
    grid.origin = origin_;
    grid.text = std::string(text);

    for (const auto& [key, node] : ordered(root))
      if (!contains({"grid", "evaluation", "z", "task", "cell"}, key))
        fail(*node, "unknown " + std::string(node->is_table() ? "section [" + key + "]" : "key '" + key + "'") +
                        "; known sections: [grid], [evaluation], [z], [task.<name>], [[cell]]");
    // User-defined tasks first: cells may name them.
    if (const toml::node* node = root.get("task")) grid.user_tasks = detail::tasks_from_toml(*node, origin_);
    user_tasks_ = &grid.user_tasks;

    const toml::node* grid_node = root.get("grid");
    if (!grid_node) throw std::invalid_argument(where(1) + ": no [grid] section (it holds name and seeds)");
    const auto& grid_table = table_of(*grid_node, "[grid]");
    check_keys(grid_table, {"name", "seeds"}, "[grid]");
    grid.name = grid_table.get("name") ? string_of(*grid_table.get("name"), "grid.name")
                                       : std::filesystem::path(origin_).stem().string();
    grid.seeds = seeds_of(required(grid_table, "seeds", "[grid]"));

    if (const toml::node* node = root.get("evaluation")) {
      const auto& table = table_of(*node, "[evaluation]");
      check_keys(table, {"eval_freq", "eval_episodes"}, "[evaluation]");
      if (const toml::node* f = table.get("eval_freq")) {
        grid.evaluation.eval_freq = integer_of(*f, "eval_freq");
        if (grid.evaluation.eval_freq < 0)
          fail(*f, "eval_freq = " + std::to_string(grid.evaluation.eval_freq) +
                       " must be >= 0 (0: evaluate only at the end)");
        eval_entries_.push_back(setting_of("eval_freq", *f));
      }
      if (const toml::node* e = table.get("eval_episodes")) {
        grid.evaluation.eval_episodes = integer_of(*e, "eval_episodes");
        if (grid.evaluation.eval_episodes <= 0)
          fail(*e, "eval_episodes = " + std::to_string(grid.evaluation.eval_episodes) +
                       " must be >= 1 (an evaluation needs at least one episode)");
        eval_entries_.push_back(setting_of("eval_episodes", *e));
      }
    }

    if (const toml::node* node = root.get("z")) {
      const auto& table = table_of(*node, "[z]");
      check_keys(table, {"episodes", "policy"}, "[z]");
      if (const toml::node* e = table.get("episodes")) {
        grid.z.episodes = integer_of(*e, "z.episodes");
        if (grid.z.episodes <= 0)
          fail(*e, "z.episodes = " + std::to_string(grid.z.episodes) + " must be >= 1 (Z needs source episodes)");
        if (grid.z.episodes > kMaxZEpisodes)
          fail(*e, "z.episodes = " + std::to_string(grid.z.episodes) + " is more than " +
                       std::to_string(kMaxZEpisodes) + ", the most one Z holds");
      }
      if (const toml::node* p = table.get("policy")) {
        grid.z.policy = string_of(*p, "z.policy");
        z_policy_node_ = p;
      }
    }

    const toml::node* cells = root.get("cell");
    if (!cells) throw std::invalid_argument(where(1) + ": empty grid: no [[cell]] (a grid needs at least one cell)");
    const auto* cell_array = cells->as_array();
    if (!cell_array || !cell_array->is_array_of_tables())
      fail(*cells, "cell must be written as [[cell]] sections (an array of tables), got " + type_name(*cells));
    if (cell_array->empty()) fail(*cells, "empty grid: no [[cell]] (a grid needs at least one cell)");
    std::map<std::string, std::string> names;  // name -> where
    for (const auto& node : *cell_array) {
      CellSpec cell = parse_cell(*node.as_table());
      if (cell.z_policy.empty()) {
        check_z_policy(grid.z.policy, cell, z_policy_node_);
        cell.z_policy = grid.z.policy;
      }
      if (const auto it = names.find(cell.name); it != names.end())
        throw std::invalid_argument(cell.where + ": cell name '" + cell.name + "' is already used by the cell at " +
                                    it->second + "; give one of them a distinct name = \"...\"");
      names[cell.name] = cell.where;
      grid.cells.push_back(std::move(cell));
    }
    expand_runs(grid);
    return grid;
  }

 private:
  CellSpec parse_cell(const toml::table& table) const {
    static const std::vector<std::string> known = {"name",         "algo",         "source_task", "target_task",
                                                   "preset",       "source_steps", "target_steps", "methods",
                                                   "z_policy",     "overrides",    "source_overrides",
                                                   "target_overrides"};
    CellSpec cell;
    cell.where = where(table);
    const std::string context = "[[cell]]";
    check_keys(table, known, "[[cell]]");

    const toml::node& algo = required(table, "algo", context, "one of " + joined(algo_names()));
    const std::string algo_text = string_of(algo, "algo");
    if (!contains(algo_names(), algo_text))
      fail(algo, "unknown algo '" + algo_text + "'; known algos: " + joined(algo_names()));
    cell.algo = algo_by_name(algo_text);

    const toml::node& source = required(table, "source_task", context, "a target needs its source task");
    cell.source_task = string_of(source, "source_task");
    const Task source_task = task_of(source, cell.source_task);
    const toml::node& target = required(table, "target_task", context);
    cell.target_task = string_of(target, "target_task");
    const Task target_task = task_of(target, cell.target_task);
    if (target_task.family != source_task.family)
      fail(target, "target " + cell.target_task + " (" + target_task.family_name() +
                       " family) cannot take a source of family " + source_task.family_name() + " (source_task " +
                       cell.source_task + ")");
    const bool discrete = algo_traits(cell.algo).discrete;
    for (const Task* task : {&source_task, &target_task})
      if (task->action_space.is_discrete() != discrete)
        fail(algo, "algo " + algo_text + " needs a " + (discrete ? "discrete" : "continuous") + " task, but " +
                       task->name + " has a " + (discrete ? "continuous" : "discrete") + " action space" +
                       (discrete ? " (use td3 or ddpg)" : " (use dqn)"));

    if (const toml::node* name = table.get("name")) {
      cell.name = string_of(*name, "name");
      if (cell.name.empty() || cell.name == "." || cell.name.find('/') != std::string::npos)
        fail(*name, "cell name '" + cell.name + "' must be non-empty, not '.', and contain no '/'");
    } else {
      cell.name = algo_text + ":" + cell.source_task + "->" + cell.target_task;
    }

    const toml::node& steps_s = required(table, "source_steps", context);
    cell.source_steps = positive_steps(steps_s, "source_steps");
    const toml::node& steps_t = required(table, "target_steps", context);
    cell.target_steps = positive_steps(steps_t, "target_steps");

    if (const toml::node* methods = table.get("methods")) {
      const auto* list = methods->as_array();
      if (!list) fail(*methods, "methods must be a list of strings, got " + type_name(*methods));
      if (list->empty()) fail(*methods, "methods = [] lists no method; known methods: " + joined(method_names()));
      for (const auto& e : *list) {
        const auto* s = e.as_string();
        if (!s) fail(*methods, "methods must be a list of strings, got an entry that is " + type_name(e));
        std::string label;
        try {
          label = parse_method(s->get()).label();
        } catch (const std::invalid_argument& error) {
          fail(e, error.what());
        }
        if (contains(cell.methods, label))
          fail(e, "method '" + s->get() + "' is listed twice (as '" + label + "')");
        cell.methods.push_back(label);
      }
    } else {
      cell.methods = method_names();
    }
    if (const toml::node* policy = table.get("z_policy")) {
      cell.z_policy = string_of(*policy, "z_policy");
      check_z_policy(cell.z_policy, cell, policy);
    }

    const toml::node& preset = required(table, "preset", context, "data/presets/" + algo_text + "/<preset>.toml");
    cell.preset = string_of(preset, "preset");
    cell.overrides = overrides_of(table, "overrides");
    cell.source_overrides = overrides_of(table, "source_overrides");
    cell.target_overrides = overrides_of(table, "target_overrides");

    try {
      if (discrete) {
        cell.source_config = resolve(dqn_preset(cell.preset), cell, cell.source_overrides, cell.source_steps);
        cell.target_config = resolve(dqn_preset(cell.preset), cell, cell.target_overrides, cell.target_steps);
      } else {
        const ActorCriticConfig base = actor_critic_preset(algo_text, cell.preset);
        cell.source_config = resolve(base, cell, cell.source_overrides, cell.source_steps);
        cell.target_config = resolve(base, cell, cell.target_overrides, cell.target_steps);
      }
    } catch (const std::invalid_argument& e) {
      const std::string message = e.what();
      // Setting errors already name their line; a preset error names the preset key's.
      if (message.rfind(origin_ + ":", 0) == 0) throw;
      fail(preset, message);
    }
    check_learning_starts(cell, learning_starts_of(cell.source_config), cell.source_steps, steps_s,
                          cell.source_overrides, "source");
    check_learning_starts(cell, learning_starts_of(cell.target_config), cell.target_steps, steps_t,
                          cell.target_overrides, "target");
    return cell;
  }

  Task task_of(const toml::node& node, const std::string& name) const {
    try {
      return find_task(name, *user_tasks_);
    } catch (const std::invalid_argument& e) {
      fail(node, e.what());
    }
  }

  std::int64_t positive_steps(const toml::node& node, const std::string& key) const {
    const std::int64_t steps = integer_of(node, key);
    if (steps <= 0) fail(node, key + " = " + std::to_string(steps) + " must be positive (an impossible budget)");
    return steps;
  }

  // preset -> [evaluation] -> overrides -> role overrides -> total_timesteps.
  template <class Config>
  Config resolve(Config config, const CellSpec& cell, const std::vector<SettingEntry>& role_overrides,
                 std::int64_t steps) const {
    const auto& schema = Config::schema();
    schema.apply(config, eval_entries_);
    schema.apply(config, cell.overrides);
    schema.apply(config, role_overrides);
    config.total_timesteps = steps;
    return config;
  }

  // Throws if learning_starts >= steps: the runs would never update.
  void check_learning_starts(const CellSpec& cell, std::int64_t learning_starts, std::int64_t steps,
                             const toml::node& steps_node, const std::vector<SettingEntry>& role_overrides,
                             const std::string& role) const {
    if (learning_starts < steps) return;
    std::string where_set = where(steps_node);
    std::string from = "from preset " + cell.preset;
    for (const auto* list : {&cell.overrides, &role_overrides})
      for (const auto& e : *list)
        if (e.key == "learning_starts") {
          where_set = e.value.where;
          from = "from the overrides";
        }
    throw std::invalid_argument(where_set + ": learning_starts = " + std::to_string(learning_starts) + " (" + from +
                                ") >= " + role + "_steps = " + std::to_string(steps) + ": no update would happen in the " +
                                role + " runs of cell " + cell.name + "; lower learning_starts in [cell.overrides] or raise " +
                                role + "_steps");
  }

  // "greedy" and "behaviour" fit every algo; explicit policies are checked
  // against each cell's algo by SourcePolicy::parse.
  void check_z_policy(const std::string& policy, const CellSpec& cell, const toml::node* node) const {
    if (policy == "greedy" || policy == "behaviour") return;
    try {
      SourcePolicy::parse(policy, cell.algo);
    } catch (const std::invalid_argument& e) {
      fail(*node, "z." + std::string(e.what()) + " for cell " + cell.name +
                                "; or use \"greedy\" or \"behaviour\" (the source's training exploration)");
    }
  }

  static void expand_runs(GridConfig& grid) {
    std::vector<std::vector<std::size_t>> source_index(grid.cells.size());
    for (std::size_t c = 0; c < grid.cells.size(); ++c)
      for (std::uint64_t seed : grid.seeds) {
        RunSpec run;
        run.id = grid.cells[c].name + "/source/seed" + std::to_string(seed);
        run.cell = c;
        run.role = RunRole::Source;
        run.method = "source";
        run.seed = seed;
        run.task = grid.cells[c].source_task;
        run.source_run = grid.runs.size();
        source_index[c].push_back(grid.runs.size());
        grid.runs.push_back(std::move(run));
      }
    for (std::size_t c = 0; c < grid.cells.size(); ++c)
      for (std::size_t s = 0; s < grid.seeds.size(); ++s)
        for (const auto& method : grid.cells[c].methods) {
          RunSpec run;
          run.id = grid.cells[c].name + "/" + method + "/seed" + std::to_string(grid.seeds[s]);
          run.cell = c;
          run.role = RunRole::Target;
          run.method = method;
          run.seed = grid.seeds[s];
          run.task = grid.cells[c].target_task;
          run.source_run = source_index[c][s];
          grid.runs.push_back(std::move(run));
        }
  }

  std::string origin_;
  std::vector<SettingEntry> eval_entries_;
  const toml::node* z_policy_node_ = nullptr;
};

}  // namespace

std::vector<const RunSpec*> GridConfig::runs_of(RunRole role) const {
  std::vector<const RunSpec*> out;
  for (const auto& run : runs)
    if (run.role == role) out.push_back(&run);
  return out;
}

GridConfig parse_grid_config(std::string_view text, const std::string& origin) { return Parser(origin).parse(text); }

GridConfig load_grid_config(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument("cannot read grid file " + path.string());
  std::ostringstream text;
  text << in.rdbuf();
  return parse_grid_config(text.str(), path.string());
}

std::string algo_config_toml(const AlgoConfig& config) {
  return std::visit([](const auto& c) { return std::decay_t<decltype(c)>::schema().to_toml(c); }, config);
}

}  // namespace qshape
