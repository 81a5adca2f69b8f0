#include "qshape/envs/env_batch.hpp"

#include <stdexcept>
#include <string>
#include <type_traits>

namespace qshape {

namespace {

std::variant<AcrobotBatch<float>, PendulumBatch<float>, PendulumTableBatch<float>> family_batch(const Task& task,
                                                                                               std::size_t n,
                                                                                               std::uint64_t seed) {
  if (task.family == EnvFamily::Acrobot) {
    if (!task.action_space.is_discrete())
      throw std::invalid_argument("task '" + task.name + "': acrobot takes a torque table, not " +
                                  task.action_space.describe());
    return AcrobotBatch<float>(n, seed, AcrobotParams{}, task.action_space);
  }
  // A discrete Pendulum task commands table torques on the full Box; the
  // table's torques lie inside it (make_task).
  if (task.action_space.is_discrete()) return PendulumTableBatch<float>(n, seed, task.action_space);
  return PendulumBatch<float>(n, seed, PendulumParams{}, task.action_space);
}

// f(name, column) for each column of a batch's state (B: a batch, const or not).
template <class B, class F>
void for_each_column(B& b, F&& f) {
  if constexpr (std::is_same_v<std::remove_const_t<B>, AcrobotBatch<float>>)
    f("theta1", b.theta1), f("theta2", b.theta2), f("dtheta1", b.dtheta1), f("dtheta2", b.dtheta2);
  else
    f("th", b.th), f("thdot", b.thdot);
  auto& out = b.out;
  f("obs", out.obs), f("final_obs", out.final_obs), f("final_state", out.final_state), f("reward", out.reward);
  f("terminated", out.terminated), f("truncated", out.truncated), f("episode_step", out.episode_step);
  f("episode_return", out.episode_return), f("final_return", out.final_return);
  f("final_length", out.final_length), f("rng_counter", out.rng_counter);
}

}  // namespace

void EnvBatch::save_state(StateArchive& archive, const std::string& prefix) const {
  const std::uint64_t seed = std::visit([](const auto& b) { return b.seed(); }, batch_);
  archive.put_int(prefix + "/seed", static_cast<std::int64_t>(seed));
  const auto put = [&](const char* name, const auto& column) {
    archive.put(prefix + "/" + name, std::span(column.data(), column.size()));
  };
  std::visit([&](const auto& b) { for_each_column(b, put); }, batch_);
}

void EnvBatch::restore_state(const StateArchive& archive, const std::string& prefix) {
  const auto seed = std::visit([](const auto& b) { return b.seed(); }, batch_);
  if (archive.get_int(prefix + "/seed") != static_cast<std::int64_t>(seed))
    throw std::runtime_error("the saved environments of task '" + task_.name + "' were seeded otherwise");
  const auto get = [&](const char* name, auto& column) {
    archive.get(prefix + "/" + name, std::span(column.data(), column.size()));
  };
  std::visit([&](auto& b) { for_each_column(b, get); }, batch_);
}

EnvBatch::EnvBatch(const Task& task, std::size_t num_envs, std::uint64_t seed)
    : task_(task), batch_(family_batch(task, num_envs, seed)) {}

std::size_t EnvBatch::size() const {
  return std::visit([](const auto& b) { return b.size(); }, batch_);
}

void EnvBatch::step(const std::int32_t* actions) {
  if (!discrete())
    throw std::logic_error("task '" + task_.name + "' is continuous (" + task_.action_space.describe() +
                           "): step it with torques, not action indices");
  if (auto* acrobot = std::get_if<AcrobotBatch<float>>(&batch_)) return acrobot->step(actions);
  std::get<PendulumTableBatch<float>>(batch_).step(actions);
}

void EnvBatch::step(const float* torques) {
  if (discrete())
    throw std::logic_error("task '" + task_.name + "' is discrete (" + task_.action_space.describe() +
                           "): step it with action indices, not torques");
  std::get<PendulumBatch<float>>(batch_).step(torques);
}

const EnvColumns<float>& EnvBatch::out() const {
  return std::visit([](const auto& b) -> const EnvColumns<float>& { return b.out; }, batch_);
}

}  // namespace qshape
