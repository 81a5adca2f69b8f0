// Tests of Z sampling and the Z file (include/qshape/io/z_file.hpp), of the
// `qshape sample-z` and `qshape potential` commands, and of the potential
// file read back and recomputed with h5py + numpy (docs/hdf5_layout.md,
// "Z file" and "Potential file").
//
// Tiny source models are trained once per test process through the qshape
// program (DQN [16, 16] on acrobot, 2000 steps; TD3 [16, 16] on pendulum,
// 1000 steps): their quality does not matter, only that they are real run
// files of trained networks.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "qshape/kernels/potential_kernels.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/transfer/source_model.hpp"
#include "qshape/envs/task.hpp"
#include "qshape/io/run_file.hpp"
#include "qshape/io/z_file.hpp"
#include "test_support.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;
using testing::CommandResult;
using testing::expect_error;
using testing::python_with_h5py;
using testing::run_command;
using testing::shell_quote;

constexpr double kU = 0x1.0p-24;  // unit roundoff of float

// ---- Source models, trained once per process ----------------------------------------------

// Runs `qshape <args>` in `dir`.
CommandResult qshape_in(const fs::path& dir, const std::string& args) {
  return run_command("cd " + shell_quote(dir.string()) + " && " + shell_quote(QSHAPE_CLI_PATH) + " " + args);
}

// A directory of source run files, made on first use and removed at exit.
class Sources {
 public:
  static const Sources& get() {
    static const Sources sources;
    return sources;
  }
  ~Sources() {
    std::error_code ignored;
    fs::remove_all(dir_, ignored);
  }
  fs::path dqn() const { return dir_ / "dqn.h5"; }        // acrobot, seed 7
  fs::path dqn_other() const { return dir_ / "dqn8.h5"; }  // acrobot, seed 8: another model
  fs::path td3() const { return dir_ / "td3.h5"; }        // pendulum, seed 7

 private:
  Sources() : dir_(fs::temp_directory_path() / ("qshape_test_zsources_" + std::to_string(::getpid()))) {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const std::string dqn = "train --task acrobot --algo dqn --steps 2000 --set learning_starts=500 "
                            "--set eval_episodes=2 --set net_arch=[16,16] --quiet";
    const std::string td3 = "train --task pendulum --algo td3 --steps 1000 --set learning_starts=200 "
                            "--set eval_episodes=2 --set net_arch_actor=[16,16] --set net_arch_critic=[16,16] --quiet";
    for (const std::string& args : {dqn + " --seed 7 --out dqn.h5", dqn + " --seed 8 --out dqn8.h5",
                                    td3 + " --seed 7 --out td3.h5"}) {
      const CommandResult r = qshape_in(dir_, args);
      if (r.exit_code != 0) {
        fs::remove_all(dir_);  // no destructor runs for a constructor that throws
        throw std::runtime_error("qshape " + args + " failed:\n" + r.output);
      }
    }
  }
  fs::path dir_;
};

