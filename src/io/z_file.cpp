#include "qshape/io/z_file.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <system_error>
#include <type_traits>

#include "qshape/envs/acrobot.hpp"
#include "qshape/agents/actor_critic.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/core/rng.hpp"

namespace qshape {

namespace {


// Parses all of `text` as a finite double; false otherwise.
bool parse_double(const std::string& text, double& value) {
  if (text.empty()) return false;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  return error == std::errc() && end == text.data() + text.size() && std::isfinite(value);
}

// Shortest text that reads back as `value`.
std::string double_text(double value) {
  char buffer[64];
  const auto [end, error] = std::to_chars(buffer, buffer + sizeof buffer, value);
  return error == std::errc() ? std::string(buffer, end) : std::to_string(value);
}

// Observation column i of a feature-major batch (obs[k * n + i]) appended to `out`.
template <class Real>
void append_column(std::vector<float>& out, const Column<Real>& obs, std::size_t obs_dim, std::size_t n,
                   std::size_t i) {
  for (std::size_t k = 0; k < obs_dim; ++k) out.push_back(static_cast<float>(obs[k * n + i]));
}

// A feature-major batch column block as an (obs_dim x n) matrix.
Eigen::MatrixXf batch_matrix(const Column<float>& obs, std::size_t obs_dim, std::size_t n) {
  return Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      obs.data(), static_cast<Eigen::Index>(obs_dim), static_cast<Eigen::Index>(n));
}

// Steps `env` until each of its n environments finished its first episode,
// choosing actions with choose(obs matrix, actions, torques) and recording
// each environment's first episode into episodes[i]; later episodes of an
// environment (after the auto-reset) are ignored.
template <class Env, class Action, class Choose>
void roll_out(Env& env, std::vector<ZEpisode>& episodes, Choose&& choose) {
  const std::size_t n = env.size();
  const std::size_t obs_dim = Env::kObsDim;
  std::vector<bool> finished(n, false);
  std::size_t remaining = n;
  std::vector<Action> actions(n);
  std::vector<float> torques(n);
  for (std::size_t i = 0; i < n; ++i) {
    episodes[i].id = static_cast<std::int64_t>(i);
    append_column(episodes[i].observations, env.out.obs, obs_dim, n, i);
  }
  while (remaining > 0) {
    choose(batch_matrix(env.out.obs, obs_dim, n), actions, torques);
    env.step(actions.data());
    for (std::size_t i = 0; i < n; ++i) {
      if (finished[i]) continue;
      ZEpisode& e = episodes[i];
      if constexpr (std::is_integral_v<Action>) e.actions.push_back(actions[i]);
      e.torques.push_back(torques[i]);
      e.rewards.push_back(static_cast<double>(env.out.reward[i]));
      e.terminations.push_back(env.out.terminated[i]);
      e.truncations.push_back(env.out.truncated[i]);
      const bool done = env.out.terminated[i] || env.out.truncated[i];
      append_column(e.observations, done ? env.out.final_obs : env.out.obs, obs_dim, n, i);
      if (done) {
        e.episode_return = static_cast<double>(env.out.final_return[i]);
        finished[i] = true;
        --remaining;
      }
    }
  }
}

// Throws naming `where` unless the rollout describes a Z of `size` pairs.
void check_rollout(const ZRollout& r, Eigen::Index size, const std::string& where) {
  const auto fail = [&](const std::string& what) { throw std::invalid_argument(where + ": " + what); };
  if (r.obs_dim <= 0) fail("obs_dim must be positive, got " + std::to_string(r.obs_dim));
  if (r.total_steps() != size)
    fail("the episodes hold " + std::to_string(r.total_steps()) + " steps, Z has " + std::to_string(size) + " pairs");
  if (static_cast<Eigen::Index>(r.pair_episode.size()) != size || static_cast<Eigen::Index>(r.pair_step.size()) != size)
    fail("pair_episode and pair_step must have " + std::to_string(size) + " entries");
  for (std::size_t e = 0; e < r.episodes.size(); ++e) {
    const ZEpisode& ep = r.episodes[e];
    const auto t = static_cast<std::size_t>(ep.steps());
    if (ep.id != static_cast<std::int64_t>(e)) fail("episode " + std::to_string(e) + " has id " + std::to_string(ep.id));
    if (t == 0) fail("episode " + std::to_string(e) + " has no steps");
    if (ep.observations.size() != (t + 1) * static_cast<std::size_t>(r.obs_dim) || ep.torques.size() != t ||
        ep.terminations.size() != t || ep.truncations.size() != t || (r.discrete && ep.actions.size() != t))
      fail("episode " + std::to_string(e) + ": arrays of inconsistent lengths");
  }
  std::size_t i = 0;
  for (const ZEpisode& ep : r.episodes)
    for (std::int64_t t = 0; t < ep.steps(); ++t, ++i)
      if (r.pair_episode[i] != ep.id || r.pair_step[i] != t)
        fail("pair " + std::to_string(i) + " is not (episode " + std::to_string(ep.id) + ", step " +
             std::to_string(t) + "): pairs must be episode-major");
}

// Reads a string attribute that must be one of `allowed`.
std::string attr_one_of(const h5::Node& node, const std::string& name, std::initializer_list<std::string> allowed) {
  const std::string value = node.attr_string(name);
  if (std::find(allowed.begin(), allowed.end(), value) == allowed.end())
    throw std::runtime_error(node.describe() + ": attribute " + name + " = '" + value + "' is not supported");
  return value;
}

// Creates a dataset of any rank through the raw C API, as hdf5_io.hpp does
// (missing intermediate groups created, object times untracked).
void create_raw(const h5::Group& group, const std::string& name, hid_t type, const h5::Shape& shape,
                const void* data) {
  if (group.exists(name)) throw std::runtime_error(group.describe() + ": cannot create dataset '" + name + "': it exists");
  const std::vector<hsize_t> dims(shape.begin(), shape.end());
  const h5::DataspaceHandle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
  const h5::PropertyListHandle lcpl(H5Pcreate(H5P_LINK_CREATE));
  H5Pset_create_intermediate_group(lcpl.get(), 1);
  const h5::PropertyListHandle dcpl(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl.get(), 0);
  const h5::ObjectHandle dataset(
      H5Dcreate2(group.id(), name.c_str(), type, space.get(), lcpl.get(), dcpl.get(), H5P_DEFAULT));
  if (!dataset) throw std::runtime_error(group.describe() + ": cannot create dataset '" + name + "'");
  const std::size_t count = std::accumulate(shape.begin(), shape.end(), std::size_t{1}, std::multiplies<>());
  if (count > 0 && H5Dwrite(dataset.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    throw std::runtime_error(group.describe() + ": cannot write dataset '" + name + "'");
}

// numpy's bool as h5py stores it: an int8 enum {FALSE = 0, TRUE = 1}.
h5::DatatypeHandle bool_type() {
  h5::DatatypeHandle type(H5Tenum_create(H5T_NATIVE_INT8));
  const std::int8_t no = 0, yes = 1;
  H5Tenum_insert(type.get(), "FALSE", &no);
  H5Tenum_insert(type.get(), "TRUE", &yes);
  return type;
}

std::string episode_name(std::int64_t id) { return "episode_" + std::to_string(id); }

}  // namespace

// ---- SourcePolicy ------------------------------------------------------------------

SourcePolicy SourcePolicy::parse(const std::string& text, const std::string& algo) {
  const bool discrete = algo == "dqn";
  const std::string accepted = discrete ? "greedy or epsilon:<eps in [0, 1]>" : "greedy or gaussian:<std >= 0>";
  const auto fail = [&](const std::string& why) -> SourcePolicy {
    throw std::invalid_argument("policy '" + text + "' " + why + " (" + algo + " sources accept " + accepted + ")");
  };
  if (text == "greedy") return {Kind::Greedy, 0};
  const auto colon = text.find(':');
  const std::string name = text.substr(0, colon);
  double value = 0;
  if (name != "epsilon" && name != "gaussian") return fail("is unknown");
  if (colon == std::string::npos || !parse_double(text.substr(colon + 1), value))
    return fail("needs a number after '" + name + ":'");
  if (name == "epsilon") {
    if (!discrete) return fail("needs a discrete (dqn) source");
    if (value < 0 || value > 1) return fail("has epsilon outside [0, 1]");
    return {Kind::Epsilon, value};
  }
  if (discrete) return fail("needs an actor-critic (td3, ddpg) source");
  if (value < 0) return fail("has a negative std");
  return {Kind::Gaussian, value};
}

std::string SourcePolicy::text() const {
  switch (kind) {
    case Kind::Greedy: return "greedy";
    case Kind::Epsilon: return "epsilon:" + double_text(parameter);
    case Kind::Gaussian: return "gaussian:" + double_text(parameter);
  }
  return "greedy";
}

// ---- ZRollout -----------------------------------------------------------------------

std::int64_t ZRollout::total_steps() const {
  std::int64_t steps = 0;
  for (const ZEpisode& e : episodes) steps += e.steps();
  return steps;
}

double ZRollout::mean_return() const {
  if (episodes.empty()) return std::nan("");
  double sum = 0;
  for (const ZEpisode& e : episodes) sum += e.episode_return;
  return sum / static_cast<double>(episodes.size());
}

// ---- sample_z -------------------------------------------------------------------------

ZSet sample_z(const SourceModel& source, std::int64_t episodes, std::uint64_t seed, const std::string& policy_text,
              ZRollout* rollout_out) {
  if (episodes <= 0 || episodes > kMaxZEpisodes)
    throw std::invalid_argument("sample_z: episodes must be in [1, " + std::to_string(kMaxZEpisodes) + "], got " +
                                std::to_string(episodes));
  const SourcePolicy policy = SourcePolicy::parse(policy_text, source.info.algo);
  const auto n = static_cast<std::size_t>(episodes);
  const Task& task = source.task;
  ZRollout r;
  r.source_model = source.path;
  r.algo = source.info.algo;
  r.policy = policy.text();
  r.seed = seed;
  r.embedding_layer = source.embedding_net.num_layers() - 2;
  r.obs_dim = source.obs_dim();
  r.discrete = !source.takes_action();
  r.episodes.resize(n);
  std::vector<RandomStream> rngs;
  for (std::size_t i = 0; i < n; ++i) rngs.emplace_back(stream_key(seed, i, kSampleZDomain));
  MlpScratch<float> scratch;

  if (!source.takes_action()) {
    // DQN: argmax Q (lowest index on ties), or epsilon-greedy.
    if (task.family != EnvFamily::Acrobot || !task.action_space.is_discrete())
      throw std::invalid_argument("sample_z: dqn source " + source.path + " on task '" + task.name +
                                  "' needs a discrete Acrobot task");
    const auto num_actions = static_cast<Eigen::Index>(task.action_space.num_actions());
    if (source.embedding_net.output_size() != num_actions)
      throw std::invalid_argument("sample_z: " + source.path + ": the Q-network has " +
                                  std::to_string(source.embedding_net.output_size()) + " outputs, task '" + task.name +
                                  "' has " + std::to_string(num_actions) + " actions");
    r.action_torques = task.action_space.torques();
    AcrobotBatch<float> env(n, seed, AcrobotParams{}, task.action_space);
    Eigen::MatrixXf values(num_actions, static_cast<Eigen::Index>(n));
    roll_out<AcrobotBatch<float>, std::int32_t>(
        env, r.episodes, [&](const Eigen::MatrixXf& obs, std::vector<std::int32_t>& actions, std::vector<float>& torques) {
          source.embedding_net.infer(obs, values, scratch);
          for (std::size_t i = 0; i < n; ++i) {
            Eigen::Index best;
            values.col(static_cast<Eigen::Index>(i)).maxCoeff(&best);
            if (policy.kind == SourcePolicy::Kind::Epsilon && rngs[i].next_unit() < policy.parameter)
              best = static_cast<Eigen::Index>(rngs[i].next_below(static_cast<std::uint64_t>(num_actions)));
            actions[i] = static_cast<std::int32_t>(best);
            torques[i] = static_cast<float>(r.action_torques[static_cast<std::size_t>(best)]);
          }
        });
  } else {
    // Actor-critic: y = tanh(actor(s)) (+ Gaussian noise, clipped to [-1, 1]), torque = map(y).
    if (task.family != EnvFamily::Pendulum || task.action_space.is_discrete())
      throw std::invalid_argument("sample_z: " + r.algo + " source " + source.path + " on task '" + task.name +
                                  "' needs a continuous Pendulum task");
    const Mlp<float>& actor = *source.actor;
    if (actor.input_size() != r.obs_dim || actor.output_size() != 1)
      throw std::invalid_argument("sample_z: " + source.path + ": the actor " + std::to_string(actor.input_size()) +
                                  " -> " + std::to_string(actor.output_size()) + " does not fit task '" + task.name +
                                  "'");
    const UnitActionMap map(task);
    PendulumBatch<float> env(n, seed, PendulumParams{}, task.action_space);
    Eigen::MatrixXf y(1, static_cast<Eigen::Index>(n));
    roll_out<PendulumBatch<float>, float>(
        env, r.episodes, [&](const Eigen::MatrixXf& obs, std::vector<float>& actions, std::vector<float>& torques) {
          actor_unit_actions<float>(actor, obs, y, scratch);
          for (std::size_t i = 0; i < n; ++i) {
            double yi = y(0, static_cast<Eigen::Index>(i));
            if (policy.kind == SourcePolicy::Kind::Gaussian)
              yi = std::clamp(yi + policy.parameter * rngs[i].next_normal(), -1.0, 1.0);
            torques[i] = actions[i] = static_cast<float>(map.torque(yi));
          }
        });
  }

  // Every pair, episode-major, through one batched forward of the embedding network.
  const auto size = static_cast<Eigen::Index>(r.total_steps());
  Eigen::MatrixXf obs(r.obs_dim, size), units(source.takes_action() ? 1 : 0, size);
  r.pair_episode.reserve(static_cast<std::size_t>(size));
  r.pair_step.reserve(static_cast<std::size_t>(size));
  Eigen::Index col = 0;
  for (const ZEpisode& e : r.episodes)
    for (std::int64_t t = 0; t < e.steps(); ++t, ++col) {
      obs.col(col) = Eigen::Map<const Eigen::VectorXf>(e.observations.data() + t * r.obs_dim, r.obs_dim);
      if (source.takes_action()) units(0, col) = source.unit_action(e.torques[static_cast<std::size_t>(t)]);
      r.pair_episode.push_back(e.id);
      r.pair_step.push_back(t);
    }
  ZSet z{.embeddings = {}, .values = Eigen::VectorXf(size), .states = obs, .actions = units,
         .model_hash = source.model_hash, .network_name = source.network_name, .source_task = task.name};
  Eigen::MatrixXf out;
  source.embed(obs, units, z.embeddings, out, scratch);
  col = 0;
  for (const ZEpisode& e : r.episodes)
    for (std::int64_t t = 0; t < e.steps(); ++t, ++col)
      z.values(col) = source.takes_action() ? out(0, col) : out(e.actions[static_cast<std::size_t>(t)], col);
  if (rollout_out != nullptr) *rollout_out = std::move(r);
  return z;
}

// ---- Z file ----------------------------------------------------------------------------

void write_z_file(const std::string& path, const ZSet& z, const ZRollout& r) {
  const Eigen::Index size = z.embeddings.cols(), d = z.embeddings.rows();
  if (z.values.size() != size)
    throw std::invalid_argument("write_z_file " + path + ": " + std::to_string(z.values.size()) + " values for " +
                                std::to_string(size) + " embeddings");
  check_rollout(r, size, "write_z_file " + path);
  h5::AtomicFileWriter writer(path);
  const h5::Group root = writer.root();
  h5::write_format(root, kZFormat, kZFormatVersion);
  // Minari's root attributes.
  root.set_attr_int("total_episodes", static_cast<std::int64_t>(r.episodes.size()));
  root.set_attr_int("total_steps", r.total_steps());
  root.set_attr_string("dataset_id", "qshape/" + z.source_task + "-" + r.algo + "-z-v0");
  // Ours: where Z came from.
  root.set_attr_string("model_hash", z.model_hash);
  root.set_attr_string("network", z.network_name);
  root.set_attr_int("embedding_layer", r.embedding_layer);
  root.set_attr_string("source_model", r.source_model);
  root.set_attr_string("source_task", z.source_task);
  root.set_attr_string("algo", r.algo);
  root.set_attr_string("policy", r.policy);
  root.set_attr_int("episodes", static_cast<std::int64_t>(r.episodes.size()));
  root.set_attr_int("seed", static_cast<std::int64_t>(r.seed));
  root.set_attr_int("obs_dim", r.obs_dim);
  root.set_attr_int("embedding_dim", d);
  root.set_attr_string("action_kind", r.discrete ? "discrete" : "continuous");
  if (r.discrete) root.set_attr_doubles("action_torques", r.action_torques);
  root.set_attr_double("mean_return", r.mean_return());

  const auto od = static_cast<std::size_t>(r.obs_dim);
  for (const ZEpisode& e : r.episodes) {
    const h5::Group g = root.create_group(episode_name(e.id));
    const auto t = static_cast<std::size_t>(e.steps());
    g.set_attr_int("id", e.id);
    g.set_attr_int("total_steps", e.steps());
    g.set_attr_int("seed", static_cast<std::int64_t>(r.seed));
    g.set_attr_double("episode_return", e.episode_return);
    g.write<float>("observations", e.observations, t + 1, od);
    if (r.discrete)
      g.write<std::int64_t>("actions", e.actions);
    else
      g.write<float>("actions", e.torques, t, 1);
    g.write<double>("rewards", e.rewards);
    h5x::write_bool(g, "terminations", e.terminations);
    h5x::write_bool(g, "truncations", e.truncations);
  }

  const h5::Group zg = root.create_group("z");
  // E (d x |Z|, column-major) is, in memory, the row-major (|Z|, d) array with row i = e_i.
  zg.write<float>("embeddings", std::span<const float>(z.embeddings.data(), static_cast<std::size_t>(z.embeddings.size())),
                  static_cast<std::size_t>(size), static_cast<std::size_t>(d));
  zg.write<float>("values", std::span<const float>(z.values.data(), static_cast<std::size_t>(size)));
  zg.write<std::int64_t>("episode", r.pair_episode);
  zg.write<std::int64_t>("step", r.pair_step);
  // s_i and a_i, as the embedding network read them (row i = pair i).
  if (z.states.cols() == size && z.states.rows() == r.obs_dim)
    zg.write<float>("states", std::span<const float>(z.states.data(), static_cast<std::size_t>(z.states.size())),
                    static_cast<std::size_t>(size), od);
  if (!r.discrete && z.actions.cols() == size && z.actions.rows() == 1)
    zg.write<float>("actions", std::span<const float>(z.actions.data(), static_cast<std::size_t>(size)));
  writer.commit();
}

namespace {

// The root of an opened Z file, checked for the format.
ZSet read_z_set(const h5::Group& root) {
  const std::int64_t version = h5::check_format(root, kZFormat, 1, kZFormatVersion);
  ZSet z;
  z.model_hash = root.attr_string("model_hash");
  z.network_name = attr_one_of(root, "network", {"q_network", "critic_0"});
  z.source_task = root.attr_string("source_task");
  const auto e = root.read_2d<float>("z/embeddings");
  if (e.rows == 0 || e.cols == 0)
    throw std::runtime_error(root.describe() + ": z/embeddings is empty (" + std::to_string(e.rows) + " x " +
                             std::to_string(e.cols) + ")");
  z.embeddings = Eigen::Map<const Eigen::MatrixXf>(e.values.data(), static_cast<Eigen::Index>(e.cols),
                                                   static_cast<Eigen::Index>(e.rows));
  z.values.resize(static_cast<Eigen::Index>(e.rows));
  root.read_into<float>("z/values", std::span<float>(z.values.data(), e.rows), {e.rows});
  // A NaN or an infinity would make every potential built from Z non-finite.
  if (!z.embeddings.allFinite())
    throw std::runtime_error(root.describe() + ": z/embeddings holds non-finite values (NaN or inf)");
  if (!z.values.allFinite())
    throw std::runtime_error(root.describe() + ": z/values holds non-finite values (NaN or inf)");
  if (root.attr_string("algo") != "dqn" && version < 2)
    throw std::runtime_error(root.describe() + ": a Z of format version 1 from an actor-critic source, whose "
                             "embeddings read torques in N m; sample Z again from a source of this qshape");
  if (root.exists("z/states")) {
    const std::int64_t dim = root.attr_int("obs_dim");
    if (dim < 1 || dim > 1024) throw std::runtime_error(root.describe() + ": obs_dim " + std::to_string(dim) + " is out of range");
    const auto obs_dim = static_cast<std::size_t>(dim);
    z.states.resize(static_cast<Eigen::Index>(obs_dim), static_cast<Eigen::Index>(e.rows));
    root.read_into<float>("z/states", std::span<float>(z.states.data(), obs_dim * e.rows), {e.rows, obs_dim});
  }
  if (root.exists("z/actions")) {
    z.actions.resize(1, static_cast<Eigen::Index>(e.rows));
    root.read_into<float>("z/actions", std::span<float>(z.actions.data(), e.rows), {e.rows});
  }
  if (!z.states.allFinite() || !z.actions.allFinite())
    throw std::runtime_error(root.describe() + ": z/states or z/actions holds non-finite values (NaN or inf)");
  return z;
}

}  // namespace

ZSet load_z_file(const std::string& path) {
  const h5::File file = h5::File::open(path);
  return read_z_set(file.root());
}

ZFile read_z_file(const std::string& path) {
  const h5::File file = h5::File::open(path);
  const h5::Group root = file.root();
  ZFile out{read_z_set(root), {}};
  ZRollout& r = out.rollout;
  const auto size = static_cast<std::size_t>(out.z.embeddings.cols());
  r.source_model = root.attr_string("source_model");
  r.algo = attr_one_of(root, "algo", {"dqn", "td3", "ddpg"});
  r.policy = root.attr_string("policy");
  r.seed = static_cast<std::uint64_t>(root.attr_int("seed"));
  r.embedding_layer = root.attr_int("embedding_layer");
  r.obs_dim = root.attr_int("obs_dim");
  r.discrete = attr_one_of(root, "action_kind", {"discrete", "continuous"}) == "discrete";
  if (r.discrete) r.action_torques = root.attr_doubles("action_torques");
  if (r.obs_dim <= 0) throw std::runtime_error(root.describe() + ": obs_dim must be positive");
  const std::int64_t count = root.attr_int("total_episodes");
  if (count <= 0) throw std::runtime_error(root.describe() + ": total_episodes must be positive");
  const auto od = static_cast<std::size_t>(r.obs_dim);
  for (std::int64_t id = 0; id < count; ++id) {
    const h5::Group g = root.open_group(episode_name(id));
    ZEpisode e;
    e.id = g.attr_int("id");
    const std::int64_t steps = g.attr_int("total_steps");
    if (e.id != id || steps <= 0)
      throw std::runtime_error(g.describe() + ": id " + std::to_string(e.id) + " and total_steps " +
                               std::to_string(steps) + " do not fit");
    const auto t = static_cast<std::size_t>(steps);
    e.observations.resize((t + 1) * od);
    g.read_into<float>("observations", e.observations, {t + 1, od});
    e.torques.resize(t);
    if (r.discrete) {
      e.actions.resize(t);
      g.read_into<std::int64_t>("actions", e.actions, {t});
      for (std::size_t k = 0; k < t; ++k) {
        const auto a = e.actions[k];
        if (a < 0 || static_cast<std::size_t>(a) >= r.action_torques.size())
          throw std::runtime_error(g.describe() + ": action " + std::to_string(a) + " is not in the torque table");
        e.torques[k] = static_cast<float>(r.action_torques[static_cast<std::size_t>(a)]);
      }
    } else {
      g.read_into<float>("actions", e.torques, {t, 1});
    }
    e.rewards.resize(t);
    g.read_into<double>("rewards", e.rewards, {t});
    e.terminations = h5x::read_bool(g, "terminations");
    e.truncations = h5x::read_bool(g, "truncations");
    if (e.terminations.size() != t || e.truncations.size() != t)
      throw std::runtime_error(g.describe() + ": terminations and truncations must have " + std::to_string(t) +
                               " entries");
    // As the environment accumulated it (in float32); files without the
    // attribute get the sum of the rewards, which can differ in the last digits.
    e.episode_return = g.has_attr("episode_return") ? g.attr_double("episode_return")
                                                    : std::accumulate(e.rewards.begin(), e.rewards.end(), 0.0);
    r.episodes.push_back(std::move(e));
  }
  r.pair_episode.resize(size);
  r.pair_step.resize(size);
  root.read_into<std::int64_t>("z/episode", r.pair_episode, {size});
  root.read_into<std::int64_t>("z/step", r.pair_step, {size});
  try {
    check_rollout(r, static_cast<Eigen::Index>(size), path);
  } catch (const std::invalid_argument& error) {
    throw std::runtime_error(error.what());
  }
  return out;
}

// ---- HDF5 helpers ------------------------------------------------------------------------

namespace h5x {

void write_bool(const h5::Group& group, const std::string& name, std::span<const std::uint8_t> values) {
  std::vector<std::int8_t> flags(values.size());
  for (std::size_t i = 0; i < values.size(); ++i) flags[i] = values[i] != 0 ? 1 : 0;
  const h5::DatatypeHandle type = bool_type();
  create_raw(group, name, type.get(), {values.size()}, flags.data());
}

std::vector<std::uint8_t> read_bool(const h5::Group& group, const std::string& name) {
  const h5::Dataset dataset = group.open_dataset(name);
  const h5::Shape shape = dataset.shape();
  const h5::DatatypeHandle stored(H5Dget_type(dataset.id()));
  if (shape.size() != 1 || H5Tget_class(stored.get()) != H5T_ENUM || H5Tget_size(stored.get()) != 1)
    throw std::runtime_error(dataset.describe() + ": expected a 1-D bool dataset (int8 enum FALSE/TRUE), got " +
                             dataset.dtype() + " of rank " + std::to_string(shape.size()));
  const h5::DatatypeHandle type = bool_type();
  std::vector<std::int8_t> flags(shape[0]);
  if (!flags.empty() && H5Dread(dataset.id(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, flags.data()) < 0)
    throw std::runtime_error(dataset.describe() + ": cannot read as bool (enum members other than FALSE/TRUE?)");
  return std::vector<std::uint8_t>(flags.begin(), flags.end());
}

void write_float_array(const h5::Group& group, const std::string& name, std::span<const float> values,
                       const h5::Shape& shape) {
  const std::size_t count = std::accumulate(shape.begin(), shape.end(), std::size_t{1}, std::multiplies<>());
  if (shape.empty() || count != values.size())
    throw std::invalid_argument(group.describe() + ": dataset '" + name + "' needs " + std::to_string(count) +
                                " values for its shape, got " + std::to_string(values.size()));
  create_raw(group, name, H5T_NATIVE_FLOAT, shape, values.data());
}

}  // namespace h5x

}  // namespace qshape
