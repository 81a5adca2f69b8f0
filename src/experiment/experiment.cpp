#include "qshape/experiment/experiment.hpp"

#include <omp.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>

#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/experiment/experiment_checkpoint.hpp"
#include "qshape/experiment/resources.hpp"
#include "qshape/agents/replay_buffer.hpp"
#include "qshape/transfer/transfer.hpp"

namespace qshape {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

// The grid's Z policy in sample_z's terms: "behaviour" is the exploration the
// source trained with at the end of its run (DQN: epsilon-greedy with
// exploration_final_eps; DDPG/TD3: Gaussian noise of action_noise_std, or
// greedy if the source had no action noise).
std::string z_policy(const std::string& grid_policy, const AlgoConfig& config) {
  if (grid_policy != "behaviour") return grid_policy;
  if (const auto* dqn = std::get_if<DqnConfig>(&config))
    return "epsilon:" + std::to_string(dqn->exploration_final_eps);
  const auto& ac = std::get<ActorCriticConfig>(config);
  return ac.action_noise == "none" ? "greedy" : "gaussian:" + std::to_string(ac.action_noise_std);
}

RunInfo identity(const RunSpec& run, Algo algo, const std::string& config_toml) {
  RunInfo info;
  info.task = run.task;
  info.algo = algo;
  info.method = run.role == RunRole::Source ? "scratch" : run.method;
  info.seed = run.seed;
  info.config_toml = config_toml;
  return info;
}

// Trains a source run, then samples its Z.
void run_source(const GridConfig& grid, const RunSpec& run, RunOutcome& out) {
  const CellSpec& cell = grid.cells[run.cell];
  const Task task = find_task(run.task, grid.user_tasks);
  out.config_toml = algo_config_toml(cell.source_config);
  std::vector<const Mlp<float>*> views;
  if (const auto* c = std::get_if<DqnConfig>(&cell.source_config)) {
    DqnRun trained = train_dqn(*c, task, run.seed);
    out.curves = std::move(trained.curves);
    out.networks.emplace_back("q_network", trained.agent->q_network());
    out.optimizers.push_back(trained.agent->optimizer().state());
  } else {
    const auto& ac = std::get<ActorCriticConfig>(cell.source_config);
    ActorCriticRun trained = train_actor_critic(ac, task, run.seed);
    out.curves = std::move(trained.curves);
    out.networks.emplace_back("actor", trained.agent->actor());
    out.optimizers.push_back(trained.agent->actor_optimizer().state());
    for (std::size_t i = 0; i < trained.agent->num_critics(); ++i) {
      out.networks.emplace_back("critic_" + std::to_string(i), trained.agent->critic(i));
      out.optimizers.push_back(trained.agent->critic_optimizer(i).state());
    }
  }
  for (const auto& [name, net] : out.networks) views.push_back(&net);
  const SourceModel source =
      SourceModel::from_networks(run.id, identity(run, cell.algo, out.config_toml), task, views);
  out.model_hash = source.model_hash;
  ZRollout rollout;
  out.z = sample_z(source, grid.z.episodes, stream_key(run.seed, run.cell, kZSeedDomain),
                   z_policy(cell.z_policy, cell.source_config), &rollout);
  out.z_rollout = std::move(rollout);
}

// Trains a target run with its method, from the finished source `src`.
void run_target(const GridConfig& grid, const RunSpec& run, const RunSpec& source_run, const RunOutcome& src,
                RunOutcome& out) {
  const CellSpec& cell = grid.cells[run.cell];
  const Task task = find_task(run.task, grid.user_tasks);
  out.config_toml = algo_config_toml(cell.target_config);
  // Scratch takes nothing from the source (and runs even if the source failed).
  std::optional<SourceModel> source;
  if (run.method != "scratch") {
    std::vector<const Mlp<float>*> views;
    for (const auto& [name, net] : src.networks) views.push_back(&net);
    source = SourceModel::from_networks(source_run.id, identity(source_run, cell.algo, src.config_toml),
                                        find_task(source_run.task, grid.user_tasks), views, src.optimizers);
  }
  const SourceModel* from = source ? &*source : nullptr;
  const ZSet* z = source ? &*src.z : nullptr;
  if (const auto* c = std::get_if<DqnConfig>(&cell.target_config)) {
    Transfer transfer = make_transfer(run.method, target_learner(*c), task, from, z, run.seed);
    DqnRun trained = train_dqn(*c, task, run.seed, {}, &transfer);
    out.curves = std::move(trained.curves);
    out.model_hash = network_hash(trained.agent->q_network());
  } else {
    const auto& ac = std::get<ActorCriticConfig>(cell.target_config);
    Transfer transfer = make_transfer(run.method, target_learner(ac), task, from, z, run.seed);
    ActorCriticRun trained = train_actor_critic(ac, task, run.seed, {}, &transfer);
    out.curves = std::move(trained.curves);
    out.model_hash = network_hash(trained.agent->critic(0));
  }
}

}  // namespace

std::string status_name(RunOutcome::Status status) {
  switch (status) {
    case RunOutcome::Status::Pending: return "pending";
    case RunOutcome::Status::Complete: return "complete";
    case RunOutcome::Status::Failed: return "failed";
    case RunOutcome::Status::Diverged: return "diverged";
    case RunOutcome::Status::Skipped: return "skipped";
  }
  return "unknown";
}

