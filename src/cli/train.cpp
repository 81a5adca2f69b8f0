// qshape train --task T --algo dqn|td3|ddpg --preset P --seed S --steps N --out run.h5
//              [--method M --source SOURCE.h5 --z Z.h5] [--json FILE]
// qshape eval run.h5 --episodes K [--json FILE]
#include <algorithm>
#include <array>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>

#include "commands.hpp"
#include "conventions.hpp"
#include "exit_codes.hpp"
#include "json.hpp"
#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/experiment/progress.hpp"
#include "qshape/experiment/resources.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/train_checkpoint.hpp"
#include "qshape/core/settings.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/core/text.hpp"
#include "qshape/transfer/transfer.hpp"
#include "qshape/io/z_file.hpp"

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
  std::string direct_optimizer;    // --direct-optimizer, over the label's
  std::string source;  // source run file, for every method but scratch
  std::string z;       // Z file, for the shaping methods
  std::string config_file;
  std::vector<std::string> task_files;  // user-defined tasks (task.hpp, "task files")
  std::vector<std::string> overrides;
  bool save_replay = false;
  bool quiet = false;
  bool force = false;
  std::int64_t checkpoint_every = 0;  // steps between checkpoints (0: only on a stop signal)
  bool resume = false;
  std::string json;  // --json FILE ("-": stdout)
};

// Progress of a training run on stderr: on a terminal a bar redrawn in
// place, else a line at every tenth of the steps (and at least once a
// minute). The ETA is the work left (steps and updates) at the rates the
// work so far went: steps before learning_starts are quick, updates are not.
class TrainProgress {
 public:
  TrainProgress(std::int64_t total_steps, double total_updates)
      : total_steps_(total_steps), total_updates_(total_updates), terminal_(stderr_is_terminal()) {}
  TrainProgress(const TrainProgress&) = delete;
  TrainProgress& operator=(const TrainProgress&) = delete;
  ~TrainProgress() {
    if (drawn_) std::fputc('\n', stderr);  // an error message then starts a line of its own
  }

  void operator()(const Progress& p) {
    if (ended_) return;
    rate_.add({static_cast<double>(p.steps - last_.steps), static_cast<double>(p.updates - last_.updates)},
              p.elapsed_seconds - last_.elapsed_seconds);
    last_ = p;
    const double fraction = total_steps_ > 0 ? static_cast<double>(p.steps) / static_cast<double>(total_steps_) : 1;
    ended_ = p.steps >= total_steps_;
    const RunWork left{static_cast<double>(total_steps_ - p.steps),
                       std::max(0.0, total_updates_ - static_cast<double>(p.updates))};
    const double eta = ended_ ? 0 : rate_.known() ? rate_.seconds(left) : -1;
    const double steps_per_second = p.elapsed_seconds > 0 ? static_cast<double>(p.steps) / p.elapsed_seconds : 0;
    char text[256];
    // What matters most first: a narrow terminal cuts the end off.
    std::snprintf(text, sizeof text, "%3.0f%%  %s/%s steps  %s steps/s  %s %s  %lld episodes  mean return (last 100) %.1f",
                  100 * fraction, format_count(static_cast<double>(p.steps)).c_str(),
                  format_count(static_cast<double>(total_steps_)).c_str(), format_count(steps_per_second).c_str(),
                  ended_ ? "took" : "ETA", format_duration(ended_ ? p.elapsed_seconds : eta).c_str(),
                  static_cast<long long>(p.episodes), p.recent_mean_return);
    if (terminal_) {
      const std::string line = fit_terminal(progress_bar(fraction, 20) + " " + text);
      std::fprintf(stderr, "\r%s\033[K%s", line.c_str(), ended_ ? "\n" : "");
      drawn_ = !ended_;
    } else if (ended_ || fraction >= next_line_ || p.elapsed_seconds - last_line_ >= 60) {
      std::fprintf(stderr, "train %s\n", text);
      next_line_ = std::floor(fraction * 10 + 1) / 10;
      last_line_ = p.elapsed_seconds;
    }
    std::fflush(stderr);
  }

 private:
  std::int64_t total_steps_;
  double total_updates_;
  bool terminal_;
  bool drawn_ = false, ended_ = false;
  Progress last_{0, 0, 0, 0, 0, 0};
  WorkRate rate_;
  double next_line_ = 0.1, last_line_ = 0;
};