class ZFileTest : public testing::TempDirTest {
 protected:
  CommandResult qshape(const std::string& args) const { return qshape_in(dir(), args); }
  // Runs python `code` with the given arguments; returns its result.
  static CommandResult python(const std::string& code, const std::vector<std::string>& args) {
    std::ostringstream command;  // (a stream: GCC 12 warns falsely, -Wrestrict, on string appends here)
    command << python_with_h5py() << " -c " << shell_quote(code);
    for (const auto& a : args) command << ' ' << shell_quote(a);
    return run_command(command.str());
  }
  static bool has_python() { return !python_with_h5py().empty(); }
  static std::string read_bytes(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  std::vector<std::string> temporaries() const {
    std::vector<std::string> found;
    for (const auto& name : entries())
      if (name.find(".tmp.") != std::string::npos) found.push_back(name);
    return found;
  }
};

#define REQUIRE_H5PY() \
  if (!has_python()) GTEST_SKIP() << "no python3 with h5py and numpy (set QSHAPE_PYTHON)"

// Observations (obs_dim x |Z|) and torques (1 x |Z|) of every pair of a rollout, episode-major.
void pair_inputs(const ZRollout& r, Eigen::MatrixXf& obs, Eigen::MatrixXf& torques) {
  const auto size = static_cast<Eigen::Index>(r.total_steps());
  obs.resize(r.obs_dim, size);
  torques.resize(1, size);
  Eigen::Index col = 0;
  for (const ZEpisode& e : r.episodes)
    for (std::int64_t t = 0; t < e.steps(); ++t, ++col) {
      obs.col(col) = Eigen::Map<const Eigen::VectorXf>(e.observations.data() + t * r.obs_dim, r.obs_dim);
      torques(0, col) = e.torques[static_cast<std::size_t>(t)];
    }
}

void expect_same_rollout(const ZRollout& a, const ZRollout& b) {
  EXPECT_EQ(a.source_model, b.source_model);
  EXPECT_EQ(a.algo, b.algo);
  EXPECT_EQ(a.policy, b.policy);
  EXPECT_EQ(a.seed, b.seed);
  EXPECT_EQ(a.embedding_layer, b.embedding_layer);
  EXPECT_EQ(a.obs_dim, b.obs_dim);
  EXPECT_EQ(a.discrete, b.discrete);
  EXPECT_EQ(a.action_torques, b.action_torques);
  EXPECT_EQ(a.pair_episode, b.pair_episode);
  EXPECT_EQ(a.pair_step, b.pair_step);
  ASSERT_EQ(a.episodes.size(), b.episodes.size());
  for (std::size_t i = 0; i < a.episodes.size(); ++i) {
    const ZEpisode &x = a.episodes[i], &y = b.episodes[i];
    EXPECT_EQ(x.id, y.id);
    EXPECT_EQ(x.observations, y.observations);
    EXPECT_EQ(x.actions, y.actions);
    EXPECT_EQ(x.torques, y.torques);
    EXPECT_EQ(x.rewards, y.rewards);
    EXPECT_EQ(x.terminations, y.terminations);
    EXPECT_EQ(x.truncations, y.truncations);
    // The file keeps the rewards; their float64 sum equals the float return the env accumulated to float rounding.
    EXPECT_NEAR(x.episode_return, y.episode_return, 1e-4 * (1 + std::abs(x.episode_return)));
  }
}

// ---- SourcePolicy --------------------------------------------------------------------------

TEST(SourcePolicyTest, ParsesWhatFitsTheSourceAndNamesTheProblemOtherwise) {
  EXPECT_EQ(SourcePolicy::parse("greedy", Algo::Dqn).kind, SourcePolicy::Kind::Greedy);
  EXPECT_EQ(SourcePolicy::parse("epsilon:0.25", Algo::Dqn).parameter, 0.25);
  EXPECT_EQ(SourcePolicy::parse("epsilon:0.25", Algo::Dqn).text(), "epsilon:0.25");
  EXPECT_EQ(SourcePolicy::parse("gaussian:0.1", Algo::Td3).text(), "gaussian:0.1");
  EXPECT_EQ(SourcePolicy::parse("gaussian:0", Algo::Ddpg).kind, SourcePolicy::Kind::Gaussian);
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("epsilon:1.5", Algo::Dqn); }, {"epsilon:1.5", "[0, 1]"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("epsilon:", Algo::Dqn); }, {"needs a number"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("epsilon:0.1x", Algo::Dqn); }, {"needs a number"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("gaussian:-1", Algo::Td3); }, {"negative"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("gaussian:0.1", Algo::Dqn); }, {"actor-critic", "dqn"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("epsilon:0.1", Algo::Td3); }, {"discrete", "td3"});
  expect_error<std::invalid_argument>([] { SourcePolicy::parse("boltzmann", Algo::Dqn); }, {"boltzmann", "unknown"});
}

// ---- sample_z and the Z file ---------------------------------------------------------------

TEST_F(ZFileTest, DqnZFileRoundTripsEveryArrayAndAttribute) {
  const SourceModel source = load_source_model(Sources::get().dqn());
  ZRollout rollout;
  const ZSet z = sample_z(source, 4, 11, "epsilon:0.2", &rollout);
  EXPECT_EQ(z.model_hash, source.model_hash);
  EXPECT_EQ(z.network_name, "q_network");
  EXPECT_EQ(z.source_task, "acrobot");
  EXPECT_EQ(z.embeddings.rows(), 16);
  EXPECT_EQ(z.embeddings.cols(), rollout.total_steps());
  EXPECT_EQ(rollout.policy, "epsilon:0.2");
  EXPECT_EQ(rollout.embedding_layer, 1);
  EXPECT_EQ(rollout.action_torques, (std::vector<double>{-1, 0, 1}));
  const fs::path path = file("z.h5");
  write_z_file(path, z, rollout);
  EXPECT_EQ(entries(), std::vector<std::string>{"z.h5"});

  const ZFile back = read_z_file(path);
  EXPECT_EQ(back.z.embeddings, z.embeddings);
  EXPECT_EQ(back.z.values, z.values);
  EXPECT_EQ(back.z.model_hash, z.model_hash);
  EXPECT_EQ(back.z.network_name, z.network_name);
  EXPECT_EQ(back.z.source_task, z.source_task);
  expect_same_rollout(back.rollout, rollout);
  const ZSet only = load_z_file(path);
  EXPECT_EQ(only.embeddings, z.embeddings);
  EXPECT_EQ(only.values, z.values);

  const h5::Group root = h5::File::open(path).root();
  EXPECT_EQ(root.attr_string("source_model"), source.path);
  EXPECT_EQ(root.attr_string("algo"), "dqn");
  EXPECT_EQ(root.attr_int("episodes"), 4);
  EXPECT_EQ(root.attr_int("seed"), 11);
  EXPECT_EQ(root.attr_int("total_episodes"), 4);
  EXPECT_EQ(root.attr_int("total_steps"), z.embeddings.cols());
  EXPECT_EQ(root.attr_string("dataset_id"), "qshape/acrobot-dqn-z-v0");
  EXPECT_EQ(root.attr_string("action_kind"), "discrete");
  EXPECT_EQ(root.attr_int("embedding_dim"), 16);
}

