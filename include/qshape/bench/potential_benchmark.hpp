// The potential benchmark, shared by bench/bench_potential.cpp (Google
// Benchmark) and the command line (`qshape bench potential [--json FILE]`),
// so both time the same code.
//
// A case is (form, |Z|, d, B): PotentialModel::explicit_form or folded_form
// on a batch of B random queries (d x B) against a random Z (|Z| embeddings
// uniform in [0, 1), ReLU-like, values uniform in [-100, 0)). Timings, the
// references' included, are thread CPU seconds (qshape::thread_cpu_seconds),
// so that preemption on a busy machine does not count against the code; each
// case reports the median over repetitions of the time per call.
//
// Counted work:
//  - explicit: 2 B d |Z| FLOPs for the cosines (the GEMM) + 2 B |Z| for the
//    q-weighted sums; normalising the queries (O(B d)) is not counted.
//    Read against a large single-thread float GEMM (Eigen, n^3) of the same run.
//  - folded: 4 d B bytes of Zq read per call (w and phi are negligible).
//    Read against a 256 MiB memcpy of the same run; the GB/s of the memcpy
//    are bytes copied, its traffic (read + write) is twice that. Zq is 4 d B
//    bytes, at most 4.9 MB here, so it streams from L2/L3, not from DRAM.
// The GEMM is timed before and after the grid; the larger rate is the one
// the explicit rows are compared with.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/bench/env_benchmark.hpp"  // median
#include "qshape/bench/nn_bench.hpp"
#include "qshape/nn/potential_model.hpp"
#include "qshape/kernels/build_info.hpp"
#include "qshape/core/rng.hpp"

namespace qshape::bench {

enum class PotentialForm { Explicit, Folded };

inline const char* to_string(PotentialForm f) { return f == PotentialForm::Explicit ? "explicit" : "folded"; }

// FLOPs of one explicit call: 2 B d |Z| (cosines) + 2 B |Z| (weighted sums).
inline double potential_explicit_flops(Eigen::Index set_size, Eigen::Index dim, Eigen::Index batch) {
  const double b = static_cast<double>(batch), z = static_cast<double>(set_size);
  return 2.0 * b * static_cast<double>(dim) * z + 2.0 * b * z;
}

// Bytes of Zq (d x B, float) one folded call reads.
inline double potential_folded_bytes(Eigen::Index dim, Eigen::Index batch) {
  return 4.0 * static_cast<double>(dim) * static_cast<double>(batch);
}

// A random Z of |Z| pairs in dimension d, and its model.
class PotentialBenchSet {
 public:
  PotentialBenchSet(Eigen::Index set_size, Eigen::Index dim, std::uint64_t seed)
      : model_(random_uniform(dim, set_size, seed, 0, 0.0, 1.0), random_uniform(set_size, 1, seed, 1, -100.0, 0.0)) {}
  PotentialModel& model() { return model_; }
  Eigen::Index set_size() const { return model_.size(); }
  Eigen::Index dim() const { return model_.dim(); }

  // rows x cols, uniform in [low, high), from stream (seed, index).
  static Eigen::MatrixXf random_uniform(Eigen::Index rows, Eigen::Index cols, std::uint64_t seed, std::uint64_t index,
                                        double low, double high) {
    RandomStream rng(stream_key(seed, index));
    Eigen::MatrixXf m(rows, cols);
    for (Eigen::Index j = 0; j < cols; ++j) {
      for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = static_cast<float>(rng.next_uniform(low, high));
    }
    return m;
  }

 private:
  PotentialModel model_;
};

// One case: a batch of B random queries against a PotentialBenchSet; run()
// evaluates the form once.
class PotentialBenchCase {
 public:
  PotentialBenchCase(PotentialBenchSet& set, PotentialForm form, Eigen::Index batch, std::uint64_t seed)
      : set_(set),
        form_(form),
        queries_(PotentialBenchSet::random_uniform(set.dim(), batch, seed, 2, 0.0, 1.0)),
        phi_(batch) {}
  void run() {
    if (form_ == PotentialForm::Explicit) {
      set_.model().explicit_form(phi_, queries_);
    } else {
      set_.model().folded_form(phi_, queries_);
    }
  }
  Eigen::Index batch() const { return queries_.cols(); }
  const Eigen::VectorXf& phi() const { return phi_; }

