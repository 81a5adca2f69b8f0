// qshape train --task T --algo dqn|td3|ddpg --preset P --seed S --steps N --out run.h5
//              [--method M --source SOURCE.h5 --z Z.h5]
// qshape eval run.h5 --episodes K
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <limits>
#include <optional>

#include "commands.hpp"
#include "qshape/actor_critic.hpp"
#include "qshape/dqn.hpp"
#include "qshape/run_file.hpp"
#include "qshape/settings.hpp"
#include "qshape/task.hpp"
#include "qshape/text.hpp"
#include "qshape/transfer.hpp"
#include "qshape/z_file.hpp"

namespace qshape::cli {

namespace {

struct TrainOptions {
  std::string task = "acrobot";
  std::string algo = "dqn";
  std::string preset = "paper";
  std::uint64_t seed = 0;
  std::int64_t steps = 0;
  std::string out;
  std::string method = "scratch";  // a method label (method.hpp)
  std::string potential;           // --potential, over the label's
  std::string terminal_potential;  // --terminal-potential, over the label's
  std::string source;  // source run file, for every method but scratch
  std::string z;       // Z file, for the shaping methods
  std::string config_file;
  std::vector<std::string> task_files;  // user-defined tasks (task.hpp, "task files")
  std::vector<std::string> overrides;
  bool save_replay = false;
  bool quiet = false;
  bool force = false;
};

void print_progress(const Progress& p) {
  const double rate = p.elapsed_seconds > 0 ? p.steps / p.elapsed_seconds : 0;
  const double eta = rate > 0 ? (p.total_steps - p.steps) / rate : 0;
  std::fprintf(stderr, "steps %lld/%lld  episodes %lld  mean return (last 100) %.1f  %.0f steps/s  ETA %.0f s\n",
               static_cast<long long>(p.steps), static_cast<long long>(p.total_steps),
               static_cast<long long>(p.episodes), p.recent_mean_return, rate, eta);
}

// The preset, then the --config file, then the --set overrides, then --steps.
template <class Config>
Config configure(Config config, const TrainOptions& o) {
  if (!o.config_file.empty()) Config::schema().apply(config, read_settings_file(o.config_file));
  for (const auto& text : o.overrides) Config::schema().apply(config, {parse_setting_override(text)});
  if (o.steps > 0) config.total_timesteps = o.steps;
  return config;
}

void print_start(const TrainOptions& o, const Task& task, std::int64_t total_timesteps) {
  std::fprintf(stderr, "qshape train: %s on %s, method %s, preset %s, seed %llu, %lld steps\n", o.algo.c_str(),
               task.name.c_str(), o.method.c_str(), o.preset.c_str(), static_cast<unsigned long long>(o.seed),
               static_cast<long long>(total_timesteps));
}

// The method's label: --method with --potential and --terminal-potential applied.
std::string method_label(const TrainOptions& o) {
  MethodSpec spec = parse_method(o.method);
  if ((!o.potential.empty() || !o.terminal_potential.empty()) && !spec.uses_shaping())
    throw std::invalid_argument("--potential and --terminal-potential apply to shaping methods, not " + o.method);
  if (!o.potential.empty()) spec.potential = potential_by_name(o.potential);
  if (!o.terminal_potential.empty()) spec.terminal = terminal_potential_by_name(o.terminal_potential);
  return spec.label();
}

// The method's inputs: the source model and Z, checked against each other
// and against the target before any training.
Transfer prepare_transfer(const TrainOptions& o, const Task& task, const TargetLearner& learner) {
  const MethodSpec spec = parse_method(o.method);
  if (spec.method == Method::Scratch && (!o.source.empty() || !o.z.empty()))
    throw std::invalid_argument("method scratch takes no --source or --z");
  if (!spec.uses_shaping() && !o.z.empty())
    throw std::invalid_argument("method " + o.method + " does not shape rewards; --z is only for shaping methods");
  if (spec.uses_shaping() && spec.potential == PotentialKind::SourceValue && !o.z.empty())
    throw std::invalid_argument("method " + o.method + " uses no Z; drop --z");
  std::optional<SourceModel> source;
  std::optional<ZSet> z;
  if (!o.source.empty()) source = SourceModel::load(o.source);
  if (!o.z.empty()) z = load_z_file(o.z);
  return make_transfer(o.method, learner, task, source ? &*source : nullptr, z ? &*z : nullptr, o.seed);
}

RunInfo run_info(const TrainOptions& o, const Task& task, const Transfer& transfer, std::string config_toml) {
  return {task.name, o.algo, o.method, o.seed, std::move(config_toml), transfer.source_model, transfer.source_hash,
          parse_method(o.method).uses_shaping() ? o.z : std::string()};
}

void print_summary(const std::string& out, const TrainCurves& curves) {
  const auto final_eval = return_stats(curves.evals.back().returns);
  std::printf("%s: %lld steps, %zu episodes, %.1f s (%.0f steps/s); final greedy return %.2f +- %.2f over %zu episodes\n",
              out.c_str(), static_cast<long long>(curves.steps), curves.episodes.size(), curves.wall_time,
              curves.steps / curves.wall_time, final_eval.mean, final_eval.std, curves.evals.back().returns.size());
}

void train_dqn_run(const TrainOptions& o, const Task& task) {
  const DqnConfig config = configure(dqn_preset(o.preset), o);
  Transfer transfer = prepare_transfer(o, task, target_learner(config));
  print_start(o, task, config.total_timesteps);
  const DqnRun run =
      train_dqn(config, task, o.seed, o.quiet ? ProgressFn{} : ProgressFn{print_progress}, &transfer);
  const RunInfo info = run_info(o, task, transfer, DqnConfig::schema().to_toml(config));
  write_run_file(o.out, info, task, run.curves, {{"q_network", &run.agent->q_network()}},
                 o.save_replay ? run.buffer.get() : nullptr);
  print_summary(o.out, run.curves);
}

// The run file stores /model/actor and /model/critic_<i> (i < num_critics).
void train_actor_critic_run(const TrainOptions& o, const Task& task) {
  const ActorCriticConfig config = configure(actor_critic_preset(o.algo, o.preset), o);
  if (config.algo != o.algo)
    throw std::invalid_argument("setting algo = \"" + config.algo + "\" contradicts --algo " + o.algo);
  Transfer transfer = prepare_transfer(o, task, target_learner(config));
  print_start(o, task, config.total_timesteps);
  const ActorCriticRun run =
      train_actor_critic(config, task, o.seed, o.quiet ? ProgressFn{} : ProgressFn{print_progress}, &transfer);
  const RunInfo info = run_info(o, task, transfer, ActorCriticConfig::schema().to_toml(config));
  std::vector<std::string> names{"actor"};
  for (std::size_t i = 0; i < run.agent->num_critics(); ++i) names.push_back("critic_" + std::to_string(i));
  std::vector<std::pair<std::string, const Mlp<float>*>> networks{{names[0], &run.agent->actor()}};
  for (std::size_t i = 0; i < run.agent->num_critics(); ++i) networks.push_back({names[i + 1], &run.agent->critic(i)});
  write_run_file(o.out, info, task, run.curves, networks, o.save_replay ? run.buffer.get() : nullptr);
  print_summary(o.out, run.curves);
}

void run_train(TrainOptions o) {
  o.method = method_label(o);
  const Task task = find_task(o.task, read_user_tasks(o.task_files));
  std::vector<std::string> inputs{o.source, o.z, o.config_file};
  inputs.insert(inputs.end(), o.task_files.begin(), o.task_files.end());
  check_output("--out", o.out, inputs, o.force);
  if (o.algo == "dqn")
    train_dqn_run(o, task);
  else if (o.algo == "td3" || o.algo == "ddpg")
    train_actor_critic_run(o, task);
  else
    throw std::invalid_argument("unknown algo '" + o.algo + "'; known algos: dqn, td3, ddpg");
}

// The algo attribute of a run file ("" if it has none; load_run_model then
// reports what is wrong with the file).
std::string run_file_algo(const std::string& path) {
  const auto root = h5::File::open(path).root();
  return root.has_attr("algo") ? root.attr_string("algo") : std::string();
}

// A positive int64 (CLI::PositiveNumber would print its range as doubles).
const CLI::Range kPositive(std::int64_t{1}, std::numeric_limits<std::int64_t>::max());

}  // namespace

void add_train_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train an agent on a task and write a run file (HDF5)");
  auto o = std::make_shared<TrainOptions>();
  cmd->add_option("--task", o->task, "task name")->capture_default_str();
  cmd->add_option("--algo", o->algo, "algorithm: dqn, td3 or ddpg")->capture_default_str();
  cmd->add_option("--preset", o->preset, "settings preset (data/presets/<algo>/<preset>.toml)")->capture_default_str();
  cmd->add_option("--seed", o->seed, "seed of the run")->capture_default_str();
  cmd->add_option("--steps", o->steps, "environment steps (overrides total_timesteps)")->check(kPositive);
  cmd->add_option("--out", o->out, "run file to write")->required();
  cmd->add_option("--method", o->method,
                  "method label: " + joined(method_names()) + ", with options, e.g. shaping:shuffled:keep")
      ->capture_default_str();
  cmd->add_option("--potential", o->potential, "shaping potential: " + joined(potential_names()) + " (default z)");
  cmd->add_option("--terminal-potential", o->terminal_potential,
                  "Phi at a terminal state: zero (default) or keep");
  cmd->add_option("--source", o->source, "source run file (methods direct, shaping, direct+shaping)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--z", o->z, "Z file sampled from the source (qshape sample-z; shaping methods)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--tasks", o->task_files, "TOML file of user-defined tasks (data/tasks/example.toml; repeatable)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--config", o->config_file, "TOML file of settings applied over the preset")->check(CLI::ExistingFile);
  cmd->add_option("--set", o->overrides, "override one setting: key=value (repeatable)");
  cmd->add_flag("--save-replay", o->save_replay, "store the replay buffer in the run file");
  cmd->add_flag("--quiet", o->quiet, "no progress lines");
  cmd->add_flag("--force", o->force, "replace an existing --out file");
  cmd->callback([o] { run_train(*o); });
}