TEST_F(ZFileTest, ActorCriticZFileRoundTripsWithTheTorquesApplied) {
  const SourceModel source = load_source_model(Sources::get().td3());
  ZRollout rollout;
  const ZSet z = sample_z(source, 3, 5, "gaussian:0.3", &rollout);
  EXPECT_EQ(z.network_name, "critic_0");
  EXPECT_FALSE(rollout.discrete);
  EXPECT_EQ(z.embeddings.cols(), 3 * 200);  // Pendulum episodes always run to the time limit
  for (const ZEpisode& e : rollout.episodes) {
    EXPECT_TRUE(e.actions.empty());
    for (float t : e.torques) EXPECT_TRUE(t >= -2.0f && t <= 2.0f) << t;
  }
  const fs::path path = file("z.h5");
  write_z_file(path, z, rollout);
  const ZFile back = read_z_file(path);
  EXPECT_EQ(back.z.embeddings, z.embeddings);
  EXPECT_EQ(back.z.values, z.values);
  expect_same_rollout(back.rollout, rollout);
}

TEST_F(ZFileTest, EpisodesEndExactlyOnceAndZHasOnePairPerStep) {
  for (const fs::path& model : {Sources::get().dqn(), Sources::get().td3()}) {
    const SourceModel source = load_source_model(model);
    ZRollout r;
    const ZSet z = sample_z(source, 5, 2, "greedy", &r);
    ASSERT_EQ(r.episodes.size(), 5u);
    EXPECT_EQ(z.embeddings.cols(), r.total_steps());
    const int limit = source.takes_action() ? PendulumParams{}.time_limit : AcrobotParams{}.time_limit;
    for (const ZEpisode& e : r.episodes) {
      const auto t = static_cast<std::size_t>(e.steps());
      ASSERT_GE(t, 1u);
      EXPECT_LE(e.steps(), limit);
      EXPECT_EQ(e.observations.size(), (t + 1) * static_cast<std::size_t>(r.obs_dim));
      for (std::size_t k = 0; k + 1 < t; ++k) EXPECT_FALSE(e.terminations[k] || e.truncations[k]) << k;
      EXPECT_TRUE(e.terminations[t - 1] || e.truncations[t - 1]);
      EXPECT_EQ(e.truncations[t - 1] != 0, e.steps() == limit);
      double sum = 0;
      for (double rew : e.rewards) sum += rew;
      EXPECT_NEAR(sum, e.episode_return, 1e-4 * (1 + std::abs(sum)));
    }
  }
}

// The stored trajectories are what the environment did: replaying the stored
// actions in a fresh batch (same seed) reproduces every observation and reward.
TEST_F(ZFileTest, ReplayingTheStoredActionsReproducesTheTrajectories) {
  {
    const SourceModel source = load_source_model(Sources::get().dqn());
    ZRollout r;
    sample_z(source, 3, 9, "epsilon:0.3", &r);
    AcrobotBatch<float> env(3, 9, AcrobotParams{}, source.task.action_space);
    std::vector<std::int32_t> actions(3, 0);
    for (std::int64_t t = 0;; ++t) {
      bool any = false;
      for (std::size_t i = 0; i < 3; ++i) {
        const ZEpisode& e = r.episodes[i];
        if (t >= e.steps()) continue;
        any = true;
        for (std::size_t k = 0; k < 6; ++k)
          ASSERT_EQ(env.out.obs[k * 3 + i], e.observations[t * 6 + k]) << "episode " << i << " step " << t;
        actions[i] = static_cast<std::int32_t>(e.actions[t]);
      }
      if (!any) break;
      env.step(actions.data());
      for (std::size_t i = 0; i < 3; ++i) {
        const ZEpisode& e = r.episodes[i];
        if (t >= e.steps()) continue;
        EXPECT_EQ(env.out.reward[i], e.rewards[t]);
        if (t + 1 == e.steps()) {
          for (std::size_t k = 0; k < 6; ++k) EXPECT_EQ(env.out.final_obs[k * 3 + i], e.observations[(t + 1) * 6 + k]);
        }
      }
    }
  }
  {
    const SourceModel source = load_source_model(Sources::get().td3());
    ZRollout r;
    sample_z(source, 2, 9, "gaussian:0.5", &r);
    PendulumBatch<float> env(2, 9, PendulumParams{}, source.task.action_space);
    std::vector<float> torques(2);
    for (std::int64_t t = 0; t < 200; ++t) {
      for (std::size_t i = 0; i < 2; ++i) {
        for (std::size_t k = 0; k < 3; ++k)
          ASSERT_EQ(env.out.obs[k * 2 + i], r.episodes[i].observations[t * 3 + k]) << "episode " << i << " step " << t;
        torques[i] = r.episodes[i].torques[t];
      }
      env.step(torques.data());
      for (std::size_t i = 0; i < 2; ++i) EXPECT_EQ(env.out.reward[i], r.episodes[i].rewards[t]);
    }
    for (std::size_t i = 0; i < 2; ++i)
      for (std::size_t k = 0; k < 3; ++k) EXPECT_EQ(env.out.final_obs[k * 2 + i], r.episodes[i].observations[200 * 3 + k]);
  }
}