 private:
  PotentialBenchSet& set_;
  PotentialForm form_;
  Eigen::MatrixXf queries_;  // d x B
  Eigen::VectorXf phi_;      // B
};

// Median thread CPU seconds of one call of c.run(), over `repetitions`
// timings of at least min_seconds each, after one untimed warm-up call. The
// clock is read after 1, 2, 4, ... further calls, so that reading it (a
// system call) does not weigh on sub-microsecond cases.
template <class Case>
double median_cpu_seconds_per_call(Case& c, int repetitions, double min_seconds) {
  std::vector<double> per_call;
  c.run();
  for (int r = 0; r < repetitions; ++r) {
    std::int64_t calls = 0;
    const double start = thread_cpu_seconds();
    double elapsed = 0.0;
    for (std::int64_t chunk = 1; elapsed < min_seconds || calls == 0; chunk *= 2) {
      for (std::int64_t i = 0; i < chunk; ++i) c.run();
      calls += chunk;
      elapsed = thread_cpu_seconds() - start;
    }
    per_call.push_back(elapsed / static_cast<double>(calls));
  }
  return median(per_call);
}

struct PotentialBenchRow {
  std::string form;                        // "explicit" or "folded"
  Eigen::Index set_size = 0;               // |Z|
  Eigen::Index dim = 0;                    // d
  Eigen::Index batch = 0;                  // B
  double queries_per_second_median = 0.0;  // B / median seconds per call
  double gflops = 0.0;                     // explicit: counted FLOPs / median time; 0 for folded
  double gbps = 0.0;                       // folded: Zq bytes read / median time; 0 for explicit
};

struct PotentialBenchReport {
  std::vector<PotentialBenchRow> rows;
  Eigen::Index gemm_size = 0;
  double gemm_gflops_before = 0.0;  // n^3 float GEMM, one thread, before the grid
  double gemm_gflops_after = 0.0;   // the same, after the grid
  double memcpy_gbps = 0.0;         // bytes copied per second (traffic is twice that)
  double gemm_gflops() const { return std::max(gemm_gflops_before, gemm_gflops_after); }
};

struct PotentialBenchOptions {
  std::vector<Eigen::Index> set_sizes = {2000, 5000, 50000};
  std::vector<Eigen::Index> dims = {64, 256, 300};
  std::vector<Eigen::Index> batches = {1, 32, 256, 4096};
  int repetitions = 5;         // timings per case; the median is reported
  double min_seconds = 0.05;   // each timing runs the case at least this long
  Eigen::Index gemm_size = 2048;
  std::uint64_t seed = 0;
};

// dst = src over `bytes` bytes each: the memory reference of the folded form.
class MemcpyBench {
 public:
  explicit MemcpyBench(std::size_t bytes) : src_(bytes, 1), dst_(bytes, 0) {}
  // Performs one copy.
  void run() { std::memcpy(dst_.data(), src_.data(), src_.size()); }
  std::size_t bytes() const { return src_.size(); }

