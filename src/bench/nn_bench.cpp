#include "qshape/bench/nn_bench.hpp"
#include "qshape/kernels/mlp_kernels.hpp"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <fstream>
#include <map>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>

#include <unistd.h>

#include "qshape/nn/loss.hpp"
#include "qshape/core/rng.hpp"
#include "qshape/envs/task.hpp"

namespace qshape {

namespace {

std::string format_sizes(const std::vector<Eigen::Index>& sizes) {
  std::string s = "[";
  for (std::size_t i = 0; i < sizes.size(); ++i) s += (i ? ", " : "") + std::to_string(sizes[i]);
  return s + "]";
}

void fill_uniform(Eigen::Ref<Eigen::MatrixXf> m, RandomStream& rng, double low, double high) {
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = static_cast<float>(rng.next_uniform(low, high));
  }
}

// Thread CPU seconds per call of c.run() over calls lasting at least
// min_seconds in total.
template <class Case>
double seconds_per_call(Case& c, double min_seconds) {
  std::int64_t calls = 0;
  const double start = thread_cpu_seconds();
  double elapsed = 0.0;
  do {
    c.run();
    ++calls;
    elapsed = thread_cpu_seconds() - start;
  } while (elapsed < min_seconds);
  return elapsed / static_cast<double>(calls);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

namespace {

// F (every Linear layer, 2 in out B) and F1 (the first layer's share) of a net on a batch.
struct NetFlops {
  double total = 0, first = 0;
};
NetFlops net_flops(const std::vector<Eigen::Index>& sizes, Eigen::Index batch) {
  NetFlops f;
  for (std::size_t l = 0; l + 1 < sizes.size(); ++l)
    f.total += 2.0 * static_cast<double>(sizes[l]) * static_cast<double>(sizes[l + 1]) * static_cast<double>(batch);
  if (sizes.size() >= 2) f.first = 2.0 * static_cast<double>(sizes[0] * sizes[1]) * static_cast<double>(batch);
  return f;
}

}  // namespace

double dqn_update_flops(const std::vector<Eigen::Index>& sizes, Eigen::Index batch) {
  const NetFlops f = net_flops(sizes, batch);
  return 3.0 * f.total + (f.total - f.first);
}

double actor_critic_update_flops(const std::vector<Eigen::Index>& actor_sizes,
                                 const std::vector<Eigen::Index>& critic_sizes, std::size_t num_critics,
                                 std::int64_t policy_delay, Eigen::Index batch) {
  const NetFlops a = net_flops(actor_sizes, batch), c = net_flops(critic_sizes, batch);
  const auto nc = static_cast<double>(num_critics);
  const double every_step = a.total + nc * c.total + nc * (3.0 * c.total - c.first);
  const double actor_step = 3.0 * a.total - a.first + 2.0 * c.total;
  return every_step + actor_step / static_cast<double>(policy_delay);
}

double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double process_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double host_steal_seconds() {
  // First line: "cpu  user nice system idle iowait irq softirq steal ...",
  // in clock ticks (USER_HZ).
  std::ifstream stat("/proc/stat");
  std::string label;
  long long fields[8] = {};
  if (!(stat >> label) || label != "cpu") return -1;
  for (auto& f : fields)
    if (!(stat >> f)) return -1;
  const long ticks_per_second = sysconf(_SC_CLK_TCK);
  return ticks_per_second > 0 ? static_cast<double>(fields[7]) / static_cast<double>(ticks_per_second) : -1;
}

DqnUpdateBench::DqnUpdateBench(std::vector<Eigen::Index> sizes, Eigen::Index batch, std::uint64_t seed)
    : batch_(batch), online_(sizes), target_(sizes), adam_(online_.parameter_count(), AdamOptions{.lr = 1e-4}) {
  if (batch < 1) throw std::invalid_argument("DqnUpdateBench: batch " + std::to_string(batch) + " must be >= 1");
  RandomStream rng(stream_key(seed, 0));
  online_.reset_parameters(rng);
  hard_update(target_, online_);
  const Eigen::Index obs = online_.input_size();
  const Eigen::Index n_actions = online_.output_size();
  const Eigen::Index pool = kPoolBatches * batch;
  obs_.resize(obs, pool);
  next_obs_.resize(obs, pool);
  fill_uniform(obs_, rng, -1.0, 1.0);
  fill_uniform(next_obs_, rng, -1.0, 1.0);
  actions_.resize(static_cast<std::size_t>(pool));
  for (auto& a : actions_) a = static_cast<Eigen::Index>(rng.next_below(static_cast<std::uint64_t>(n_actions)));
  rewards_ = Eigen::VectorXf::Constant(pool, -1.0f);
  terminated_.resize(pool);
  for (Eigen::Index i = 0; i < pool; ++i) terminated_[i] = rng.next_unit() < 0.01 ? 1.0f : 0.0f;
  q_next_.resize(n_actions, batch);
  td_target_.resize(1, batch);
  q_taken_.resize(1, batch);
  d_q_taken_.resize(1, batch);
  d_q_.resize(n_actions, batch);

  flops_ = dqn_update_flops(sizes, batch);
  name_ = "dqn_update " + format_sizes(sizes) + " batch " + std::to_string(batch);
}

void DqnUpdateBench::run() {
  constexpr float kGamma = 0.99f;
  const Eigen::Index first = (next_batch_ % kPoolBatches) * batch_;
  ++next_batch_;
  target_.infer(next_obs_.middleCols(first, batch_), q_next_, scratch_);
  for (Eigen::Index j = 0; j < batch_; ++j) {
    td_target_(0, j) = rewards_[first + j] + kGamma * (1.0f - terminated_[first + j]) * q_next_.col(j).maxCoeff();
  }
  const auto q = online_.forward(obs_.middleCols(first, batch_));
  for (Eigen::Index j = 0; j < batch_; ++j) q_taken_(0, j) = q(actions_[static_cast<std::size_t>(first + j)], j);
  last_loss_ = huber_loss(q_taken_, td_target_, d_q_taken_);
  d_q_.setZero();
  for (Eigen::Index j = 0; j < batch_; ++j) d_q_(actions_[static_cast<std::size_t>(first + j)], j) = d_q_taken_(0, j);
  online_.backward(d_q_);
  clip_grad_norm(online_.gradients(), 10.0);
  adam_.step(online_.parameters(), online_.gradients());
}

ActorCriticUpdateBench::ActorCriticUpdateBench(const std::string& algo, std::vector<std::int64_t> hidden,
                                               Eigen::Index batch, std::uint64_t seed)
    : rng_(stream_key(seed, 2)) {
  if (batch < 1)
    throw std::invalid_argument("ActorCriticUpdateBench: batch " + std::to_string(batch) + " must be >= 1");
  ActorCriticConfig config = actor_critic_defaults(algo);
  config.net_arch_actor = hidden;
  config.net_arch_critic = hidden;
  config.batch_size = batch;
  constexpr Eigen::Index kObs = 3, kAction = 1;
  agent_ = std::make_unique<ActorCriticAgent<float>>(config, static_cast<std::size_t>(kObs), task_by_name("pendulum"),
                                                     seed);
  RandomStream data(stream_key(seed, 3));
  pool_.resize(kPoolBatches);
  for (auto& mb : pool_) {
    mb.obs.resize(kObs, batch);
    mb.next_obs.resize(kObs, batch);
    mb.actions.resize(kAction, batch);
    fill_uniform(mb.obs, data, -1.0, 1.0);
    fill_uniform(mb.next_obs, data, -1.0, 1.0);
    fill_uniform(mb.actions, data, -2.0, 2.0);
    mb.rewards.resize(batch);
    for (Eigen::Index j = 0; j < batch; ++j) mb.rewards[j] = static_cast<float>(data.next_uniform(-16.0, 0.0));
    mb.terminated = Eigen::RowVectorXf::Zero(batch);
  }

  flops_ = actor_critic_update_flops(agent_->actor().sizes(), agent_->critic(0).sizes(), agent_->num_critics(),
                                     config.policy_delay, batch);
  std::string arch = "[";
  for (std::size_t i = 0; i < hidden.size(); ++i) arch += (i ? ", " : "") + std::to_string(hidden[i]);
  name_ = algo + "_update actor/critic " + arch + "] batch " + std::to_string(batch);
}

void ActorCriticUpdateBench::run() {
  const Minibatch& mb = pool_[next_batch_ % kPoolBatches];
  ++next_batch_;
  last_loss_ = agent_->train_step(mb, rng_).critic_loss;
}

GemmBench::GemmBench(Eigen::Index n, std::uint64_t seed) : n_(n) {
  if (n < 1) throw std::invalid_argument("GemmBench: size " + std::to_string(n) + " must be >= 1");
  RandomStream rng(stream_key(seed, 1));
  a_.resize(n, n);
  b_.resize(n, n);
  c_.resize(n, n);
  zero_bias_ = Eigen::VectorXf::Zero(n);
  fill_uniform(a_, rng, -1.0, 1.0);
  fill_uniform(b_, rng, -1.0, 1.0);
  name_ = "gemm " + std::to_string(n) + " x " + std::to_string(n) + " x " + std::to_string(n);
}

// The dense layers' product (dispatched at run time), so that the reference
// is the same code at the same target in every build.
void GemmBench::run() { kernels::dense_forward<float>(c_, a_, b_, zero_bias_, false); }

double gemm_gflops_now(Eigen::Index n, int repetitions) {
  GemmBench gemm(n);
  gemm.run();
  std::vector<double> seconds;
  for (int r = 0; r < std::max(repetitions, 1); ++r) seconds.push_back(seconds_per_call(gemm, 0.2));
  return gemm.flops() / median(seconds) * 1e-9;
}

std::vector<double> concurrent_gemm_gflops(int threads, Eigen::Index n, int repetitions) {
  const auto count = static_cast<std::size_t>(std::max(threads, 1));
  std::vector<double> rates(count);
  std::vector<std::thread> others;
  for (std::size_t t = 1; t < count; ++t) others.emplace_back([&, t] { rates[t] = gemm_gflops_now(n, repetitions); });
  rates[0] = gemm_gflops_now(n, repetitions);
  for (auto& t : others) t.join();
  return rates;
}

double time_averaged_gflops(const std::vector<GemmSample>& samples) {
  std::map<std::int64_t, std::vector<GemmSample>> by_worker;
  for (const auto& sample : samples) by_worker[sample.worker].push_back(sample);
  double sum = 0;
  for (auto& [worker, own] : by_worker) {
    std::stable_sort(own.begin(), own.end(), [](const auto& a, const auto& b) { return a.time < b.time; });
    const double span = own.back().time - own.front().time;
    if (span <= 0) {
      double mean = 0;
      for (const auto& sample : own) mean += sample.gflops / static_cast<double>(own.size());
      sum += mean;
      continue;
    }
    double area = 0;  // trapezoids between consecutive samples
    for (std::size_t k = 1; k < own.size(); ++k)
      area += (own[k].time - own[k - 1].time) * 0.5 * (own[k].gflops + own[k - 1].gflops);
    sum += area / span;
  }
  return by_worker.empty() ? 0.0 : sum / static_cast<double>(by_worker.size());
}

struct GemmSampler::Worker {
  double last_sample = 0;           // seconds since the start
  std::unique_ptr<GemmBench> gemm;  // made at the worker's first sample (12 MB at n = 1024)
};

GemmSampler::GemmSampler(std::size_t workers, double interval_seconds, double sample_seconds, Eigen::Index n)
    : start_(std::chrono::steady_clock::now()),
      interval_seconds_(interval_seconds),
      sample_seconds_(sample_seconds),
      n_(n) {
  if (workers < 1 || !(interval_seconds >= 0) || !(sample_seconds >= 0) || n < 1)
    throw std::invalid_argument("GemmSampler: " + std::to_string(workers) + " workers (>= 1), interval " +
                                std::to_string(interval_seconds) + " s and sample " + std::to_string(sample_seconds) +
                                " s (>= 0), size " + std::to_string(n) + " (>= 1)");
  for (std::size_t w = 0; w < workers; ++w) workers_.push_back(std::make_unique<Worker>());
}

GemmSampler::~GemmSampler() = default;

double GemmSampler::seconds_since_start() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void GemmSampler::between_runs(std::size_t worker) {
  if (worker >= workers_.size())
    throw std::out_of_range("GemmSampler: worker " + std::to_string(worker) + " of " +
                            std::to_string(workers_.size()));
  Worker& w = *workers_[worker];
  if (seconds_since_start() - w.last_sample < interval_seconds_) return;
  if (!w.gemm) w.gemm = std::make_unique<GemmBench>(n_);
  const double gflops = w.gemm->flops() / seconds_per_call(*w.gemm, sample_seconds_) * 1e-9;
  w.last_sample = seconds_since_start();
  std::lock_guard guard(lock_);
  samples_.push_back({w.last_sample, static_cast<std::int64_t>(worker), gflops});
}

void GemmSampler::add_all(const std::vector<double>& gflops) {
  if (gflops.size() > workers_.size())
    throw std::invalid_argument("GemmSampler::add_all: " + std::to_string(gflops.size()) + " rates for " +
                                std::to_string(workers_.size()) + " workers");
  const double now = seconds_since_start();
  std::lock_guard guard(lock_);
  for (std::size_t w = 0; w < gflops.size(); ++w) samples_.push_back({now, static_cast<std::int64_t>(w), gflops[w]});
}

std::vector<GemmSample> GemmSampler::samples() const {
  std::lock_guard guard(lock_);
  return samples_;
}

std::vector<NnBenchResult> run_nn_bench(const NnBenchOptions& options) {
  if (options.repetitions < 1 || !(options.min_seconds >= 0.0)) {
    throw std::invalid_argument("run_nn_bench: repetitions " + std::to_string(options.repetitions) +
                                " must be >= 1 and min_seconds " + std::to_string(options.min_seconds) + " >= 0");
  }
  GemmBench gemm(options.gemm_size);
  DqnUpdateBench small({6, 64, 64, 3}, 32);
  DqnUpdateBench large({6, 256, 256, 3}, 128);
  std::vector<std::unique_ptr<ActorCriticUpdateBench>> ac;
  for (const char* algo : {"td3", "ddpg"})
    for (const Eigen::Index batch : {100, 256})
      ac.push_back(std::make_unique<ActorCriticUpdateBench>(algo, std::vector<std::int64_t>{400, 300}, batch));
  // The cases take turns within each repetition, so that a change in the
  // machine's load affects the GEMM and the updates alike.
  std::vector<double> gemm_s, small_s, large_s;
  std::vector<std::vector<double>> ac_s(ac.size());
  gemm.run();
  small.run();
  large.run();
  for (auto& c : ac) c->run();
  for (int r = 0; r < options.repetitions; ++r) {
    gemm_s.push_back(seconds_per_call(gemm, options.min_seconds));
    small_s.push_back(seconds_per_call(small, options.min_seconds));
    large_s.push_back(seconds_per_call(large, options.min_seconds));
    for (std::size_t i = 0; i < ac.size(); ++i) ac_s[i].push_back(seconds_per_call(*ac[i], options.min_seconds));
  }
  const double gemm_seconds = median(gemm_s);
  const double gemm_gflops = gemm.flops() / gemm_seconds * 1e-9;
  std::vector<NnBenchResult> results;
  results.push_back({gemm.name(), gemm_seconds * 1e6, gemm_gflops, gemm_gflops});
  const auto add = [&](const std::string& name, double flops, const std::vector<double>& times) {
    const double seconds = median(times);
    results.push_back({name, seconds * 1e6, flops / seconds * 1e-9, gemm_gflops});
  };
  add(small.name(), small.flops(), small_s);
  add(large.name(), large.flops(), large_s);
  for (std::size_t i = 0; i < ac.size(); ++i) add(ac[i]->name(), ac[i]->flops(), ac_s[i]);
  return results;
}

}  // namespace qshape
