#include "qshape/io/replay_file.hpp"

#include <algorithm>
#include <cmath>
#include <span>
#include <utility>
#include <stdexcept>
#include <string>

namespace qshape {

namespace {

// A non-negative integer attribute of `group`.
std::size_t read_count(const h5::Group& group, std::string_view name) {
  const std::int64_t value = group.attr_int(name);
  if (value < 0)
    throw std::runtime_error(group.describe() + ": attribute '" + std::string(name) + "' is " +
                             std::to_string(value) + ", expected >= 0");
  return static_cast<std::size_t>(value);
}

// The first `count` values of `column`.
template <class T>
std::span<T> prefix(Column<T>& column, std::size_t count) {
  return std::span<T>(column.data(), count);
}

}  // namespace

void write_replay_buffer(const h5::Group& group, const ReplayBuffer& buffer) {
  const ReplaySpec& spec = buffer.spec();
  const std::size_t n = buffer.size();
  const std::size_t d = spec.obs_dim;
  h5::write_format(group, kReplayFormat, kReplayFormatVersion);
  group.set_attr_int("capacity", static_cast<std::int64_t>(spec.capacity));
  group.set_attr_int("obs_dim", static_cast<std::int64_t>(d));
  group.set_attr_string("action_kind", action_kind_name(spec.action_kind));
  group.set_attr_int("action_dim", static_cast<std::int64_t>(spec.action_dim));
  group.set_attr_int("potentials", spec.potentials ? 1 : 0);
  group.set_attr_int("size", static_cast<std::int64_t>(n));
  group.set_attr_int("position", static_cast<std::int64_t>(buffer.position()));
  group.write<float>("obs", buffer.obs().first(n * d), n, d);
  group.write<float>("next_obs", buffer.next_obs().first(n * d), n, d);
  if (spec.action_kind == ActionKind::discrete) group.write<std::int32_t>("actions", buffer.discrete_actions().first(n));
  else group.write<float>("actions", buffer.actions().first(n * spec.action_dim), n, spec.action_dim);
  group.write<float>("rewards", buffer.rewards().first(n));
  group.write<std::uint8_t>("terminated", buffer.terminated().first(n));
  group.write<std::uint8_t>("truncated", buffer.truncated().first(n));
  if (spec.potentials) {
    group.write<float>("phi", buffer.phi().first(n));
    group.write<float>("phi_next", buffer.phi_next().first(n));
  }
}

ReplayBuffer read_replay_buffer(const h5::Group& group) {
  h5::check_format(group, kReplayFormat, kReplayFormatVersion, kReplayFormatVersion);
  ReplaySpec spec;
  spec.capacity = read_count(group, "capacity");
  spec.obs_dim = read_count(group, "obs_dim");
  const std::string kind = group.attr_string("action_kind");
  if (kind != "discrete" && kind != "continuous")
    throw std::runtime_error(group.describe() + ": action_kind is '" + kind + "', expected 'discrete' or 'continuous'");
  spec.action_kind = kind == "discrete" ? ActionKind::discrete : ActionKind::continuous;
  spec.action_dim = read_count(group, "action_dim");
  const std::int64_t potentials = group.attr_int("potentials");
  if (potentials != 0 && potentials != 1)
    throw std::runtime_error(group.describe() + ": potentials is " + std::to_string(potentials) + ", expected 0 or 1");
  spec.potentials = potentials == 1;
  const std::size_t n = read_count(group, "size");
  const std::size_t position = read_count(group, "position");
  if (n > spec.capacity || position >= spec.capacity || (n < spec.capacity && position != n))
    throw std::runtime_error(group.describe() + ": inconsistent replay buffer: size " + std::to_string(n) +
                             ", position " + std::to_string(position) + ", capacity " +
                             std::to_string(spec.capacity) + " (expected size <= capacity, position < capacity, "
                             "and position == size unless full)");

  check_claimed_bytes(ReplayBuffer::bytes_needed(spec), group.describe() + " (capacity " + std::to_string(spec.capacity) + ")");
  ReplayBuffer buffer = [&] {
    try {
      return ReplayBuffer(spec);
    } catch (const std::exception& error) {
      throw std::runtime_error(group.describe() + ": " + error.what());
    }
  }();
  const std::size_t d = spec.obs_dim;
  group.read_into("obs", prefix(buffer.obs_, n * d), {n, d});
  group.read_into("next_obs", prefix(buffer.next_obs_, n * d), {n, d});
  if (spec.action_kind == ActionKind::discrete) group.read_into("actions", prefix(buffer.discrete_actions_, n), {n});
  else group.read_into("actions", prefix(buffer.actions_, n * spec.action_dim), {n, spec.action_dim});
  group.read_into("rewards", prefix(buffer.rewards_, n), {n});
  group.read_into("terminated", prefix(buffer.terminated_, n), {n});
  group.read_into("truncated", prefix(buffer.truncated_, n), {n});
  if (spec.potentials) {
    group.read_into("phi", prefix(buffer.phi_, n), {n});
    group.read_into("phi_next", prefix(buffer.phi_next_, n), {n});
  }
  // A NaN or an infinity would poison every update that samples it.
  const auto finite = [](std::span<const float> column) {
    return std::all_of(column.begin(), column.end(), [](float x) { return std::isfinite(x); });
  };
  for (const auto& [name, column] : {std::pair{"obs", buffer.obs().first(n * d)}, {"next_obs", buffer.next_obs().first(n * d)},
                                     {"actions", buffer.actions().first(spec.action_kind == ActionKind::continuous ? n * spec.action_dim : 0)},
                                     {"rewards", buffer.rewards().first(n)},
                                     {"phi", buffer.phi().first(spec.potentials ? n : 0)},
                                     {"phi_next", buffer.phi_next().first(spec.potentials ? n : 0)}})
    if (!finite(column)) throw std::runtime_error(group.describe() + ": " + name + " holds non-finite values (NaN or inf)");
  buffer.size_ = n;
  buffer.position_ = position;
  return buffer;
}

}  // namespace qshape
