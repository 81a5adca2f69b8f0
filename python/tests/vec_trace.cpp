// qshape_vec_trace TASK NUM_ENVS SEED PRECISION THREADS ACTIONS OUT
//
// The C++ side of python/tests/test_vec_env.py: builds the library's batch
// for a built-in task as the trainers do (PendulumBatch, PendulumTableBatch
// for a torque table, AcrobotBatch, with the task's action space), steps it with the actions of the file ACTIONS
// (float64, steps x NUM_ENVS row-major: torques, or action indices) and
// writes to OUT, raw and in the batch's precision, the starting obs column,
// then per step the columns obs, reward, terminated (uint8), truncated
// (uint8), final_obs, final_return and final_length (int32), each whole and
// as the batch holds it (feature-major for obs and final_obs).
#include <omp.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/envs/task.hpp"

namespace {

template <class T, class Alloc>
void put(std::ofstream& out, const std::vector<T, Alloc>& column) {
  out.write(reinterpret_cast<const char*>(column.data()), static_cast<std::streamsize>(column.size() * sizeof(T)));
}

template <class Batch, class Action>
void trace(Batch batch, const std::vector<double>& actions, std::size_t n, std::ofstream& out) {
  put(out, batch.out.obs);
  std::vector<Action> step_actions(n);
  for (std::size_t start = 0; start < actions.size(); start += n) {
    for (std::size_t i = 0; i < n; ++i) step_actions[i] = static_cast<Action>(actions[start + i]);
    batch.step(step_actions.data());
    const auto& o = batch.out;
    put(out, o.obs);
    put(out, o.reward);
    put(out, o.terminated);
    put(out, o.truncated);
    put(out, o.final_obs);
    put(out, o.final_return);
    put(out, o.final_length);
  }
}

template <class Real>
void run(const qshape::Task& task, std::size_t n, std::uint64_t seed, const std::vector<double>& actions,
         std::ofstream& out) {
  if (task.family == qshape::EnvFamily::Pendulum && task.action_space.is_discrete())
    trace<qshape::PendulumTableBatch<Real>, std::int32_t>(qshape::PendulumTableBatch<Real>(n, seed, task.action_space),
                                                          actions, n, out);
  else if (task.family == qshape::EnvFamily::Pendulum)
    trace<qshape::PendulumBatch<Real>, Real>(qshape::PendulumBatch<Real>(n, seed, {}, task.action_space), actions, n,
                                             out);
  else
    trace<qshape::AcrobotBatch<Real>, std::int32_t>(qshape::AcrobotBatch<Real>(n, seed, {}, task.action_space),
                                                    actions, n, out);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 8) {
    std::fprintf(stderr, "usage: %s TASK NUM_ENVS SEED PRECISION THREADS ACTIONS OUT\n", argv[0]);
    return 2;
  }
  try {
    const qshape::Task task = qshape::task_by_name(argv[1]);
    const std::size_t n = std::stoul(argv[2]);
    const std::uint64_t seed = std::stoull(argv[3]);
    const std::string precision = argv[4];
    omp_set_num_threads(std::stoi(argv[5]));
    std::ifstream in(argv[6], std::ios::binary | std::ios::ate);
    if (!in) throw std::runtime_error(std::string("cannot read ") + argv[6]);
    const auto bytes = static_cast<std::size_t>(in.tellg());
    if (bytes % (n * sizeof(double)) != 0) throw std::runtime_error("ACTIONS does not hold whole steps");
    std::vector<double> actions(bytes / sizeof(double));
    in.seekg(0);
    in.read(reinterpret_cast<char*>(actions.data()), static_cast<std::streamsize>(bytes));
    std::ofstream out(argv[7], std::ios::binary);
    if (precision == "double")
      run<double>(task, n, seed, actions, out);
    else if (precision == "float")
      run<float>(task, n, seed, actions, out);
    else
      throw std::runtime_error("PRECISION must be float or double");
    if (!out) throw std::runtime_error(std::string("cannot write ") + argv[7]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "qshape_vec_trace: %s\n", e.what());
    return 1;
  }
  return 0;
}
