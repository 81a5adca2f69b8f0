#include "qshape/experiment/experiment_checkpoint.hpp"

#include <algorithm>
#include <charconv>
#include <mutex>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/experiment/results_file.hpp"
#include "qshape/io/run_file.hpp"

namespace qshape {

namespace {

namespace fs = std::filesystem;

fs::path run_file(const fs::path& dir, std::size_t index) { return dir / ("run_" + std::to_string(index) + ".h5"); }
fs::path z_file(const fs::path& dir, std::size_t index) { return dir / ("run_" + std::to_string(index) + ".z.h5"); }

// The index in "run_<index><rest>", and the rest, or nothing for a name
// of another form (a file of the user's).
std::optional<std::pair<std::size_t, std::string_view>> parse_name(std::string_view name) {
  constexpr std::string_view prefix = "run_";
  if (!name.starts_with(prefix)) return std::nullopt;
  std::size_t index = 0;
  const char* first = name.data() + prefix.size();
  const auto [end, ec] = std::from_chars(first, name.data() + name.size(), index);
  if (ec != std::errc{} || end == first) return std::nullopt;
  return std::pair{index, name.substr(static_cast<std::size_t>(end - name.data()))};
}

// The run index of "run_<index>.h5", or nothing for any other name (Z files,
// temporaries of an interrupted write).
std::optional<std::size_t> run_index_of(std::string_view name) {
  const auto parsed = parse_name(name);
  if (!parsed || parsed->second != ".h5") return std::nullopt;
  return parsed->first;
}

// A checkpoint that is whole but not of this grid: refused, never run again over.
struct NotOfThisGrid : std::runtime_error {
  using std::runtime_error::runtime_error;
};

RunOutcome read_checkpoint(const fs::path& path, const GridConfig& grid, std::size_t index) {
  const auto file = h5::File::open(path);
  const auto root = file.root();
  h5::check_format(root, kCheckpointFormat, kCheckpointFormatVersion, kCheckpointFormatVersion);
  const std::string where = path.string() + ": ";
  if (root.attr_string("grid_hash") != text_hash(grid.text))
    throw NotOfThisGrid(where + "a run of another grid (or of an earlier version of this grid file: grid_hash " +
                             root.attr_string("grid_hash") + ", this grid's is " + text_hash(grid.text) +
                             "); remove the checkpoint directory or write the results elsewhere");
  const RunSpec& run = grid.runs[index];  // (index checked by the caller)
  if (root.attr_string("run_id") != run.id)
    throw NotOfThisGrid(where + "holds run '" + root.attr_string("run_id") + "', but run " + std::to_string(index) +
                             " of the grid is '" + run.id + "'");
  RunOutcome out;
  out.status = RunOutcome::Status::Complete;
  out.resumed = true;
  out.curves = read_run_curves(root);
  out.wall_time = root.attr_double("run_wall_time");
  out.model_hash = root.attr_string("model_hash");
  out.config_toml = root.attr_string("config");
  if (run.role == RunRole::Source) {
    const auto model = root.open_group("model");
    // children() lists names in alphabetical order, which is the order the
    // runner creates them in: q_network; actor, critic_0, critic_1.
    for (const auto& name : model.children()) out.networks.emplace_back(name, load_mlp(model.open_group(name)));
    if (out.networks.empty()) throw std::runtime_error(where + "a source run without networks under /model");
    for (const auto& [name, net] : out.networks) {
      if (!root.is_group("optimizer/" + name))
        throw std::runtime_error(where + "no optimiser state /optimizer/" + name + " for network '" + name + "'");
      out.optimizers.push_back(load_adam_state(root.open_group("optimizer/" + name), net));
    }
    ZFile z = read_z_file(z_file(path.parent_path(), index).string());
    out.z = std::move(z.z);
    out.z_rollout = std::move(z.rollout);
  }
  return out;
}

}  // namespace

fs::path default_checkpoint_dir(const fs::path& results_path) {
  return fs::path(results_path.string() + ".runs");
}

void save_run_checkpoint(const fs::path& dir, const GridConfig& grid, std::size_t run_index, const RunOutcome& outcome) {
  if (outcome.status != RunOutcome::Status::Complete)
    throw std::invalid_argument("save_run_checkpoint: run " + std::to_string(run_index) + " is " +
                                status_name(outcome.status) + "; only complete runs are saved");
  const RunSpec& run = grid.runs.at(run_index);
  // The runner's workers save as their runs end; one at a time, so that this
  // holds with an HDF5 library built without thread safety too.
  static std::mutex one_writer;
  const std::lock_guard lock(one_writer);
  if (run.role == RunRole::Source) {
    if (!outcome.z || !outcome.z_rollout)
      throw std::invalid_argument("save_run_checkpoint: source run " + run.id + " has no Z");
    write_z_file(z_file(dir, run_index).string(), *outcome.z, *outcome.z_rollout);
  }
  h5::AtomicFileWriter writer(run_file(dir, run_index));
  const auto root = writer.root();
  h5::write_format(root, kCheckpointFormat, kCheckpointFormatVersion);
  root.set_attr_string("grid_hash", text_hash(grid.text));
  root.set_attr_string("grid_name", grid.name);
  root.set_attr_int("run_index", static_cast<std::int64_t>(run_index));
  root.set_attr_string("run_id", run.id);
  root.set_attr_string("model_hash", outcome.model_hash);
  root.set_attr_string("config", outcome.config_toml);
  write_run_curves(root, outcome.curves);
  root.set_attr_double("run_wall_time", outcome.wall_time);  // Z sampling included; wall_time is training's
  if (run.role == RunRole::Source) {
    const auto model = root.create_group("model");
    for (const auto& [name, net] : outcome.networks) save_mlp(model.create_group(name), net);
    if (outcome.optimizers.size() != outcome.networks.size())
      throw std::invalid_argument("save_run_checkpoint: source run " + run.id + " has " +
                                  std::to_string(outcome.optimizers.size()) + " optimiser states for " +
                                  std::to_string(outcome.networks.size()) + " networks");
    const auto optimizer = root.create_group("optimizer");
    for (std::size_t i = 0; i < outcome.networks.size(); ++i)
      save_adam_state(optimizer.create_group(outcome.networks[i].first), outcome.networks[i].second,
                      outcome.optimizers[i]);
  }
  writer.commit();
}

std::vector<std::optional<RunOutcome>> load_run_checkpoints(const fs::path& dir, const GridConfig& grid,
                                                            std::vector<std::string>* warnings) {
  std::vector<std::optional<RunOutcome>> loaded(grid.runs.size());
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return loaded;
  std::vector<fs::path> files;  // in index order, for a stable order of warnings
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    const auto index = run_index_of(name);
    if (!index || !entry.is_regular_file()) continue;
    if (*index >= grid.runs.size())
      throw std::runtime_error(entry.path().string() + ": run index " + std::to_string(*index) +
                               " but the grid has " + std::to_string(grid.runs.size()) +
                               " runs; remove the checkpoint directory or write the results elsewhere");
    files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  for (const auto& path : files) {
    const std::size_t index = *run_index_of(path.filename().string());
    try {
      loaded[index] = read_checkpoint(path, grid, index);
    } catch (const NotOfThisGrid&) {
      throw;
    } catch (const std::exception& e) {
      if (warnings) warnings->push_back("damaged checkpoint of run " + grid.runs[index].id + ", run again: " + e.what());
    }
  }
  return loaded;
}

std::vector<fs::path> checkpoint_removal_order(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return {};
  // Run by run: the run file, then its Z file, then temporaries.
  std::vector<std::pair<std::pair<std::size_t, int>, fs::path>> ours;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    const auto parsed = parse_name(name);  // (views into name)
    if (!parsed || !entry.is_regular_file()) continue;
    const std::string_view rest = parsed->second;
    const bool temporary = rest.starts_with(".h5.tmp.") || rest.starts_with(".z.h5.tmp.");
    const int order = rest == ".h5" ? 0 : rest == ".z.h5" ? 1 : temporary ? 2 : -1;
    if (order >= 0) ours.push_back({{parsed->first, order}, entry.path()});
  }
  std::sort(ours.begin(), ours.end());
  std::vector<fs::path> paths;
  for (auto& [key, path] : ours) paths.push_back(std::move(path));
  return paths;
}

void remove_run_checkpoints(const fs::path& dir) {
  for (const auto& path : checkpoint_removal_order(dir)) fs::remove(path);  // (collected before any removal)
  std::error_code ec;
  fs::remove(dir, ec);  // fails, leaving it, if anything else is in it
}

bool results_are_finished(const fs::path& results, const GridConfig& grid) {
  const auto file = h5::File::open(results);
  const auto root = file.root();
  h5::check_format(root, kResultsFormat, 1, kResultsFormatVersion);
  if (root.attr_string("grid_config") != grid.text) return false;
  const auto runs = root.open_group("runs");
  if (runs.children().size() != grid.runs.size()) return false;
  for (std::size_t i = 0; i < grid.runs.size(); ++i) {
    const auto run = runs.open_group(std::to_string(i));
    if (run.attr_string("status") != "complete" || run.attr_string("run_id") != grid.runs[i].id) return false;
  }
  return true;
}

}  // namespace qshape
