// qshape train --task T --algo dqn --preset P --seed S --steps N --out run.h5
// qshape eval run.h5 --episodes K
#include <cmath>
#include <cstdio>
#include <iostream>

#include "commands.hpp"
#include "qshape/dqn.hpp"
#include "qshape/run_file.hpp"
#include "qshape/settings.hpp"
#include "qshape/task.hpp"

namespace qshape::cli {

namespace {

struct TrainOptions {
  std::string task = "acrobot";
  std::string algo = "dqn";
  std::string preset = "paper";
  std::uint64_t seed = 0;
  std::int64_t steps = 0;
  std::string out;
  std::string config_file;
  std::vector<std::string> overrides;
  bool save_replay = false;
  bool quiet = false;
};

void print_progress(const Progress& p) {
  const double rate = p.elapsed_seconds > 0 ? p.steps / p.elapsed_seconds : 0;
  const double eta = rate > 0 ? (p.total_steps - p.steps) / rate : 0;
  std::fprintf(stderr, "steps %lld/%lld  episodes %lld  mean return (last 100) %.1f  %.0f steps/s  ETA %.0f s\n",
               static_cast<long long>(p.steps), static_cast<long long>(p.total_steps),
               static_cast<long long>(p.episodes), p.recent_mean_return, rate, eta);
}

void run_train(const TrainOptions& o) {
  const Task task = task_by_name(o.task);
  if (o.algo != "dqn") throw std::invalid_argument("unknown algo '" + o.algo + "'; known algos: dqn");
  DqnConfig config = dqn_preset(o.preset);
  if (!o.config_file.empty()) DqnConfig::schema().apply(config, read_settings_file(o.config_file));
  for (const auto& text : o.overrides) DqnConfig::schema().apply(config, {parse_setting_override(text)});
  if (o.steps > 0) config.total_timesteps = o.steps;

  std::fprintf(stderr, "qshape train: %s on %s, preset %s, seed %llu, %lld steps\n", o.algo.c_str(), task.name.c_str(),
               o.preset.c_str(), static_cast<unsigned long long>(o.seed),
               static_cast<long long>(config.total_timesteps));
  const DqnRun run = train_dqn(config, task, o.seed, o.quiet ? ProgressFn{} : ProgressFn{print_progress});
  const RunInfo info{task.name, o.algo, "scratch", o.seed, DqnConfig::schema().to_toml(config)};
  write_run_file(o.out, info, run.curves, {{"q_network", &run.agent->q_network()}},
                 o.save_replay ? run.buffer.get() : nullptr);
  const auto final_eval = return_stats(run.curves.evals.back().returns);
  std::printf("%s: %lld steps, %zu episodes, %.1f s (%.0f steps/s); final greedy return %.2f +- %.2f over %zu episodes\n",
              o.out.c_str(), static_cast<long long>(run.curves.steps), run.curves.episodes.size(),
              run.curves.wall_time, run.curves.steps / run.curves.wall_time, final_eval.mean, final_eval.std,
              run.curves.evals.back().returns.size());
}

}  // namespace

void add_train_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train an agent on a task and write a run file (HDF5)");
  auto o = std::make_shared<TrainOptions>();
  cmd->add_option("--task", o->task, "task name")->capture_default_str();
  cmd->add_option("--algo", o->algo, "algorithm: dqn")->capture_default_str();
  cmd->add_option("--preset", o->preset, "settings preset (data/presets/<algo>/<preset>.toml)")->capture_default_str();
  cmd->add_option("--seed", o->seed, "seed of the run")->capture_default_str();
  cmd->add_option("--steps", o->steps, "environment steps (overrides total_timesteps)")->check(CLI::PositiveNumber);
  cmd->add_option("--out", o->out, "run file to write")->required();
  cmd->add_option("--config", o->config_file, "TOML file of settings applied over the preset")->check(CLI::ExistingFile);
  cmd->add_option("--set", o->overrides, "override one setting: key=value (repeatable)");
  cmd->add_flag("--save-replay", o->save_replay, "store the replay buffer in the run file");
  cmd->add_flag("--quiet", o->quiet, "no progress lines");
  cmd->callback([o] { run_train(*o); });
}

void add_eval_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Greedy evaluation of a run file's model");
  auto path = std::make_shared<std::string>();
  auto episodes = std::make_shared<std::int64_t>(100);
  auto seed = std::make_shared<std::uint64_t>(1'000'003);
  cmd->add_option("run", *path, "run file written by qshape train")->required();
  cmd->add_option("--episodes", *episodes, "episodes, run as one batch")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--seed", *seed, "seed of the evaluation batch")->capture_default_str();
  cmd->callback([=] {
    const LoadedModel model = load_run_model(*path, "q_network");
    const Task task = task_by_name(model.info.task);
    const auto returns = evaluate_dqn(model.net, task, *episodes, *seed);
    const auto s = return_stats(returns);
    std::printf("%s (%s on %s, seed %llu): %lld greedy episodes: mean %.2f std %.2f min %.2f max %.2f\n",
                path->c_str(), model.info.algo.c_str(), task.name.c_str(),
                static_cast<unsigned long long>(model.info.seed), static_cast<long long>(*episodes), s.mean, s.std,
                s.min, s.max);
  });
}

}  // namespace qshape::cli