// The preset, then the --config file, then the --set overrides, then --steps.
template <class Config>
Config configure(Config config, const TrainOptions& o) {
  if (!o.config_file.empty()) Config::schema().apply(config, read_settings_file(o.config_file));
  for (const auto& text : o.overrides) Config::schema().apply(config, {parse_setting_override(text)});
  if (o.steps > 0) config.total_timesteps = o.steps;
  return config;
}

void print_start(const TrainOptions& o, const Task& task, std::int64_t total_timesteps) {
  if (o.quiet) return;
  std::fprintf(stderr, "qshape train: %s on %s, method %s, preset %s, seed %llu, %lld steps\n", o.algo.c_str(),
               task.name.c_str(), o.method.c_str(), o.preset.c_str(), static_cast<unsigned long long>(o.seed),
               static_cast<long long>(total_timesteps));
}

// The method's label: --method with --potential, --terminal-potential and --direct-optimizer applied.
std::string method_label(const TrainOptions& o) {
  MethodSpec spec = parse_method(o.method);
  if ((!o.potential.empty() || !o.terminal_potential.empty()) && !spec.uses_shaping())
    throw UsageError("--potential and --terminal-potential apply to shaping methods, not " + o.method);
  if (!o.direct_optimizer.empty() && !spec.uses_source_weights())
    throw UsageError("--direct-optimizer applies to direct and direct+shaping, not " + o.method);
  if (!o.potential.empty()) spec.potential = potential_by_name(o.potential);
  if (!o.terminal_potential.empty()) spec.terminal = terminal_potential_by_name(o.terminal_potential);
  if (!o.direct_optimizer.empty())
    spec.optimizer = o.direct_optimizer == "carry" ? DirectOptimizer::Carry : DirectOptimizer::Fresh;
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
  if (!o.source.empty()) source = load_source_model(o.source);
  if (!o.z.empty()) z = load_z_file(o.z);
  return make_transfer(o.method, learner, task, source ? &*source : nullptr, z ? &*z : nullptr, o.seed);
}

RunInfo run_info(const TrainOptions& o, const Task& task, const Transfer& transfer, std::string config_toml) {
  return {task.name,
          algo_by_name(o.algo),
          o.method,
          o.seed,
          std::move(config_toml),
          transfer.source_model,
          transfer.source_hash,
          parse_method(o.method).uses_shaping() ? o.z : std::string()};
}

// The summary line (unless --quiet or --json -) and the JSON (schema: docs/cli.md).
void print_summary(const TrainOptions& o, const Task& task, const TrainCurves& curves, JsonOutput& json) {
  const auto& final_eval = curves.evals.back();
  const auto stats = return_stats(final_eval.returns);
  const double rate = curves.wall_time > 0 ? curves.steps / curves.wall_time : 0;
  if (!o.quiet && !json.to_stdout())
    std::printf("%s: %lld steps, %zu episodes, %.1f s (%.0f steps/s); final greedy return %.2f +- %.2f over %zu "
                "episodes\n",
                o.out.c_str(), static_cast<long long>(curves.steps), curves.episodes.size(), curves.wall_time, rate,
                stats.mean, stats.std, final_eval.returns.size());
  if (!json.active()) return;
  JsonWriter j(json.stream());
  j.begin_object()
      .field("command", "train")
      .field("out", o.out)
      .field("task", task.name)
      .field("algo", o.algo)
      .field("method", o.method)
      .field("preset", o.preset)
      .field("seed", o.seed)
      .field("steps", curves.steps)
      .field("updates", curves.updates)
      .field("episodes", curves.episodes.size())
      .field("wall_time", curves.wall_time)
      .field("steps_per_second", rate);
  j.key("final_eval")
      .begin_object()
      .field("step", final_eval.step)
      .field("episodes", final_eval.returns.size())
      .field("mean", stats.mean)
      .field("std", stats.std)
      .field("min", stats.min)
      .field("max", stats.max)
      .end_object();
  j.key("evals").begin_array();
  for (const auto& e : curves.evals) j.begin_object().field("step", e.step).field("mean", e.mean()).end_object();
  j.end_array().end_object().finish();
}

