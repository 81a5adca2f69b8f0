// Google Benchmark for the neural-network layer: one DQN-like update
// (qshape::DqnUpdateBench; its FLOP counting is in qshape/nn_bench.hpp) on the
// paper's [64, 64] net and the zoo's [256, 256] net, one TD3 and one DDPG
// update (qshape::ActorCriticUpdateBench) at [400, 300], beside a large
// single-thread float GEMM, so that the update's GFLOP/s can be read as a
// fraction of what the GEMM kernel reaches on this machine. Run with
//   bench_nn --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// and, on a shared machine, --benchmark_enable_random_interleaving=true so
// that load changes do not fall on one case only. Timing is thread CPU time.
#include <benchmark/benchmark.h>

#include "qshape/bench/nn_bench.hpp"

namespace {

// Runs c once per iteration; returns the thread CPU seconds of the loop.
template <class Case>
double timed_loop(benchmark::State& state, Case& c) {
  const double start = qshape::thread_cpu_seconds();
  for (auto _ : state) {
    c.run();
    benchmark::ClobberMemory();
  }
  return qshape::thread_cpu_seconds() - start;
}

// Counters: us_per_update (CPU microseconds per update) and GFLOPS.
void BM_DqnUpdate(benchmark::State& state) {
  const Eigen::Index hidden = state.range(0);
  qshape::DqnUpdateBench update({6, hidden, hidden, 3}, state.range(1));
  const double seconds = timed_loop(state, update);
  const auto calls = static_cast<double>(state.iterations());
  state.counters["us_per_update"] = seconds / calls * 1e6;
  state.counters["GFLOPS"] = update.flops() * calls / seconds * 1e-9;
  state.SetLabel(update.name());
}
BENCHMARK(BM_DqnUpdate)->Args({64, 32})->Args({256, 128})->Unit(benchmark::kMicrosecond);

// One TD3 (range 0 = 0) or DDPG (1) update, ActorCriticAgent<float>::train_step,
// actor/critic [400, 300] on Pendulum shapes at batch range 1. Counters as
// BM_DqnUpdate; the TD3 actor update is amortised over policy_delay.
void BM_ActorCriticUpdate(benchmark::State& state) {
  qshape::ActorCriticUpdateBench update(state.range(0) == 0 ? "td3" : "ddpg", {400, 300}, state.range(1));
  const double seconds = timed_loop(state, update);
  const auto calls = static_cast<double>(state.iterations());
  state.counters["us_per_update"] = seconds / calls * 1e6;
  state.counters["GFLOPS"] = update.flops() * calls / seconds * 1e-9;
  state.SetLabel(update.name());
}
BENCHMARK(BM_ActorCriticUpdate)
    ->Args({0, 100})
    ->Args({0, 256})
    ->Args({1, 100})
    ->Args({1, 256})
    ->Unit(benchmark::kMicrosecond);

// Counter: GFLOPS of C = A * B, n x n x n.
void BM_Gemm(benchmark::State& state) {
  qshape::GemmBench gemm(state.range(0));
  const double seconds = timed_loop(state, gemm);
  state.counters["GFLOPS"] = gemm.flops() * static_cast<double>(state.iterations()) / seconds * 1e-9;
}
BENCHMARK(BM_Gemm)->Arg(1024)->Unit(benchmark::kMillisecond);

}  // namespace