// z and q in the file are exactly what a fresh SourceModel::embed gives on the
// stored observations and actions (the same single batched forward pass).
TEST_F(ZFileTest, StoredEmbeddingsAndValuesEqualAFreshEmbedOfTheStoredPairs) {
  for (const fs::path& model : {Sources::get().dqn(), Sources::get().td3()}) {
    const SourceModel sampler = load_source_model(model);
    ZRollout r;
    const ZSet z = sample_z(sampler, 3, 4, sampler.takes_action() ? "gaussian:0.2" : "epsilon:0.1", &r);
    write_z_file(file("z.h5"), z, r);
    const ZFile back = read_z_file(file("z.h5"));
    const SourceModel fresh = load_source_model(model);
    Eigen::MatrixXf obs, torques, e, out;
    pair_inputs(back.rollout, obs, torques);
    // The critic read each torque in the source's scaled units.
    Eigen::MatrixXf units(fresh.takes_action() ? 1 : 0, obs.cols());
    for (Eigen::Index j = 0; j < units.cols() && fresh.takes_action(); ++j) units(0, j) = fresh.unit_action(torques(0, j));
    MlpScratch<float> scratch;
    fresh.embed(obs, units, e, out, scratch);
    EXPECT_EQ(e, back.z.embeddings) << model;
    EXPECT_EQ(obs, back.z.states) << model;
    if (fresh.takes_action()) {
      EXPECT_EQ(units, back.z.actions) << model;
    }
    Eigen::Index col = 0;
    for (const ZEpisode& ep : back.rollout.episodes)
      for (std::int64_t t = 0; t < ep.steps(); ++t, ++col)
        ASSERT_EQ(back.z.values(col), fresh.takes_action() ? out(0, col) : out(ep.actions[t], col)) << col;
  }
}

// "The potential of a target state equals the one computed by sample-z's
// network on the same input": ShapingPotential on the Z file's own
// observations (and torques) against (1/|Z|) sum_i cos(e, e_i) q_i in double
// from the stored embeddings. evaluate() embeds the same batch, so its z is
// the stored e exactly and the only difference is the folded form's rounding,
// bounded by (1.5 d + 4) u S (docs/potential.md).
TEST_F(ZFileTest, PotentialOfZsOwnStatesEqualsTheDoubleFormulaOnTheStoredEmbeddings) {
  for (const auto& [model, target] : {std::pair<fs::path, std::string>{Sources::get().dqn(), "acrobot-restricted"},
                                      {Sources::get().td3(), "pendulum-restricted"}}) {
    const SourceModel source = load_source_model(model);
    ZRollout r;
    write_z_file(file("z.h5"), sample_z(source, 2, 1, "greedy", &r), r);
    const ZFile zf = read_z_file(file("z.h5"));
    ShapingPotential potential(load_source_model(model), zf.z, task_by_name(target));
    Eigen::MatrixXf obs, torques;
    pair_inputs(zf.rollout, obs, torques);
    Eigen::VectorXf phi(obs.cols());
    potential.evaluate(obs, torques, phi);
    Eigen::VectorXd expected(obs.cols());
    kernels::potential_reference_double(expected, zf.z.embeddings, zf.z.embeddings, zf.z.values);
    const double d = static_cast<double>(zf.z.embeddings.rows());
    const double s = zf.z.values.cast<double>().cwiseAbs().mean();
    const double bound = (1.5 * d + 4) * kU * s;
    const double worst = (phi.cast<double>() - expected).cwiseAbs().maxCoeff();
    EXPECT_LE(worst, bound) << model << ": |Z| = " << obs.cols() << ", S = " << s;
    std::cout << model.filename() << ": max |Phi - Phi_double| over Z's own pairs " << worst << " (bound " << bound
              << ")\n";
  }
}

