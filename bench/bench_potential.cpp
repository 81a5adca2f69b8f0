// Google Benchmark for the potential Phi (qshape/potential.hpp): both forms
// over |Z| x d x B (bench/potential_benchmark.hpp states what is counted),
// beside a large single-thread float GEMM and a large memcpy, so that the
// explicit form reads as a fraction of the GEMM rate and the folded one as a
// fraction of the copy rate. Run with
//   bench_potential --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// (run_potential_benchmark in the same header, meant for `qshape bench
// potential`, times the same grid and prints it as one table).
#include <benchmark/benchmark.h>

#include <cstddef>
#include <memory>

#include "qshape/bench/potential_benchmark.hpp"

namespace {

using qshape::bench::PotentialBenchCase;
using qshape::bench::PotentialBenchSet;
using qshape::bench::PotentialForm;

// The set of the last (|Z|, d) asked for: the grid varies B fastest (Google
// Benchmark's ArgsProduct varies its first list fastest), so each set is
// built once per form instead of once per run of a benchmark.
PotentialBenchSet& bench_set(Eigen::Index set_size, Eigen::Index dim) {
  static std::unique_ptr<PotentialBenchSet> set;
  if (!set || set->set_size() != set_size || set->dim() != dim) {
    set.reset();  // frees the previous set before the next one is built
    set = std::make_unique<PotentialBenchSet>(set_size, dim, 0);
  }
  return *set;
}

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

// Args: B, d, |Z|. Counters: queries_per_s, and GFLOPS (explicit) or GBps
// (folded, Zq bytes read).
void BM_Potential(benchmark::State& state, PotentialForm form) {
  const Eigen::Index batch = state.range(0), dim = state.range(1), set_size = state.range(2);
  PotentialBenchCase c(bench_set(set_size, dim), form, batch, 0);
  const double seconds = timed_loop(state, c);
  const auto calls = static_cast<double>(state.iterations());
  state.counters["queries_per_s"] = static_cast<double>(batch) * calls / seconds;
  if (form == PotentialForm::Explicit) {
    state.counters["GFLOPS"] = qshape::bench::potential_explicit_flops(set_size, dim, batch) * calls / seconds * 1e-9;
  } else {
    state.counters["GBps"] = qshape::bench::potential_folded_bytes(dim, batch) * calls / seconds * 1e-9;
  }
}

// The B x d x |Z| grid of the potential benchmarks, B varying fastest.
void grid(benchmark::internal::Benchmark* b) {
  b->ArgNames({"B", "d", "Z"})->ArgsProduct({{1, 32, 256, 4096}, {64, 256, 300}, {2000, 5000, 50000}});
  b->MinTime(0.05)->Unit(benchmark::kMicrosecond);
}
BENCHMARK_CAPTURE(BM_Potential, explicit, PotentialForm::Explicit)->Apply(grid);
BENCHMARK_CAPTURE(BM_Potential, folded, PotentialForm::Folded)->Apply(grid);

// Counter: GFLOPS of C = A * B, n x n x n, float, one thread.
void BM_Gemm(benchmark::State& state) {
  qshape::GemmBench gemm(state.range(0));
  const double seconds = timed_loop(state, gemm);
  state.counters["GFLOPS"] = gemm.flops() * static_cast<double>(state.iterations()) / seconds * 1e-9;
}
BENCHMARK(BM_Gemm)->Arg(2048)->Unit(benchmark::kMillisecond);

// Counter: GBps copied by memcpy of n bytes (the traffic, read + write, is twice that).
void BM_Memcpy(benchmark::State& state) {
  qshape::bench::MemcpyBench copy(static_cast<std::size_t>(state.range(0)));
  const double seconds = timed_loop(state, copy);
  state.counters["GBps"] = static_cast<double>(copy.bytes()) * static_cast<double>(state.iterations()) / seconds * 1e-9;
}
BENCHMARK(BM_Memcpy)->Arg(256 << 20)->Unit(benchmark::kMillisecond);

}  // namespace