std::vector<RunOutcome> run_experiment(const GridConfig& grid, int jobs, const ExperimentProgressFn& progress,
                                       const std::filesystem::path& checkpoint_dir, const RunShare& share,
                                       const BetweenRunsFn& between_runs) {
  if (jobs < 1) throw std::invalid_argument("jobs must be at least 1, got " + std::to_string(jobs));
  if (share.count < 1 || share.index < 0 || share.index >= share.count)
    throw std::invalid_argument("run share " + std::to_string(share.index) + " of " + std::to_string(share.count) +
                                " is not one of [0, count)");
  check_grid_memory(grid, jobs);  // before any run, not after the sources
  const auto start = Clock::now();
  std::vector<RunOutcome> outcomes(grid.runs.size());
  std::mutex report_lock;             // guards done, failed, finished and the progress callback
  std::condition_variable run_finished;
  // finished: done now or loaded; runs of other shares count as finished
  // from the start, so that no worker picks them up.
  std::vector<char> finished(grid.runs.size(), 0);
  std::size_t total = 0;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    if (share.owns(grid.runs[i]))
      ++total;
    else
      finished[i] = 1;
  }
  std::size_t done = 0, failed = 0;
  // When each run in progress started (its wait for a source left out).
  std::vector<std::optional<Clock::time_point>> running(grid.runs.size());
  const auto running_seconds = [&](Clock::time_point now) {
    double seconds = 0;
    for (const auto& began : running)
      if (began) seconds += seconds_between(*began, now);
    return seconds;
  };
  const auto mark_running = [&](std::size_t index) {
    std::lock_guard lock(report_lock);
    running[index] = Clock::now();
  };

  const bool checkpoints = !checkpoint_dir.empty();
  if (checkpoints) {
    std::filesystem::create_directories(checkpoint_dir);
    std::vector<std::string> warnings;
    auto saved = load_run_checkpoints(checkpoint_dir, grid, &warnings);
    for (const auto& warning : warnings) std::fprintf(stderr, "qshape: warning: %s\n", warning.c_str());
    for (std::size_t i = 0; i < saved.size(); ++i) {
      if (!saved[i] || !share.owns(grid.runs[i])) continue;
      outcomes[i] = std::move(*saved[i]);
      finished[i] = 1;
      ++done;
      if (progress) progress({done, total, failed, seconds_between(start, Clock::now()), &grid.runs[i], &outcomes[i]});
    }
  }

  const auto finish = [&](std::size_t index, RunOutcome& out, Clock::time_point began) {
    out.wall_time = seconds_between(began, Clock::now());
    // Saved before it counts as finished: a grid stopped after this line has it on disk.
    if (checkpoints && out.status == RunOutcome::Status::Complete) {
      try {
        save_run_checkpoint(checkpoint_dir, grid, index, out);
      } catch (const std::exception& e) {
        // The run itself is fine and stays in memory for the results file;
        // only resuming it would need it run again. Said at once, even under --quiet.
        out.checkpoint_error = e.what();
        std::fprintf(stderr, "qshape: warning: run %s: checkpoint not saved (a resumed grid would run it again): %s\n",
                     grid.runs[index].id.c_str(), e.what());
      }
    }
    std::lock_guard lock(report_lock);
    finished[index] = 1;
    running[index].reset();
    run_finished.notify_all();
    ++done;
    if (out.status != RunOutcome::Status::Complete) ++failed;
    const auto now = Clock::now();
    if (progress)
      progress({done, total, failed, seconds_between(start, now), &grid.runs[index], &out, running_seconds(now)});
  };

  const auto execute = [&](std::size_t index) {
    const RunSpec& run = grid.runs[index];
    RunOutcome& out = outcomes[index];
    const auto began = Clock::now();
    mark_running(index);
    try {
      if (run.role == RunRole::Source) {
        run_source(grid, run, out);
      } else {
        if (run.method != "scratch") {  // wait for the source (scratch needs nothing of it)
          std::unique_lock lock(report_lock);
          run_finished.wait(lock, [&] { return finished[run.source_run] != 0; });
          running[index] = Clock::now();
        }
        const RunOutcome& src = outcomes[run.source_run];
        if (src.status != RunOutcome::Status::Complete && run.method != "scratch") {
          out.status = RunOutcome::Status::Skipped;
          out.message = "source " + grid.runs[run.source_run].id + " " + status_name(src.status);
          finish(index, out, began);
          return;
        }
        run_target(grid, run, grid.runs[run.source_run], src, out);
      }
      out.status = RunOutcome::Status::Complete;
    } catch (const DivergedError& e) {
      out.status = RunOutcome::Status::Diverged;
      out.message = e.what();
    } catch (const std::exception& e) {
      out.status = RunOutcome::Status::Failed;
      out.message = e.what();
    }
    finish(index, out, began);
  };

  // Workers pull runs in the grid's order (every source before every
  // target) from a shared counter; a target waits for its source only if
  // that source is still running, so no worker idles at a phase boundary.
  // Results do not depend on the order: each run is a pure function of its
  // settings, seed and source.
  std::atomic<std::size_t> next{0};
  const auto worker = [&](std::size_t w) {
    const int saved = omp_get_max_threads();
    omp_set_num_threads(1);  // this thread's OpenMP regions (env batches) stay on it
    for (std::size_t k = next++; k < grid.runs.size(); k = next++) {
      if (finished[k]) continue;  // (only loaded checkpoints and other shares' runs are finished yet)
      if (between_runs) between_runs(w);
      execute(k);
    }
    omp_set_num_threads(saved);  // the calling thread works too: leave its setting as it was
  };
  const auto workers = std::min<std::size_t>(static_cast<std::size_t>(jobs), grid.runs.size());
  std::vector<std::thread> threads;
  for (std::size_t w = 1; w < workers; ++w) threads.emplace_back(worker, w);
  if (workers > 0) worker(0);
  for (auto& t : threads) t.join();
  return outcomes;
}

}  // namespace qshape