// The first of SIGINT, SIGTERM and SIGHUP that came while a run trained (0: none).
volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void request_stop(int signal_number) { g_stop_signal = signal_number; }

// While alive, a stop signal asks the training loop to checkpoint and stop
// at the end of its phase; a second one acts as it did before (SA_RESETHAND).
class StopSignals {
 public:
  StopSignals() {
    struct sigaction action {};
    action.sa_handler = request_stop;
    action.sa_flags = SA_RESETHAND;
    sigemptyset(&action.sa_mask);
    for (std::size_t k = 0; k < kSignals.size(); ++k) sigaction(kSignals[k], &action, &previous_[k]);
  }
  ~StopSignals() {
    for (std::size_t k = 0; k < kSignals.size(); ++k) sigaction(kSignals[k], &previous_[k], nullptr);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  static constexpr std::array<int, 3> kSignals{SIGINT, SIGTERM, SIGHUP};
  std::array<struct sigaction, 3> previous_{};
};

const char* signal_name(int signal_number) {
  switch (signal_number) {
    case SIGINT: return "SIGINT";
    case SIGTERM: return "SIGTERM";
    case SIGHUP: return "SIGHUP";
  }
  return "a signal";
}

// A run's checkpoints: <out>.checkpoint.h5, written at the end of a training
// phase every --checkpoint-every steps and when a stop signal came, read by
// --resume, removed once the run file is written.
class TrainCheckpoints {
 public:
  TrainCheckpoints(const TrainOptions& o, std::string identity)
      : path_(o.out + ".checkpoint.h5"), identity_(std::move(identity)), every_(o.checkpoint_every) {
    std::error_code ignored;
    const bool exists = std::filesystem::exists(path_, ignored);
    if (o.resume) {
      if (!exists) throw UsageError("--resume: there is no checkpoint " + path_ + " to resume from");
      checkpoint_ = read_train_checkpoint(path_);
      check_identity();
      control_.resume = &checkpoint_.state;
      control_.resume_buffer = std::move(checkpoint_.buffer);
      control_.resume_from = path_;
      next_ = checkpoint_.step + every_;
      if (!o.quiet)
        std::fprintf(stderr, "qshape train: resuming from %s at step %lld\n", path_.c_str(),
                     static_cast<long long>(checkpoint_.step));
    } else if (exists && !o.force) {
      throw UsageError(path_ + " holds the checkpoint of an interrupted run: add --resume to continue it, or --force "
                               "to start over");
    } else {
      next_ = every_;
    }
    control_.at_phase_end = [this](std::int64_t step, const std::function<StateArchive()>& snapshot,
                                   const ReplayBuffer& buffer) {
      const int signal_number = g_stop_signal;
      if (signal_number == 0 && (every_ == 0 || step < next_)) return true;
      write_train_checkpoint(path_, identity_, step, snapshot(), buffer);
      while (every_ > 0 && next_ <= step) next_ += every_;
      stopped_at_ = step;
      return signal_number == 0;
    };
  }

  TrainControl& control() { return control_; }

  // After the run file is written: the checkpoint has served.
  void finished() const {
    std::error_code ignored;
    std::filesystem::remove(path_, ignored);
  }

  // A run a stop signal ended: says where its state is and exits 128 + the signal's number.
  [[noreturn]] void stopped() const {
    const int signal_number = g_stop_signal;
    std::fprintf(stderr, "qshape train: stopped by %s at step %lld; its state is in %s: run the same command with "
                         "--resume to continue\n",
                 signal_name(signal_number), static_cast<long long>(stopped_at_), path_.c_str());
    throw ExitCode{exit_code::interrupted(signal_number)};
  }

 private:
  // The first line in which the checkpoint's run and this command differ.
  void check_identity() const {
    std::istringstream saved(checkpoint_.identity), now(identity_);
    std::string a, b;
    while (true) {
      const bool more_a = static_cast<bool>(std::getline(saved, a)), more_b = static_cast<bool>(std::getline(now, b));
      if (!more_a && !more_b) return;
      if (a != b || more_a != more_b)
        throw std::runtime_error("--resume: " + path_ + " is the checkpoint of another run: it has '" + a +
                                 "' where this command has '" + b + "'");
    }
  }

