// The loop DQN, TD3 and DDPG share (SB3 OffPolicyAlgorithm.learn): collect
// train_freq steps (or episodes) into the replay buffer, then, past
// learning_starts, take gradient_steps minibatch updates; evaluate on the
// schedule and once more at the end. What differs between the algorithms
// (how they act, what a transition carries, per-step schedules, the update)
// is the learner's.
#pragma once

#include <algorithm>
#include <concepts>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "qshape/agents/replay_buffer.hpp"
#include "qshape/agents/training.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/core/state_archive.hpp"
#include "qshape/envs/env_batch.hpp"

namespace qshape {

struct OffPolicySchedule {
  std::int64_t total_timesteps;
  std::int64_t learning_starts;
  std::int64_t train_freq;
  bool train_freq_in_episodes;  // train_freq counts finished episodes (over all envs), not vector steps
  std::int64_t gradient_steps;  // -1: as many as env steps collected
  std::int64_t batch_size;
};

// What an algorithm gives the loop. Per vector step: act (choose the actions
// of obs, feature-major, and step env() with them; uniform random ones before
// learning_starts), store (the step's transitions obs -> next_obs, with
// env().out() holding rewards and episode ends), step_done (per-step
// schedules). Per phase: collection_done (before any sampling), train_step.
// evaluate: the raw returns of the current policy's greedy episodes.
// save_state/restore_state: everything of the learner a resumed run needs
// (networks, optimisers, schedules, noise), as entries learner/...
// Learners throw DivergedError (training.hpp) for non-finite losses or actions.
template <class L>
concept OffPolicyLearner =
    requires(L& learner, StateArchive& archive, const std::vector<float>& obs, bool random_phase, RandomStream& rng,
             ReplayBuffer& buffer, std::int64_t num_timesteps, const Minibatch& minibatch, std::uint64_t seed) {
      { learner.env() } -> std::same_as<EnvBatch&>;
      learner.act(obs, random_phase, rng);
      learner.store(buffer, obs, obs);
      learner.step_done(num_timesteps);
      learner.collection_done(buffer);
      learner.train_step(minibatch, rng);
      { learner.evaluate(seed) } -> std::same_as<std::vector<double>>;
      learner.save_state(archive);
      learner.restore_state(std::as_const(archive));
    };

// Called at the end of every training phase but the last, with the step
// count, a function that snapshots the run's whole state but the replay
// buffer, and the buffer; returns false to stop the run there.
using PhaseHook = std::function<bool(std::int64_t num_timesteps, const std::function<StateArchive()>& snapshot,
                                     const ReplayBuffer& buffer)>;

// What a caller may add to a training run: a hook at the end of each phase
// (checkpoints, stopping on a signal), and a snapshot to resume from.
struct TrainControl {
  PhaseHook at_phase_end;
  const StateArchive* resume = nullptr;         // a snapshot this run's PhaseHook was given
  std::unique_ptr<ReplayBuffer> resume_buffer;  // the replay buffer saved with it
  std::string resume_from = "the saved run";   // where they came from, for messages
};

// A new replay buffer of `spec`, or the one `control` resumes with (which must be of `spec`).
inline std::unique_ptr<ReplayBuffer> replay_buffer_for(const ReplaySpec& spec, TrainControl* control) {
  if (!control || !control->resume_buffer) return std::make_unique<ReplayBuffer>(spec);
  if (control->resume_buffer->spec() != spec)
    throw std::runtime_error(control->resume_from + ": its replay buffer does not fit this run (capacity, "
                             "observations, actions, potentials)");
  return std::move(control->resume_buffer);
}

// Runs the loop to total_timesteps, or from a snapshot `resume` (a
// PhaseHook's, with `buffer` holding the replay buffer saved with it) on to
// total_timesteps; returns false if `at_phase_end` stopped it first. `rng`
// draws the exploration, the minibatches and the updates' noise; evaluation
// k runs on seed eval_seed_base + k. The curves get every episode,
// evaluation and update. Throws DivergedError naming the step.
template <OffPolicyLearner L>
bool train_off_policy(const OffPolicySchedule& s, L& learner, ReplayBuffer& buffer, RandomStream& rng,
                      std::uint64_t eval_seed_base, TrainingLog& log, TrainCurves& curves,
                      const TrainControl* control = nullptr) {
  const PhaseHook no_hook;
  const PhaseHook& at_phase_end = control ? control->at_phase_end : no_hook;
  const StateArchive* resume = control ? control->resume : nullptr;
  EnvBatch& env = learner.env();
  const std::size_t n = env.size();
  std::int64_t num_timesteps = 0;
  if (resume) {
    try {
      if (static_cast<std::uint64_t>(resume->get_int("loop/rng_key")) != rng.key())
        throw std::runtime_error("it was trained from another seed");
      num_timesteps = resume->get_int("loop/num_timesteps");
      rng = RandomStream(rng.key(), static_cast<std::uint64_t>(resume->get_int("loop/rng_counter")));
      env.restore_state(*resume, "env");
      log.restore_state(*resume, "log");
      learner.restore_state(*resume);
    } catch (const std::exception& e) {
      throw std::runtime_error(control->resume_from + " does not resume this run: " + e.what());
    }
  }
  const auto snapshot = [&] {
    StateArchive archive;
    archive.put_int("loop/num_timesteps", num_timesteps);
    archive.put_int("loop/rng_key", static_cast<std::int64_t>(rng.key()));
    archive.put_int("loop/rng_counter", static_cast<std::int64_t>(rng.counter()));
    env.save_state(archive, "env");
    log.save_state(archive, "log");
    learner.save_state(archive);
    return archive;
  };
  std::vector<float> obs(env.out().obs.begin(), env.out().obs.end());  // [obs_dim][n] before the step
  std::vector<float> next_obs(obs.size());                             // [obs_dim][n] s' of each transition
  Minibatch minibatch;
  const auto evaluate = [&] {
    const auto index = static_cast<std::uint64_t>(curves.evals.size());
    curves.evals.push_back({num_timesteps, learner.evaluate(eval_seed_base + index)});
  };

  try {
    while (num_timesteps < s.total_timesteps) {
      std::int64_t collected = 0, episodes = 0;
      while ((s.train_freq_in_episodes ? episodes : collected) < s.train_freq && num_timesteps < s.total_timesteps) {
        learner.act(obs, num_timesteps < s.learning_starts, rng);
        ++collected;
        num_timesteps += static_cast<std::int64_t>(n);
        episodes += static_cast<std::int64_t>(log.record_step(env.out(), n, num_timesteps, next_obs));
        learner.store(buffer, obs, next_obs);
        std::copy(env.out().obs.begin(), env.out().obs.end(), obs.begin());
        learner.step_done(num_timesteps);
        if (log.evaluation_due(num_timesteps)) evaluate();  // before this phase's training
      }
      learner.collection_done(buffer);
      if (num_timesteps > s.learning_starts) {
        const std::int64_t steps = s.gradient_steps >= 0 ? s.gradient_steps : collected * static_cast<std::int64_t>(n);
        for (std::int64_t g = 0; g < steps; ++g) {
          buffer.sample(static_cast<std::size_t>(s.batch_size), rng, minibatch);
          learner.train_step(minibatch, rng);
        }
        curves.updates += steps;
      }
      log.phase_done(num_timesteps);
      if (at_phase_end && num_timesteps < s.total_timesteps && !at_phase_end(num_timesteps, snapshot, buffer))
        return false;
    }
  } catch (const DivergedError& e) {
    if (e.step() >= 0) throw;
    throw e.at_step(num_timesteps);
  }
  evaluate();  // of the network the run returns (and saves), after its last training phase
  log.finish(num_timesteps);
  return true;
}

}  // namespace qshape
