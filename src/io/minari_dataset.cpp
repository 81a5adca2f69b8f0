// write_minari_dataset: episodes from read_z_file, the spaces and env spec
// serialised as Minari and Gymnasium do (minari.serialization.serialize_space,
// gymnasium's EnvSpec.to_json).
#include "qshape/io/minari_dataset.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <regex>
#include <stdexcept>

#include "qshape/kernels/build_info.hpp"
#include "qshape/core/text.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/output_guard.hpp"
#include "qshape/io/z_file.hpp"

namespace qshape {

namespace {

namespace fs = std::filesystem;

// The Minari versions whose layout this is.
constexpr const char* kMinariVersion = "~=0.5";

std::string json_list(const std::vector<double>& values) {
  std::string out = "[";
  for (std::size_t i = 0; i < values.size(); ++i) out += (i ? ", " : "") + json_real(values[i]);
  return out + "]";
}

// A float32 Box as serialize_space writes it (bounds are the float32 values, widened).
std::string box_json(const std::vector<double>& low, const std::vector<double>& high) {
  std::vector<double> lo, hi;
  for (double v : low) lo.push_back(static_cast<float>(v));
  for (double v : high) hi.push_back(static_cast<float>(v));
  return "{\"type\": \"Box\", \"dtype\": \"float32\", \"shape\": [" + std::to_string(low.size()) +
         "], \"low\": " + json_list(lo) + ", \"high\": " + json_list(hi) + "}";
}

// The observation space of the family: Gymnasium's bounds.
std::string observation_space_json(const Task& task) {
  std::vector<double> high;
  if (task.family_name() == "pendulum") {
    high = {1.0, 1.0, PendulumParams{}.max_speed};
  } else {
    const AcrobotParams p;
    high = {1.0, 1.0, 1.0, 1.0, p.max_vel_1, p.max_vel_2};
  }
  std::vector<double> low;
  for (double h : high) low.push_back(-h);
  return box_json(low, high);
}

// Discrete(n) for a torque table; the Box of the torques applied for intervals.
std::string action_space_json(const Task& task) {
  const ActionSpace& space = task.action_space;
  if (space.is_discrete())
    return "{\"type\": \"Discrete\", \"dtype\": \"int64\", \"start\": 0, \"n\": " +
           std::to_string(space.num_actions()) + "}";
  return box_json({space.low()}, {space.high()});
}

bool same_actions(const ActionSpace& a, const ActionSpace& b) {
  if (a.is_discrete() || b.is_discrete()) return a.is_discrete() == b.is_discrete() && a.torques() == b.torques();
  return std::equal(a.intervals().begin(), a.intervals().end(), b.intervals().begin(), b.intervals().end(),
                    [](const TorqueInterval& x, const TorqueInterval& y) { return x.low == y.low && x.high == y.high; });
}

// Gymnasium 1.x's EnvSpec.to_json() of Pendulum-v1 or Acrobot-v1; "" unless the
// task's actions are that environment's (then gym.make would give another action space).
std::string env_spec_json(const Task& task) {
  const std::string family = task.family_name();
  if (!same_actions(task.action_space, task_by_name(family).action_space)) return "";
  const bool pendulum = family == "pendulum";
  const std::string id = pendulum ? "Pendulum-v1" : "Acrobot-v1";
  const std::string entry = pendulum ? "gymnasium.envs.classic_control.pendulum:PendulumEnv"
                                     : "gymnasium.envs.classic_control.acrobot:AcrobotEnv";
  return "{\"id\": " + json_quote(id) + ", \"entry_point\": " + json_quote(entry) +
         ", \"reward_threshold\": " + (pendulum ? "null" : "-100.0") +
         ", \"nondeterministic\": false, \"max_episode_steps\": " + (pendulum ? "200" : "500") +
         ", \"order_enforce\": true, \"disable_env_checker\": false, \"kwargs\": {}, \"additional_wrappers\": [], "
         "\"vector_entry_point\": null}";
}

std::string string_list(const std::string& value) { return value.empty() ? "[]" : "[" + json_quote(value) + "]"; }

// Writes `text` to `path` through a temporary renamed into place.
void write_text_atomically(const fs::path& path, const std::string& text) {
  fs::path temp = path;
  temp += ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(temp);
    out << text;
    out.close();
    if (!out) {
      const int saved = errno;
      std::error_code ignored;
      fs::remove(temp, ignored);
      throw std::runtime_error("cannot write '" + path.string() + "': " + std::strerror(saved));
    }
  }
  std::error_code error;
  fs::rename(temp, path, error);
  if (error) {
    fs::remove(temp, error);
    throw std::runtime_error("cannot write '" + path.string() + "': " + error.message());
  }
}

}  // namespace