 private:
  std::vector<char> src_, dst_;  // bytes each
};

// GFLOP/s of the n^3 reference GEMM (median over repetitions).
inline double reference_gemm_gflops(Eigen::Index n, int repetitions, double min_seconds, std::uint64_t seed) {
  GemmBench gemm(n, seed);
  return gemm.flops() / median_cpu_seconds_per_call(gemm, repetitions, min_seconds) * 1e-9;
}

// Times the reference GEMM, the memcpy, every (|Z|, d, B) of the options in
// both forms (explicit then folded, |Z| outermost, B innermost), and the GEMM
// again. Throws std::invalid_argument for repetitions < 1 or min_seconds < 0.
inline PotentialBenchReport run_potential_benchmark(const PotentialBenchOptions& options = {}) {
  if (options.repetitions < 1 || !(options.min_seconds >= 0.0)) {
    throw std::invalid_argument("run_potential_benchmark: repetitions " + std::to_string(options.repetitions) +
                                " must be >= 1 and min_seconds " + std::to_string(options.min_seconds) + " >= 0");
  }
  PotentialBenchReport report;
  report.gemm_size = options.gemm_size;
  report.gemm_gflops_before =
      reference_gemm_gflops(options.gemm_size, options.repetitions, options.min_seconds, options.seed);
  MemcpyBench copy(std::size_t{256} << 20);
  report.memcpy_gbps =
      static_cast<double>(copy.bytes()) / median_cpu_seconds_per_call(copy, options.repetitions, options.min_seconds) * 1e-9;
  for (Eigen::Index set_size : options.set_sizes) {
    for (Eigen::Index dim : options.dims) {
      PotentialBenchSet set(set_size, dim, options.seed);
      for (Eigen::Index batch : options.batches) {
        for (PotentialForm form : {PotentialForm::Explicit, PotentialForm::Folded}) {
          PotentialBenchCase c(set, form, batch, options.seed);
          const double seconds = median_cpu_seconds_per_call(c, options.repetitions, options.min_seconds);
          const bool is_explicit = form == PotentialForm::Explicit;
          report.rows.push_back({to_string(form), set_size, dim, batch, static_cast<double>(batch) / seconds,
                                 is_explicit ? potential_explicit_flops(set_size, dim, batch) / seconds * 1e-9 : 0.0,
                                 is_explicit ? 0.0 : potential_folded_bytes(dim, batch) / seconds * 1e-9});
        }
      }
    }
  }
  report.gemm_gflops_after =
      reference_gemm_gflops(options.gemm_size, options.repetitions, options.min_seconds, options.seed);
  return report;
}

// Prints the reference figures, then one line per row with its rate as a
// fraction of the matching reference (explicit: GEMM GFLOP/s; folded: memcpy
// traffic, read + write).
inline void print_potential_bench_table(std::ostream& os, const PotentialBenchReport& report) {
  char line[200];
  std::snprintf(line, sizeof line, "gemm %ld^3 float, 1 thread: %.1f GFLOP/s before, %.1f after (ratios use %.1f)\n",
                static_cast<long>(report.gemm_size), report.gemm_gflops_before, report.gemm_gflops_after,
                report.gemm_gflops());
  os << line;
  std::snprintf(line, sizeof line, "memcpy 256 MiB: %.1f GB/s copied (%.1f GB/s read + write)\n", report.memcpy_gbps,
                2 * report.memcpy_gbps);
  os << line;
  std::snprintf(line, sizeof line, "%-8s %6s %4s %5s %12s %9s %8s %9s\n", "form", "|Z|", "d", "B", "queries/s",
                "GFLOP/s", "GB/s", "of ref");
  os << line;
  for (const PotentialBenchRow& r : report.rows) {
    const bool is_explicit = r.form == to_string(PotentialForm::Explicit);
    const double fraction = is_explicit ? r.gflops / report.gemm_gflops() : r.gbps / (2 * report.memcpy_gbps);
    std::snprintf(line, sizeof line, "%-8s %6ld %4ld %5ld %12.4g %9.1f %8.1f %8.0f%%\n", r.form.c_str(),
                  static_cast<long>(r.set_size), static_cast<long>(r.dim), static_cast<long>(r.batch),
                  r.queries_per_second_median, r.gflops, r.gbps, 100.0 * fraction);
    os << line;
  }
}

// Writes the report as one JSON object: the build, the reference figures and a "rows" array.
inline void write_potential_bench_json(std::ostream& os, const PotentialBenchReport& report) {
  os << "{\n  \"benchmark\": \"potential\",\n  \"build\": " << build_info_json() << ",";
  char line[300];
  std::snprintf(line, sizeof line,
                "\n  \"gemm_size\": %ld,\n  \"gemm_gflops_before\": %.6g,\n  \"gemm_gflops_after\": %.6g,\n"
                "  \"memcpy_gbps\": %.6g,\n  \"rows\": [",
                static_cast<long>(report.gemm_size), report.gemm_gflops_before, report.gemm_gflops_after,
                report.memcpy_gbps);
  os << line;
  for (std::size_t i = 0; i < report.rows.size(); ++i) {
    const PotentialBenchRow& r = report.rows[i];
    std::snprintf(line, sizeof line,
                  "%s\n    {\"form\": \"%s\", \"Z\": %ld, \"d\": %ld, \"batch\": %ld, "
                  "\"queries_per_second_median\": %.6g, \"gflops\": %.6g, \"gbps\": %.6g}",
                  i ? "," : "", r.form.c_str(), static_cast<long>(r.set_size), static_cast<long>(r.dim),
                  static_cast<long>(r.batch), r.queries_per_second_median, r.gflops, r.gbps);
    os << line;
  }
  os << "\n  ]\n}\n";
}

}  // namespace qshape::bench