  std::string path_;
  std::string identity_;
  std::int64_t every_;
  std::int64_t next_ = 0;
  std::int64_t stopped_at_ = 0;
  TrainCheckpoint checkpoint_;
  TrainControl control_;
};

// What a checkpoint belongs to: everything that decides the run, one item a line.
std::string run_identity(const TrainOptions& o, const Task& task, const Transfer& transfer,
                         const std::string& config_toml) {
  return "task " + task.name + "\nalgo " + o.algo + "\nmethod " + o.method + "\nseed " + std::to_string(o.seed) +
         "\nsource " + transfer.source_hash + "\nz " + o.z + "\n" + config_toml;
}

// Progress lines or bar unless --quiet; `bar` lives as long as the training.
ProgressFn progress_of(const TrainOptions& o, std::optional<TrainProgress>& bar) {
  if (o.quiet) return {};
  return [&bar](const Progress& p) { (*bar)(p); };
}

// Refuses a run whose replay buffer, networks and Z would not fit in the
// memory left, before the source and Z are read and anything is allocated.
void check_train_memory(const AlgoConfig& config, const TrainOptions& o, const Task& task) {
  std::uint64_t inputs = 0;  // the source and Z as read, and the potential's copy of Z
  if (!o.source.empty()) inputs += input_file_bytes(o.source);
  if (!o.z.empty()) inputs += 2 * input_file_bytes(o.z);
  check_memory(estimate_training_bytes(config, task, parse_method(o.method).uses_shaping(), inputs),
               "qshape train: this run (replay buffer, networks, Z)", "lower buffer_size, e.g. --set buffer_size=100000");
}

void train_dqn_run(const TrainOptions& o, const Task& task) {
  const DqnConfig config = configure(dqn_preset(o.preset), o);
  check_train_memory(config, o, task);
  Transfer transfer = prepare_transfer(o, task, target_learner(config));
  JsonOutput json(o.json);
  print_start(o, task, config.total_timesteps);
  std::optional<TrainProgress> bar;
  bar.emplace(config.total_timesteps, planned_work(AlgoConfig(config), 1).updates);
  const RunInfo info = run_info(o, task, transfer, DqnConfig::schema().to_toml(config));
  TrainCheckpoints checkpoints(o, run_identity(o, task, transfer, info.config_toml));
  const StopSignals stop_signals;
  const DqnRun run = train_dqn(config, task, o.seed, progress_of(o, bar), &transfer, &checkpoints.control());
  bar.reset();
  if (run.stopped) checkpoints.stopped();
  write_run_file(o.out, info, task, run.curves, {{"q_network", &run.agent->q_network()}},
                 o.save_replay ? run.buffer.get() : nullptr, {run.agent->optimizer().state()});
  checkpoints.finished();
  print_summary(o, task, run.curves, json);
}

// The run file stores /model/actor and /model/critic_<i> (i < num_critics).
void train_actor_critic_run(const TrainOptions& o, const Task& task) {
  const ActorCriticConfig config = configure(actor_critic_preset(o.algo, o.preset), o);
  if (config.algo != o.algo)
    throw std::invalid_argument("setting algo = \"" + config.algo + "\" contradicts --algo " + o.algo);
  check_train_memory(config, o, task);
  Transfer transfer = prepare_transfer(o, task, target_learner(config));
  JsonOutput json(o.json);
  print_start(o, task, config.total_timesteps);
  std::optional<TrainProgress> bar;
  bar.emplace(config.total_timesteps, planned_work(AlgoConfig(config), PendulumParams{}.time_limit).updates);
  const RunInfo info = run_info(o, task, transfer, ActorCriticConfig::schema().to_toml(config));
  TrainCheckpoints checkpoints(o, run_identity(o, task, transfer, info.config_toml));
  const StopSignals stop_signals;
  const ActorCriticRun run =
      train_actor_critic(config, task, o.seed, progress_of(o, bar), &transfer, &checkpoints.control());
  bar.reset();
  if (run.stopped) checkpoints.stopped();
  std::vector<std::string> names{"actor"};
  for (std::size_t i = 0; i < run.agent->num_critics(); ++i) names.push_back("critic_" + std::to_string(i));
  std::vector<std::pair<std::string, const Mlp<float>*>> networks{{names[0], &run.agent->actor()}};
  std::vector<AdamState<float>> optimizers{run.agent->actor_optimizer().state()};
  for (std::size_t i = 0; i < run.agent->num_critics(); ++i) {
    networks.push_back({names[i + 1], &run.agent->critic(i)});
    optimizers.push_back(run.agent->critic_optimizer(i).state());
  }
  write_run_file(o.out, info, task, run.curves, networks, o.save_replay ? run.buffer.get() : nullptr, optimizers);
  checkpoints.finished();
  print_summary(o, task, run.curves, json);
}

// Names on the command line that the registries do not know are usage
// errors; the task's list includes the --tasks files' tasks.
void run_train(TrainOptions o) {
  o.method = method_label(o);
  const std::vector<Task> user_tasks = read_task_files(o.task_files);
  std::vector<std::string> tasks = task_names();
  for (const auto& t : user_tasks) tasks.push_back(t.name);
  if (std::find(tasks.begin(), tasks.end(), o.task) == tasks.end()) throw UsageError(unknown_name("task", o.task, tasks));
  const auto presets = preset_names(o.algo);
  if (std::find(presets.begin(), presets.end(), o.preset) == presets.end())
    throw UsageError(unknown_name(o.algo + " preset", o.preset, presets));
  const Task task = find_task(o.task, user_tasks);
  std::vector<std::string> inputs{o.source, o.z, o.config_file};
  inputs.insert(inputs.end(), o.task_files.begin(), o.task_files.end());
  check_output("--out", o.out, inputs, o.force);
  if (algo_traits(algo_by_name(o.algo)).discrete)
    train_dqn_run(o, task);
  else
    train_actor_critic_run(o, task);  // td3 or ddpg: --algo is checked against algo_names()
}

// The algo attribute of a run file ("" if it has none; load_run_model then
// reports what is wrong with the file).
std::string run_file_algo(const std::string& path) {
  const auto root = h5::File::open(path).root();
  return root.has_attr("algo") ? root.attr_string("algo") : std::string();
}

}  // namespace