TEST_F(ZFileTest, SameSeedGivesAByteIdenticalFileAndAnotherSeedDoesNot) {
  const SourceModel source = load_source_model(Sources::get().dqn());
  for (const std::string name : {"a.h5", "b.h5"}) {
    ZRollout r;
    const ZSet z = sample_z(source, 3, 21, "epsilon:0.3", &r);
    write_z_file(file(name), z, r);
  }
  ZRollout r;
  write_z_file(file("c.h5"), sample_z(source, 3, 22, "epsilon:0.3", &r), r);
  EXPECT_EQ(read_bytes(file("a.h5")), read_bytes(file("b.h5")));
  EXPECT_NE(read_bytes(file("a.h5")), read_bytes(file("c.h5")));
  // The CLI writes the same file as the library.
  ASSERT_EQ(qshape("sample-z --model " + shell_quote(source.path) + " --episodes 3 --seed 21 --policy epsilon:0.3 "
                   "--out d.h5").exit_code, 0);
  const ZFile a = read_z_file(file("a.h5")), d = read_z_file(file("d.h5"));
  EXPECT_EQ(a.z.embeddings, d.z.embeddings);
  EXPECT_EQ(a.z.values, d.z.values);
}

TEST_F(ZFileTest, ReadersRefuseWhatIsNotAZFile) {
  expect_error<std::runtime_error>([&] { load_z_file(Sources::get().dqn()); },
                                   {Sources::get().dqn().string(), "qshape-run", "qshape-z"});
  std::ofstream(file("text.h5")) << "not HDF5\n";
  expect_error<std::runtime_error>([&] { load_z_file(file("text.h5")); }, {file("text.h5").string()});
  expect_error<std::runtime_error>([&] { read_z_file(file("missing.h5")); }, {file("missing.h5").string()});
  const SourceModel source = load_source_model(Sources::get().dqn());
  ZRollout r;
  ZSet z = sample_z(source, 1, 0, "greedy", &r);
  // A rollout that does not describe Z is refused before anything is written.
  r.pair_step.back() += 1;
  expect_error<std::invalid_argument>([&] { write_z_file(file("bad.h5"), z, r); }, {"episode-major"});
  EXPECT_FALSE(fs::exists(file("bad.h5")));
  REQUIRE_H5PY();
  r.pair_step.back() -= 1;
  write_z_file(file("v3.h5"), z, r);
  ASSERT_EQ(python("import sys, h5py\nh5py.File(sys.argv[1], 'r+').attrs['qshape_format_version'] = 3",
                   {file("v3.h5").string()}).exit_code, 0);
  expect_error<std::runtime_error>([&] { load_z_file(file("v3.h5")); }, {"v3.h5", "version 3", "newer"});
}

// ---- Minari layout, read with h5py ------------------------------------------------------------

const char* const kCheckMinari = R"(
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
a = f.attrs
assert a["qshape_format"] == "qshape-z" and a["qshape_format_version"] == 2
n, obs_dim, discrete = int(a["total_episodes"]), int(a["obs_dim"]), a["action_kind"] == "discrete"
assert n == a["episodes"] == len([k for k in f if k.startswith("episode_")])
steps = 0
for i in range(n):
    e = f[f"episode_{i}"]
    t = int(e.attrs["total_steps"])
    assert e.attrs["id"] == i and e.attrs["seed"] == a["seed"] and t >= 1
    assert e["observations"].shape == (t + 1, obs_dim) and e["observations"].dtype == np.float32
    if discrete:
        assert e["actions"].shape == (t,) and e["actions"].dtype == np.int64
        assert set(np.unique(e["actions"][()])) <= set(range(len(a["action_torques"])))
    else:
        assert e["actions"].shape == (t, 1) and e["actions"].dtype == np.float32
    assert e["rewards"].shape == (t,) and e["rewards"].dtype == np.float64
    for k in ("terminations", "truncations"):
        assert e[k].shape == (t,) and e[k].dtype == np.bool_, (k, e[k].dtype)
    done = e["terminations"][()] | e["truncations"][()]
    assert done[-1] and not done[:-1].any()
    steps += t
assert steps == a["total_steps"]
z = f["z"]
size, d = z["embeddings"].shape
assert size == steps and d == a["embedding_dim"] and z["embeddings"].dtype == np.float32
assert z["values"].shape == (size,) and z["episode"].shape == (size,) and z["step"].shape == (size,)
ep, st = z["episode"][()], z["step"][()]
expected = np.concatenate([np.arange(int(f[f"episode_{i}"].attrs["total_steps"])) for i in range(n)])
assert (st == expected).all() and (np.diff(ep) >= 0).all()
assert (np.bincount(ep, minlength=n) == [f[f"episode_{i}"].attrs["total_steps"] for i in range(n)]).all()
# The model hash, recomputed from the source run file (docs/hdf5_layout.md, "Z file").
src = h5py.File(sys.argv[2], "r")
net = src["model/" + a["network"]]
assert a["embedding_layer"] == net.attrs["embedding_layer"]
data = np.asarray(net.attrs["layer_sizes"], dtype="<i8").tobytes()
for k in range(len(net.attrs["layer_sizes"]) - 1):
    data += net[f"layer_{k}/weight"][()].astype("<f4").tobytes(order="F")
    data += net[f"layer_{k}/bias"][()].astype("<f4").tobytes()
