#include "qshape/io/train_checkpoint.hpp"

#include <stdexcept>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/replay_file.hpp"

namespace qshape {

namespace {

// Archive names hold '/'; datasets of one group are named with '.' instead.
std::string dataset_name(const std::string& entry) {
  std::string name = entry;
  for (char& c : name) {
    if (c == '.') throw std::logic_error("train checkpoint: entry name '" + entry + "' holds a '.'");
    if (c == '/') c = '.';
  }
  return name;
}

std::string entry_name(std::string name) {
  for (char& c : name)
    if (c == '.') c = '/';
  return name;
}

template <class T>
void write_all(const h5::Group& group, const std::map<std::string, std::vector<T>>& entries) {
  for (const auto& [name, values] : entries) group.write<T>(dataset_name(name), std::span<const T>(values));
}

}  // namespace

void write_train_checkpoint(const std::filesystem::path& path, const std::string& identity, std::int64_t step,
                            const StateArchive& state, const ReplayBuffer& buffer) {
  h5::AtomicFileWriter file(path);
  const h5::Group root = file.root();
  h5::write_format(root, kTrainCheckpointFormat, kTrainCheckpointVersion);
  root.set_attr_string("identity", identity);
  root.set_attr_int("step", step);
  write_all(root.create_group("state/float32"), state.all_floats());
  write_all(root.create_group("state/float64"), state.all_doubles());
  write_all(root.create_group("state/int64"), state.all_ints());
  write_replay_buffer(root.create_group("replay"), buffer);
  file.commit();
}

TrainCheckpoint read_train_checkpoint(const std::filesystem::path& path) {
  try {
    const h5::File file = h5::File::open(path);
    const h5::Group root = file.root();
    h5::check_format(root, kTrainCheckpointFormat, kTrainCheckpointVersion, kTrainCheckpointVersion);
    TrainCheckpoint checkpoint;
    checkpoint.identity = root.attr_string("identity");
    checkpoint.step = root.attr_int("step");
    const h5::Group floats = root.open_group("state/float32");
    for (const auto& name : floats.children())
      checkpoint.state.put(entry_name(name), std::span<const float>(floats.read_1d<float>(name)));
    const h5::Group doubles = root.open_group("state/float64");
    for (const auto& name : doubles.children())
      checkpoint.state.put(entry_name(name), std::span<const double>(doubles.read_1d<double>(name)));
    const h5::Group ints = root.open_group("state/int64");
    for (const auto& name : ints.children())
      checkpoint.state.put(entry_name(name), std::span<const std::int64_t>(ints.read_1d<std::int64_t>(name)));
    checkpoint.buffer = std::make_unique<ReplayBuffer>(read_replay_buffer(root.open_group("replay")));
    return checkpoint;
  } catch (const std::exception& e) {
    const std::string what = e.what();
    if (what.find(path.string()) != std::string::npos) throw std::runtime_error(what);
    throw std::runtime_error(path.string() + ": not a complete train checkpoint: " + what);
  }
}

}  // namespace qshape