void check_minari_dataset_id(const std::string& id) {
  static const std::regex pattern(R"(^([\w.-]+/)*[\w.-]+-v[0-9]+$)");
  bool dots = false;
  for (std::size_t start = 0; start <= id.size();) {
    const std::size_t end = std::min(id.find('/', start), id.size());
    const std::string part = id.substr(start, end - start);
    dots = dots || part == "." || part == "..";
    start = end + 1;
  }
  if (!std::regex_match(id, pattern) || dots)
    throw std::invalid_argument("dataset id '" + id + "' is not a Minari id: [namespace/...]name-v<version>, each "
                                "part of letters, digits, '_', '-' and '.'");
}

MinariDataset write_minari_dataset(const std::string& z_file, const fs::path& root, const MinariExport& options) {
  const ZFile file = read_z_file(z_file);
  const ZRollout& r = file.rollout;
  std::string id = options.dataset_id;
  if (id.empty()) id = h5::File::open(z_file).root().attr_string("dataset_id");
  check_minari_dataset_id(id);
  const Task task = find_task(file.z.source_task, options.user_tasks);
  if (task.action_space.is_discrete() != r.discrete ||
      (r.discrete && task.action_space.torques() != r.action_torques) ||
      static_cast<std::int64_t>(task.obs_dim()) != r.obs_dim)
    throw std::invalid_argument(z_file + ": its actions or observations are not those of task '" + task.name +
                                "' (" + task.action_space.describe() + ")");

  const fs::path dataset = root / id;
  const fs::path data = dataset / "data";
  for (const char* name : {"main_data.hdf5", "metadata.json"}) check_not_existing("--root", data / name, options.force);
  std::error_code error;
  fs::create_directories(data, error);
  if (error) throw std::runtime_error("cannot create directory '" + data.string() + "': " + error.message());

  // Minari's episodes; no reset seed: a qshape batch seeds its start states per environment, not as Gymnasium's reset(seed).
  h5::AtomicFileWriter writer(data / "main_data.hdf5");
  const h5::Group hdf5_root = writer.root();
  const auto od = static_cast<std::size_t>(r.obs_dim);
  for (const ZEpisode& e : r.episodes) {
    write_episode(hdf5_root.create_group("episode_" + std::to_string(e.id)), e, od, r.discrete);
  }
  writer.commit();

  std::string json = "{\"dataset_id\": " + json_quote(id) + ", \"data_format\": \"hdf5\", \"minari_version\": " +
                     json_quote(kMinariVersion) +
                     ", \"total_episodes\": " + std::to_string(r.episodes.size()) +
                     ", \"total_steps\": " + std::to_string(r.total_steps()) +
                     ", \"observation_space\": " + json_quote(observation_space_json(task)) +
                     ", \"action_space\": " + json_quote(action_space_json(task));
  const std::string spec = env_spec_json(task);
  if (!spec.empty()) json += ", \"env_spec\": " + json_quote(spec);
  json += ", \"author\": " + string_list(options.author) + ", \"author_email\": " + string_list(options.author_email) +
          ", \"code_permalink\": " + json_quote(options.code_permalink) +
          ", \"algorithm_name\": " +
          json_quote("qshape sample-z: " + r.policy + " policy of a " + algo_name(r.algo) + " source") +
          ", \"qshape_z_file\": " + json_quote(z_file) + ", \"qshape_model_hash\": " + json_quote(file.z.model_hash);
  for (const auto& [name, value] : build_info_fields()) json += ", " + json_quote(name) + ": " + json_quote(value);
  write_text_atomically(data / "metadata.json", json + "}\n");
  return {dataset, id, r.episodes.size(), r.total_steps()};
}

}  // namespace qshape