h = 0xCBF29CE484222325
for byte in data:
    h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
assert a["model_hash"] == f"fnv1a64:{h:016x}", (a["model_hash"], h)
print("minari ok", n, steps)
)";

TEST_F(ZFileTest, H5pyReadsTheMinariLayout) {
  REQUIRE_H5PY();
  for (const auto& [model, policy] : {std::pair<fs::path, std::string>{Sources::get().dqn(), "epsilon:0.1"},
                                      {Sources::get().td3(), "gaussian:0.1"}}) {
    const CommandResult r =
        qshape("sample-z --model " + shell_quote(model.string()) + " --episodes 4 --policy " + policy + " --out z.h5");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const CommandResult check = python(kCheckMinari, {file("z.h5").string(), model.string()});
    EXPECT_EQ(check.exit_code, 0) << check.output;
    EXPECT_NE(check.output.find("minari ok 4"), std::string::npos) << check.output;
    fs::remove(file("z.h5"));
  }
}

// ---- The commands -----------------------------------------------------------------------------

TEST_F(ZFileTest, SampleZPrintsASummaryLine) {
  const SourceModel source = load_source_model(Sources::get().dqn());
  const CommandResult r = qshape("sample-z --model " + shell_quote(source.path) + " --episodes 2 --out z.h5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const ZFile zf = read_z_file(file("z.h5"));
  const std::string size = "|Z| = " + std::to_string(zf.z.embeddings.cols()) + " pairs, d = 16";
  EXPECT_NE(r.output.find(size), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(source.model_hash), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("mean return"), std::string::npos) << r.output;
  EXPECT_EQ(entries(), std::vector<std::string>{"z.h5"});
}

TEST_F(ZFileTest, SampleZRefusesBadInputAndWritesNothing) {
  const std::string model = shell_quote(Sources::get().dqn().string());
  std::ofstream(file("text.h5")) << "not HDF5\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"sample-z --model missing.h5 --out z.h5", "missing.h5"},
      {"sample-z --model text.h5 --out z.h5", "text.h5"},
      {"sample-z --model " + model + " --episodes 0 --out z.h5", "--episodes: must be at least 1, got 0"},
      {"sample-z --model " + model + " --episodes -3 --out z.h5", "got -3"},
      {"sample-z --model " + model + " --out nodir/z.h5", "nodir"},
      {"sample-z --model " + model + " --out .", "is a directory"},
      {"sample-z --model " + model + " --policy gaussian:0.1 --out z.h5", "gaussian:0.1"},
      {"sample-z --out z.h5", "--model"},
  };
  for (const auto& [args, message] : cases) {
    const CommandResult r = qshape(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << "\n" << r.output;
  }
  // The run file of another format as --model.
  ASSERT_EQ(qshape("sample-z --model " + model + " --episodes 1 --out z1.h5").exit_code, 0);
  const CommandResult foreign = qshape("sample-z --model z1.h5 --out z.h5");
  EXPECT_NE(foreign.exit_code, 0);
  EXPECT_NE(foreign.output.find("qshape-z"), std::string::npos) << foreign.output;
  EXPECT_EQ(entries(), (std::vector<std::string>{"text.h5", "z1.h5"}));
}

// Recomputes Phi over the potential file's grid with numpy in float64 from
// the weights in SOURCE.h5 and the arrays in Z.h5, and compares with qshape's
// phi and phi_explicit. Tolerance per query, with u = 2^-24 and S = mean |q_i|:
//   2 * dz / ||z|| * S + (2.5 d + 12) u S,
// where dz = (layers * (n_max + 2) u) * || |W| ... |W| |x| + |b| || bounds the
// float32 forward's error on z (the standard dot-product bound, layer by
// layer, n_max the widest fan-in), 2 dz / ||z|| bounds what it changes in
// each cosine, and (2.5 d + 12) u S is the sum of the two forms' bounds in
// docs/potential.md.
const char* const kRecomputePotential = R"(
import sys, h5py, numpy as np
u = 2.0 ** -24
src, zf, pf = (h5py.File(p, "r") for p in sys.argv[1:4])
assert pf.attrs["qshape_format"] == "qshape-potential" and pf.attrs["qshape_format_version"] == 1
assert pf.attrs["model_hash"] == zf.attrs["model_hash"]
net = src["model/" + zf.attrs["network"]]
sizes = list(net.attrs["layer_sizes"])
emb = int(net.attrs["embedding_layer"])
assert emb == zf.attrs["embedding_layer"] == len(sizes) - 3
E = zf["z/embeddings"][()].astype(np.float64)
q = zf["z/values"][()].astype(np.float64)
N = int(pf.attrs["grid"])
a0, a1, states = pf["axis_0"][()], pf["axis_1"][()], pf["states"][()]
assert states.shape == (N * N, sizes[0] - (1 if pf.attrs["takes_action"] else 0))
i, j = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
if states.shape[1] == 3:
    want = np.stack([np.cos(a0[i]), np.sin(a0[i]), a1[j]], axis=-1)
else:
    z0 = np.zeros_like(a0[i])
    want = np.stack([np.cos(a0[i]), np.sin(a0[i]), np.cos(a1[j]), np.sin(a1[j]), z0, z0], axis=-1)
assert (states == want.reshape(N * N, -1).astype(np.float32)).all()
X = states.astype(np.float64)
if pf.attrs["takes_action"]:
    t = pf["source_actions"][()].astype(np.float64)   # the torques in the source critic's scaled units
    M = len(t)
    X = np.concatenate([np.repeat(X, M, axis=0), np.tile(t, N * N)[:, None]], axis=1)
    shape = (N, N, M)
else:
    shape = (N, N)
h, habs = X.T, np.abs(X.T)
for k in range(emb + 1):
    W, b = net[f"layer_{k}/weight"][()].astype(np.float64), net[f"layer_{k}/bias"][()].astype(np.float64)
    h = np.maximum(W @ h + b[:, None], 0)
    habs = np.abs(W) @ habs + np.abs(b)[:, None]
norm_e = np.linalg.norm(E, axis=1)
unit_e = np.divide(E, norm_e[:, None], out=np.zeros_like(E), where=norm_e[:, None] > 0)
norm_z = np.linalg.norm(h, axis=0)
cos = np.divide(unit_e @ h, norm_z, out=np.zeros((len(q), h.shape[1])), where=norm_z > 0)
phi64 = (q @ cos) / len(q)
S, d = np.abs(q).mean(), E.shape[1]
dz = (emb + 1) * (max(sizes[:emb + 1]) + 2) * u * np.linalg.norm(habs, axis=0)
with np.errstate(divide="ignore", invalid="ignore"):
    tol = np.where(norm_z > 0, 2 * dz / norm_z * S, np.inf) + (2.5 * d + 12) * u * S
worst = 0.0
for name in ("phi", "phi_explicit"):
    phi = pf[name][()]
    assert phi.shape == shape and phi.dtype == np.float32, (name, phi.shape, shape)
    err = np.abs(phi.reshape(-1).astype(np.float64) - phi64)
    ratio = float(np.max(err / tol))
    worst = max(worst, float(err.max()))
    assert ratio <= 1, (name, ratio, float(err.max()))
    print(name, "max abs error", float(err.max()), "max error/tolerance", ratio)
diff = np.abs(pf["phi"][()].astype(np.float64) - pf["phi_explicit"][()]).max()
assert diff <= pf.attrs["difference_bound"] and diff == pf.attrs["max_abs_difference"]
print("recompute ok", worst, "S", S)
)";