void add_train_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train an agent on a task and write a run file (HDF5)");
  auto o = std::make_shared<TrainOptions>();
  cmd->add_option("--task", o->task, "task: " + joined(task_names()) + ", or one of a --tasks file")
      ->capture_default_str();
  cmd->add_option("--algo", o->algo, "algorithm: " + joined(algo_names()))
      ->check(one_of("algo", algo_names()))
      ->capture_default_str();
  cmd->add_option("--preset", o->preset, "settings preset (data/presets/<algo>/<preset>.toml): " + presets_by_algo())
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "seed of the run, 0 to 2^64 - 1")
      ->transform(integer_in(0, kUint64Max))
      ->capture_default_str();
  cmd->add_option("--steps", o->steps, "environment steps, e.g. 100000, 100k or 1e5 (overrides total_timesteps)")
      ->transform(integer_in(1, kInt64Max));
  cmd->add_option("--out", o->out, "run file to write")->required();
  cmd->add_option("--method", o->method,
                  "method label: " + joined(method_names()) + ", with options, e.g. shaping:shuffled:keep")
      ->check([](const std::string& label) {
        const std::string base = label.substr(0, label.find(':'));
        const auto& names = method_names();
        if (std::find(names.begin(), names.end(), base) == names.end()) return unknown_name("method", base, names);
        try {
          parse_method(label);
          return std::string();
        } catch (const std::invalid_argument& e) {
          return std::string(e.what());
        }
      })
      ->capture_default_str();
  cmd->add_option("--potential", o->potential, "shaping potential: " + joined(potential_names()) + " (default z)")
      ->check(one_of("potential", potential_names()));
  cmd->add_option("--terminal-potential", o->terminal_potential, "Phi at a terminal state: zero (default) or keep")
      ->check(one_of("terminal potential", {"zero", "keep"}));
  cmd->add_option("--direct-optimizer", o->direct_optimizer,
                  "Adam state a direct method starts with: fresh (default) or carry (the source's)")
      ->check(one_of("direct optimizer", {"fresh", "carry"}));
  cmd->add_option("--source", o->source, "source run file (methods direct, shaping, direct+shaping)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--z", o->z, "Z file sampled from the source (qshape sample-z; shaping methods)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--tasks", o->task_files, "TOML file of user-defined tasks (data/tasks/example.toml; repeatable)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--config", o->config_file, "TOML file of settings applied over the preset")->check(CLI::ExistingFile);
  cmd->add_option("--set", o->overrides, "override one setting: key=value (repeatable)");
  cmd->add_flag("--save-replay", o->save_replay, "store the replay buffer in the run file");
  cmd->add_flag("--quiet", o->quiet, "print nothing but errors");
  cmd->add_flag("--force", o->force, "replace an existing --out file (or start over beside a checkpoint)");
  cmd->add_option("--checkpoint-every", o->checkpoint_every,
                  "save the run's state to OUT.checkpoint.h5 every N steps (it is also saved on SIGINT, SIGTERM "
                  "and SIGHUP, which then stop the run)")
      ->transform(integer_in(0, kInt64Max));
  cmd->add_flag("--resume", o->resume, "continue the run from OUT.checkpoint.h5 (the same command otherwise)");
  cmd->add_option("--json", o->json, "also write the outcome as JSON to FILE ('-': stdout, in place of the summary "
                                     "line; schema: docs/cli.md)");
  cmd->callback([o] { run_train(*o); });
}