void add_eval_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Greedy evaluation of a run file's model");
  auto path = std::make_shared<std::string>();
  auto episodes = std::make_shared<std::int64_t>(100);
  auto seed = std::make_shared<std::uint64_t>(1'000'003);
  cmd->add_option("run", *path, "run file written by qshape train")->required();
  cmd->add_option("--episodes", *episodes, "episodes, run as one batch")->check(kPositive)->capture_default_str();
  cmd->add_option("--seed", *seed, "seed of the evaluation batch")->capture_default_str();
  cmd->callback([=] {
    // DQN runs act greedily with /model/q_network, actor-critic runs with
    // /model/actor (no exploration noise).
    const bool actor_critic = run_file_algo(*path) == "td3" || run_file_algo(*path) == "ddpg";
    const LoadedModel model = load_run_model(*path, actor_critic ? "actor" : "q_network");
    const Task& task = model.task;  // stored in the run file, so user tasks need no task file here
    const auto returns = actor_critic ? evaluate_actor(model.net, task, *episodes, *seed)
                                      : evaluate_dqn(model.net, task, *episodes, *seed);
    const auto s = return_stats(returns);
    std::printf("%s (%s on %s, seed %llu): %lld greedy episodes: mean %.2f std %.2f min %.2f max %.2f\n",
                path->c_str(), model.info.algo.c_str(), task.name.c_str(),
                static_cast<unsigned long long>(model.info.seed), static_cast<long long>(*episodes), s.mean, s.std,
                s.min, s.max);
  });
}

}  // namespace qshape::cli