TEST_F(ZFileTest, PotentialFileAgreesWithNumpyRecomputingTheFormulaFromTheFiles) {
  REQUIRE_H5PY();
  struct Case {
    fs::path model;
    std::string target, policy, extra;
  };
  for (const Case& c : {Case{Sources::get().dqn(), "acrobot-restricted", "epsilon:0.1", "--grid 17"},
                        Case{Sources::get().td3(), "pendulum-restricted", "gaussian:0.1", "--grid 15 --actions 5"},
                        Case{Sources::get().td3(), "pendulum-disjoint", "greedy", "--grid 9 --actions 4"}}) {
    const std::string model = shell_quote(c.model.string());
    ASSERT_EQ(qshape("sample-z --model " + model + " --episodes 3 --policy " + c.policy + " --out z.h5").exit_code, 0);
    const CommandResult r =
        qshape("potential --model " + model + " --z z.h5 --task " + c.target + " --out phi.h5 " + c.extra);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("phi.h5: Phi of"), std::string::npos) << r.output;
    const CommandResult check = python(kRecomputePotential, {c.model.string(), file("z.h5").string(), file("phi.h5").string()});
    EXPECT_EQ(check.exit_code, 0) << c.target << "\n" << check.output;
    EXPECT_NE(check.output.find("recompute ok"), std::string::npos) << check.output;
    std::cout << c.target << ": " << check.output;
    const h5::Group root = h5::File::open(file("phi.h5")).root();
    EXPECT_EQ(root.attr_string("task"), c.target);
    EXPECT_EQ(root.attr_string("model_hash"), load_source_model(c.model).model_hash);
    EXPECT_NE(root.attr_string("formula").find("cos"), std::string::npos);
    fs::remove(file("z.h5"));
    fs::remove(file("phi.h5"));
  }
}