// The most episodes of one evaluation: they run as one batch, and a million
// environments already hold about 100 MB of columns.
constexpr std::int64_t kMaxEvalEpisodes = 1'000'000;

void add_eval_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Greedy evaluation of a run file's model");
  auto path = std::make_shared<std::string>();
  auto episodes = std::make_shared<std::int64_t>(100);
  auto seed = std::make_shared<std::uint64_t>(1'000'003);
  auto json_path = std::make_shared<std::string>();
  cmd->add_option("run", *path, "run file written by qshape train")->required();
  cmd->add_option("--episodes", *episodes, "episodes, run as one batch")
      ->transform(integer_in(1, kMaxEvalEpisodes))
      ->capture_default_str();
  cmd->add_option("--seed", *seed, "seed of the evaluation batch")
      ->transform(integer_in(0, kUint64Max))
      ->capture_default_str();
  cmd->add_option("--json", *json_path, "also write the outcome as JSON to FILE ('-': stdout, in place of the text "
                                        "line; schema: docs/cli.md)");
  cmd->callback([=] {
    JsonOutput json(*json_path);
    // DQN runs act greedily with /model/q_network, actor-critic runs with
    // /model/actor (no exploration noise).
    const std::string algo = run_file_algo(*path);
    const auto& known = algo_names();
    const bool actor_critic =
        std::find(known.begin(), known.end(), algo) != known.end() && !algo_traits(algo_by_name(algo)).discrete;
    const LoadedModel model = load_run_model(*path, actor_critic ? "actor" : "q_network");
    const Task& task = model.task;  // stored in the run file, so user tasks need no task file here
    const std::vector<Eigen::Index>& sizes = model.net.sizes();
    check_memory(estimate_batch_bytes(*episodes, {sizes.begin(), sizes.end()}, task.obs_dim()),
                 "qshape eval: " + std::to_string(*episodes) + " episodes as one batch", "lower --episodes");
    const auto returns = actor_critic ? evaluate_actor(model.net, task, *episodes, *seed)
                                      : evaluate_dqn(model.net, task, *episodes, *seed);
    const auto s = return_stats(returns);
    if (!json.to_stdout())
      std::printf("%s (%s on %s, seed %llu): %lld greedy episodes: mean %.2f std %.2f min %.2f max %.2f\n",
                  path->c_str(), algo_name(model.info.algo).c_str(), task.name.c_str(),
                  static_cast<unsigned long long>(model.info.seed), static_cast<long long>(*episodes), s.mean, s.std,
                  s.min, s.max);
    if (!json.active()) return;
    JsonWriter j(json.stream());
    j.begin_object()
        .field("command", "eval")
        .field("run", *path)
        .field("algo", algo_name(model.info.algo))
        .field("task", task.name)
        .field("run_seed", model.info.seed)
        .field("seed", *seed)
        .field("episodes", *episodes)
        .field("mean", s.mean)
        .field("std", s.std)
        .field("min", s.min)
        .field("max", s.max)
        .field("returns", returns)
        .end_object()
        .finish();
  });
}

}  // namespace qshape::cli
