#include "qshape/io/z_file.hpp"

#include "qshape/core/algo.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <type_traits>

namespace qshape {

namespace {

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
std::string attr_one_of(const h5::Node& node, const std::string& name, const std::vector<std::string>& allowed) {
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
  root.set_attr_string("dataset_id", "qshape/" + z.source_task + "-" + algo_name(r.algo) + "-z-v0");
  // Ours: where Z came from.
  root.set_attr_string("model_hash", z.model_hash);
  root.set_attr_string("network", z.network_name);
  root.set_attr_int("embedding_layer", r.embedding_layer);
  root.set_attr_string("source_model", r.source_model);
  root.set_attr_string("source_task", z.source_task);
  root.set_attr_string("algo", algo_name(r.algo));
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
    write_episode(g, e, od, r.discrete);
    g.set_attr_int("seed", static_cast<std::int64_t>(r.seed));
    g.set_attr_double("episode_return", e.episode_return);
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
  if (root.attr_string("algo") != algo_traits(Algo::Dqn).name && version < 2)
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
  r.algo = algo_by_name(attr_one_of(root, "algo", algo_names()));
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
    h5::check_claim({t + 1, od, 5}, sizeof(float), g.describe() + " (total_steps " + std::to_string(steps) + ")");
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

void write_episode(const h5::Group& g, const ZEpisode& e, std::size_t obs_dim, bool discrete) {
  const auto t = static_cast<std::size_t>(e.steps());
  g.set_attr_int("id", e.id);
  g.set_attr_int("total_steps", e.steps());
  g.write<float>("observations", e.observations, t + 1, obs_dim);
  if (discrete)
    g.write<std::int64_t>("actions", e.actions);
  else
    g.write<float>("actions", e.torques, t, 1);
  g.write<double>("rewards", e.rewards);
  h5x::write_bool(g, "terminations", e.terminations);
  h5x::write_bool(g, "truncations", e.truncations);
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