// For a union of intervals, the M torques are evenly spaced along the
// intervals laid end to end (UnitActionMap at y = linspace(-1, 1, M)).
TEST_F(ZFileTest, PotentialTorquesSpreadOverTheUnionOfIntervals) {
  const std::string model = shell_quote(Sources::get().td3().string());
  ASSERT_EQ(qshape("sample-z --model " + model + " --episodes 1 --out z.h5").exit_code, 0);
  ASSERT_EQ(qshape("potential --model " + model + " --z z.h5 --task pendulum-disjoint --out phi.h5 --grid 3 "
                   "--actions 5").exit_code, 0);
  const auto torques = h5::File::open(file("phi.h5")).root().read_1d<float>("torques");
  EXPECT_EQ(torques, (std::vector<float>{-2.0f, -1.5f, -1.0f, 1.5f, 2.0f}));
}

TEST_F(ZFileTest, PotentialRefusesMismatchesNamingBothSides) {
  const SourceModel dqn = load_source_model(Sources::get().dqn());
  const SourceModel other = load_source_model(Sources::get().dqn_other());
  ASSERT_NE(dqn.model_hash, other.model_hash);
  ZRollout r;
  write_z_file(file("z_other.h5"), sample_z(other, 1, 0, "greedy", &r), r);
  write_z_file(file("z.h5"), sample_z(dqn, 1, 0, "greedy", &r), r);
  // Library: a Z of another model, and a task of another family.
  expect_error<std::invalid_argument>(
      [&] { ShapingPotential(dqn, load_z_file(file("z_other.h5")), task_by_name("acrobot-restricted")); },
      {dqn.model_hash, other.model_hash});
  expect_error<std::invalid_argument>([&] { ShapingPotential(dqn, load_z_file(file("z.h5")), task_by_name("pendulum")); },
                                      {"'pendulum'", "'acrobot'"});
  // The command says the same.
  const std::string model = shell_quote(dqn.path);
  CommandResult c = qshape("potential --model " + model + " --z z_other.h5 --task acrobot-restricted --out phi.h5");
  EXPECT_NE(c.exit_code, 0);
  EXPECT_NE(c.output.find(dqn.model_hash), std::string::npos) << c.output;
  EXPECT_NE(c.output.find(other.model_hash), std::string::npos) << c.output;
  c = qshape("potential --model " + model + " --z z.h5 --task pendulum --out phi.h5");
  EXPECT_NE(c.exit_code, 0);
  EXPECT_NE(c.output.find("'pendulum'"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("'acrobot'"), std::string::npos) << c.output;
  EXPECT_FALSE(fs::exists(file("phi.h5")));
}

TEST_F(ZFileTest, PotentialRefusesBadInputAndWritesNothing) {
  const std::string model = shell_quote(Sources::get().dqn().string());
  ASSERT_EQ(qshape("sample-z --model " + model + " --episodes 1 --out z.h5").exit_code, 0);
  const std::string base = "potential --model " + model + " --z z.h5 ";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {base + "--task acrobot --out phi.h5 --grid 1", "--grid: must be at least 2, got 1"},
      {base + "--task acrobot --out phi.h5 --actions 0", "--actions: must be at least 1, got 0"},
      {base + "--task nosuchtask --out phi.h5", "nosuchtask"},
      {base + "--task acrobot --out nodir/phi.h5", "nodir"},
      {"potential --model " + model + " --z missing.h5 --task acrobot --out phi.h5", "missing.h5"},
      {"potential --model z.h5 --z z.h5 --task acrobot --out phi.h5", "qshape-run"},
      {"potential --model " + model + " --z " + model + " --task acrobot --out phi.h5", "qshape-z"},
      {base + "--out phi.h5", "--task"},
  };
  for (const auto& [args, message] : cases) {
    const CommandResult r = qshape(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << "\n" << r.output;
  }
  EXPECT_EQ(entries(), std::vector<std::string>{"z.h5"});
}

TEST_F(ZFileTest, PlotScriptDrawsAPng) {
  if (std::system("/usr/bin/python3 -c 'import h5py, matplotlib' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "no /usr/bin/python3 with h5py and matplotlib";
  const std::string script = shell_quote(std::string(QSHAPE_TOOLS_DIR) + "/plot_potential.py");
  for (const auto& [model, task] : {std::pair<fs::path, std::string>{Sources::get().dqn(), "acrobot-restricted"},
                                    {Sources::get().td3(), "pendulum-restricted"}}) {
    const std::string m = shell_quote(model.string());
    ASSERT_EQ(qshape("sample-z --model " + m + " --episodes 1 --force --out z.h5").exit_code, 0);
    ASSERT_EQ(qshape("potential --model " + m + " --z z.h5 --task " + task + " --force --out phi.h5 --grid 11").exit_code,
              0);
    const CommandResult r = run_command("cd " + shell_quote(dir().string()) + " && /usr/bin/python3 " + script +
                                        " phi.h5 --out phi.png");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string png = read_bytes(file("phi.png"));
    ASSERT_GT(png.size(), 8u);
    EXPECT_EQ(png.substr(1, 3), "PNG");
    fs::remove(file("phi.png"));
  }
}

}  // namespace
}  // namespace qshape
