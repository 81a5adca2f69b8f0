// Tests of the replay buffer (src/agents/replay_buffer.cpp).
#include "qshape/agents/replay_buffer.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "qshape/io/hdf5_io.hpp"
#include "qshape/io/replay_file.hpp"
#include "test_support.hpp"
#include "qshape/core/rng.hpp"

namespace qshape {
namespace {

namespace fs = std::filesystem;

using qshape::testing::expect_error;

const ReplaySpec kDiscrete{.capacity = 7, .obs_dim = 3, .action_kind = ActionKind::discrete, .potentials = true};
const ReplaySpec kContinuous{.capacity = 5, .obs_dim = 2, .action_kind = ActionKind::continuous, .action_dim = 2};

// Feature-major batch of n transitions numbered from `first`; every value
// encodes (transition, feature) so misplacements show.
struct BatchData {
  std::size_t n;
  std::vector<float> obs, next_obs, actions, rewards, phi, phi_next;  // [d x n], [d x n], [a x n], [n]...
  std::vector<std::int32_t> discrete_actions;                         // [n]
  std::vector<std::uint8_t> terminated, truncated;                    // [n]

  BatchData(const ReplaySpec& spec, std::size_t n_envs, int first) : n(n_envs) {
    for (std::size_t k = 0; k < spec.obs_dim; ++k)
      for (std::size_t i = 0; i < n; ++i) {
        const float t = static_cast<float>(first + static_cast<int>(i));
        obs.push_back(t + 0.01f * static_cast<float>(k));
        next_obs.push_back(t + 0.5f + 0.01f * static_cast<float>(k));
      }
    if (spec.action_kind == ActionKind::continuous)
      for (std::size_t k = 0; k < spec.action_dim; ++k)
        for (std::size_t i = 0; i < n; ++i)
          actions.push_back(-static_cast<float>(first + static_cast<int>(i)) - 0.1f * static_cast<float>(k));
    for (std::size_t i = 0; i < n; ++i) {
      const int t = first + static_cast<int>(i);
      if (spec.action_kind == ActionKind::discrete) discrete_actions.push_back(t % 3);
      rewards.push_back(-1.0f * static_cast<float>(t));
      terminated.push_back(t % 4 == 3);
      truncated.push_back(t % 5 == 4);
      if (spec.potentials) {
        phi.push_back(0.25f * static_cast<float>(t));
        phi_next.push_back(0.25f * static_cast<float>(t) + 0.125f);
      }
    }
  }
  TransitionBatch view() const {
    return {.n = n,
            .obs = obs,
            .next_obs = next_obs,
            .discrete_actions = discrete_actions,
            .actions = actions,
            .rewards = rewards,
            .terminated = terminated,
            .truncated = truncated,
            .phi = phi,
            .phi_next = phi_next};
  }
};

// Adds `count` numbered transitions in batches of `n_envs`.
void fill(ReplayBuffer& buffer, int count, std::size_t n_envs) {
  for (int t = 0; t < count; t += static_cast<int>(n_envs)) {
    const BatchData data(buffer.spec(), std::min<std::size_t>(n_envs, count - t), t);
    buffer.add_batch(data.view());
  }
}

template <class T>
std::vector<T> vec(std::span<const T> s) {
  return std::vector<T>(s.begin(), s.end());
}

// Every column, the spec, size and position are equal.
void expect_same_buffer(const ReplayBuffer& a, const ReplayBuffer& b) {
  EXPECT_EQ(a.spec(), b.spec());
  EXPECT_EQ(a.size(), b.size());
  EXPECT_EQ(a.position(), b.position());
  EXPECT_EQ(vec(a.obs()), vec(b.obs()));
  EXPECT_EQ(vec(a.next_obs()), vec(b.next_obs()));
  EXPECT_EQ(vec(a.discrete_actions()), vec(b.discrete_actions()));
  EXPECT_EQ(vec(a.actions()), vec(b.actions()));
  EXPECT_EQ(vec(a.rewards()), vec(b.rewards()));
  EXPECT_EQ(vec(a.terminated()), vec(b.terminated()));
  EXPECT_EQ(vec(a.truncated()), vec(b.truncated()));
  EXPECT_EQ(vec(a.phi()), vec(b.phi()));
  EXPECT_EQ(vec(a.phi_next()), vec(b.phi_next()));
}

void expect_same_minibatch(const Minibatch& a, const Minibatch& b) {
  EXPECT_EQ(a.indices, b.indices);
  EXPECT_EQ(a.obs, b.obs);
  EXPECT_EQ(a.next_obs, b.next_obs);
  EXPECT_EQ(a.discrete_actions, b.discrete_actions);
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.rewards, b.rewards);
  EXPECT_EQ(a.terminated, b.terminated);
  EXPECT_EQ(a.phi, b.phi);
  EXPECT_EQ(a.phi_next, b.phi_next);
}

TEST(ReplaySpecTest, RejectsUnusableShapes) {
  expect_error<std::invalid_argument>([] { ReplayBuffer({.capacity = 0, .obs_dim = 4}); }, {"capacity", "got 0"});
  expect_error<std::invalid_argument>([] { ReplayBuffer({.capacity = 10, .obs_dim = 0}); }, {"obs_dim", "got 0"});
  expect_error<std::invalid_argument>([] { ReplayBuffer({.capacity = 10, .obs_dim = 4, .action_dim = 2}); },
                                      {"discrete", "action_dim must be 1, got 2"});
  expect_error<std::invalid_argument>(
      [] { ReplayBuffer({.capacity = 10, .obs_dim = 4, .action_kind = ActionKind::continuous, .action_dim = 0}); },
      {"continuous", "action_dim >= 1, got 0"});
}

TEST(ReplaySpecTest, CountsBytesAndRefusesWhatDoesNotFit) {
  const ReplaySpec acrobot{.capacity = 1'000'000'000, .obs_dim = 6};
  EXPECT_EQ(ReplayBuffer::bytes_needed(acrobot), 58'000'000'000u);  // 2 x 6 floats + int32 + float + 2 flags
  const ReplaySpec pendulum{.capacity = 10, .obs_dim = 3, .action_kind = ActionKind::continuous, .action_dim = 1,
                            .potentials = true};
  EXPECT_EQ(ReplayBuffer::bytes_needed(pendulum), 10u * (24 + 4 + 4 + 2 + 8));
  EXPECT_NO_THROW(ReplayBuffer::check_fits(acrobot, std::nullopt));
  EXPECT_NO_THROW(ReplayBuffer::check_fits(acrobot, 58'000'000'000u));
  expect_error<std::runtime_error>([&] { ReplayBuffer::check_fits(acrobot, 22'100'000'000u); },
                                   {"replay buffer of 1000000000 transitions", "needs 58.0 GB (58000000000 bytes)",
                                    "but 22.1 GB (22100000000 bytes) are available"});
  expect_error<std::runtime_error>(
      [] { ReplayBuffer::bytes_needed({.capacity = std::numeric_limits<std::size_t>::max(), .obs_dim = 2}); },
      {"more than 2^64 bytes"});
}

TEST(ReplaySpecTest, ConstructorRefusesMoreThanTheMachineHas) {
  ASSERT_TRUE(memory_available_bytes().has_value()) << "/proc/meminfo has no MemAvailable";
  EXPECT_GT(*memory_available_bytes(), 0u);
  // 8e18 bytes: far beyond any machine, checked before anything is allocated.
  expect_error<std::runtime_error>([] { ReplayBuffer({.capacity = 1'000'000'000'000'000, .obs_dim = 1000}); },
                                   {"replay buffer of 1000000000000000 transitions", "are available"});
}

TEST(ReplayBufferTest, AddFillsTheRingAndWraps) {
  ReplayBuffer buffer(kDiscrete);
  EXPECT_EQ(buffer.size(), 0u);
  EXPECT_EQ(buffer.position(), 0u);
  EXPECT_FALSE(buffer.full());
  for (int t = 0; t < 9; ++t) {
    const float v = static_cast<float>(t);
    const std::vector<float> obs{v, v + 0.1f, v + 0.2f};
    const std::vector<float> next{v + 1, v + 1.1f, v + 1.2f};
    buffer.add({.obs = obs,
                .next_obs = next,
                .discrete_action = t,
                .reward = 10 * v,
                .terminated = t == 2,
                .truncated = t == 3,
                .phi = -v,
                .phi_next = -v - 1});
    EXPECT_EQ(buffer.size(), std::min<std::size_t>(t + 1, 7));
    EXPECT_EQ(buffer.position(), static_cast<std::size_t>(t + 1) % 7);
  }
  EXPECT_TRUE(buffer.full());
  // Slots 0 and 1 now hold transitions 7 and 8; slot 2 still transition 2.
  EXPECT_EQ(buffer.discrete_actions()[0], 7);
  EXPECT_EQ(buffer.discrete_actions()[1], 8);
  EXPECT_EQ(buffer.discrete_actions()[2], 2);
  EXPECT_EQ(buffer.obs()[1 * 3 + 2], 8.2f);
  EXPECT_EQ(buffer.next_obs()[1 * 3 + 0], 9.0f);
  EXPECT_EQ(buffer.rewards()[1], 80.0f);
  EXPECT_EQ(buffer.phi()[1], -8.0f);
  EXPECT_EQ(buffer.phi_next()[1], -9.0f);
  EXPECT_EQ(vec(buffer.terminated()), (std::vector<std::uint8_t>{0, 0, 1, 0, 0, 0, 0}));
  EXPECT_EQ(vec(buffer.truncated()), (std::vector<std::uint8_t>{0, 0, 0, 1, 0, 0, 0}));
  EXPECT_TRUE(buffer.actions().empty());
}

TEST(ReplayBufferTest, AddBatchTransposesFeatureMajorInput) {
  ReplayBuffer buffer(kContinuous);
  const BatchData data(kContinuous, 3, 100);
  buffer.add_batch(data.view());
  ASSERT_EQ(buffer.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    for (std::size_t k = 0; k < 2; ++k) {
      EXPECT_EQ(buffer.obs()[i * 2 + k], data.obs[k * 3 + i]);
      EXPECT_EQ(buffer.next_obs()[i * 2 + k], data.next_obs[k * 3 + i]);
      EXPECT_EQ(buffer.actions()[i * 2 + k], data.actions[k * 3 + i]);
    }
    EXPECT_EQ(buffer.rewards()[i], data.rewards[i]);
  }
}

TEST(ReplayBufferTest, AddBatchEqualsOneAddPerEnvironment) {
  for (const ReplaySpec& spec : {kDiscrete, kContinuous}) {
    ReplayBuffer batched(spec);
    ReplayBuffer single(spec);
    fill(batched, 23, 4);  // wraps several times; the last batch is partial
    fill(single, 23, 1);
    expect_same_buffer(batched, single);
    ReplayBuffer oversized(spec);
    fill(oversized, 23, 23);  // more environments than capacity: the ring keeps the newest
    expect_same_buffer(oversized, single);
  }
}

TEST(ReplayBufferTest, AddBatchNamesWrongInputs) {
  ReplayBuffer discrete(kDiscrete);
  BatchData data(kDiscrete, 2, 0);
  TransitionBatch view = data.view();
  view.obs = view.obs.first(5);
  expect_error<std::invalid_argument>([&] { discrete.add_batch(view); },
                                      {"obs has 5 values, expected 6", "obs_dim 3 x n 2"});
  view = data.view();
  const std::vector<float> actions(2);
  view.actions = actions;
  expect_error<std::invalid_argument>([&] { discrete.add_batch(view); },
                                      {"actions has 2 values, expected 0", "discrete buffer"});
  view = data.view();
  view.phi = {};
  expect_error<std::invalid_argument>([&] { discrete.add_batch(view); }, {"phi has 0 values, expected 2"});
  ReplayBuffer continuous(kContinuous);
  const std::vector<float> obs(2);
  expect_error<std::invalid_argument>([&] { continuous.add({.obs = obs, .next_obs = obs}); },
                                      {"actions has 0 values, expected 2", "action_dim 2 x n 1"});
  EXPECT_EQ(discrete.size(), 0u);
  EXPECT_EQ(continuous.size(), 0u);
}

TEST(ReplayBufferTest, TruncationKeepsFinalObservationAndIsNotTerminal) {
  ReplayBuffer buffer({.capacity = 4, .obs_dim = 1});
  const std::vector<float> obs{1.0f};
  const std::vector<float> final_obs{2.0f};  // the episode's last observation, not the reset one
  buffer.add({.obs = obs, .next_obs = final_obs, .discrete_action = 1, .reward = -1, .truncated = true});
  RandomStream rng(stream_key(1, 0));
  Minibatch batch;
  buffer.sample(3, rng, batch);
  for (Eigen::Index j = 0; j < 3; ++j) {
    EXPECT_EQ(batch.next_obs(0, j), 2.0f);
    EXPECT_EQ(batch.terminated(j), 0.0f);
  }
  EXPECT_EQ(buffer.truncated()[0], 1);
  EXPECT_EQ(buffer.terminated()[0], 0);
}

TEST(ReplayBufferTest, SampleGathersStoredRowsIntoColumns) {
  ReplayBuffer buffer(kDiscrete);
  fill(buffer, 5, 2);  // not full: slots 0..4
  RandomStream rng(stream_key(7, 0, 3));
  Minibatch batch;
  buffer.sample(64, rng, batch);
  EXPECT_EQ(rng.counter(), 64u);  // one draw per sample
  ASSERT_EQ(batch.obs.rows(), 3);
  ASSERT_EQ(batch.obs.cols(), 64);
  EXPECT_EQ(batch.actions.cols(), 0);
  for (Eigen::Index j = 0; j < 64; ++j) {
    const std::size_t slot = batch.indices[static_cast<std::size_t>(j)];
    ASSERT_LT(slot, 5u);
    for (Eigen::Index k = 0; k < 3; ++k) {
      EXPECT_EQ(batch.obs(k, j), buffer.obs()[slot * 3 + k]);
      EXPECT_EQ(batch.next_obs(k, j), buffer.next_obs()[slot * 3 + k]);
    }
    EXPECT_EQ(batch.discrete_actions(j), buffer.discrete_actions()[slot]);
    EXPECT_EQ(batch.rewards(j), buffer.rewards()[slot]);
    EXPECT_EQ(batch.terminated(j), static_cast<float>(buffer.terminated()[slot]));
    EXPECT_EQ(batch.phi(j), buffer.phi()[slot]);
    EXPECT_EQ(batch.phi_next(j), buffer.phi_next()[slot]);
  }
  // With replacement: 64 draws from 5 slots repeat.
  std::vector<std::size_t> distinct = batch.indices;
  std::sort(distinct.begin(), distinct.end());
  EXPECT_EQ(std::unique(distinct.begin(), distinct.end()) - distinct.begin(), 5);

  ReplayBuffer continuous(kContinuous);
  fill(continuous, 3, 3);
  continuous.sample(4, rng, batch);
  EXPECT_EQ(batch.actions.rows(), 2);
  EXPECT_EQ(batch.discrete_actions.cols(), 0);
  EXPECT_EQ(batch.phi.size(), 0);
  for (Eigen::Index j = 0; j < 4; ++j)
    for (Eigen::Index k = 0; k < 2; ++k)
      EXPECT_EQ(batch.actions(k, j), continuous.actions()[batch.indices[static_cast<std::size_t>(j)] * 2 + k]);
}

TEST(ReplayBufferTest, SampleIsDeterministicUniformAndReusesStorage) {
  ReplayBuffer buffer({.capacity = 10, .obs_dim = 2});
  fill(buffer, 10, 5);
  Minibatch a;
  Minibatch b;
  RandomStream rng_a(stream_key(42, 1));
  RandomStream rng_b(stream_key(42, 1));
  buffer.sample(32, rng_a, a);
  buffer.sample(32, rng_b, b);
  expect_same_minibatch(a, b);

  const float* obs_storage = a.obs.data();
  const std::size_t* index_storage = a.indices.data();
  std::vector<int> counts(10);
  for (int round = 0; round < 2000; ++round) {
    buffer.sample(32, rng_a, a);
    for (std::size_t slot : a.indices) ++counts[slot];
  }
  EXPECT_EQ(a.obs.data(), obs_storage);  // no reallocation after the first call
  EXPECT_EQ(a.indices.data(), index_storage);
  for (int count : counts) EXPECT_NEAR(count, 6400, 400);  // 64000 draws over 10 slots, about 5 sigma
}

TEST(ReplayBufferTest, SampleRejectsEmptyBufferAndZeroBatch) {
  ReplayBuffer buffer(kDiscrete);
  RandomStream rng(1);
  Minibatch batch;
  expect_error<std::logic_error>([&] { buffer.sample(4, rng, batch); }, {"empty replay buffer", "capacity 7"});
  fill(buffer, 1, 1);
  expect_error<std::invalid_argument>([&] { buffer.sample(0, rng, batch); }, {"batch_size", "got 0"});
}

// A fresh HDF5 file path per test, removed afterwards.
class ReplayFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = fs::temp_directory_path() /
            ("qshape_test_replay_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".h5");
  }
  void TearDown() override { fs::remove(path_); }

  // Saves `buffer` to /replay and reads it back.
  ReplayBuffer round_trip(const ReplayBuffer& buffer) {
    {
      h5::AtomicFileWriter writer(path_);
      write_replay_buffer(writer.root().create_group("replay"), buffer);
      writer.commit();
    }
    return read_replay_buffer(h5::File::open(path_).root().open_group("replay"));
  }

  // Saves `buffer` to /replay after `edit` has tampered with the group, then loads it.
  template <class Edit>
  void load_edited(const ReplayBuffer& buffer, Edit edit) {
    {
      h5::AtomicFileWriter writer(path_);
      const h5::Group group = writer.root().create_group("replay");
      write_replay_buffer(group, buffer);
      edit(group);
      writer.commit();
    }
    read_replay_buffer(h5::File::open(path_).root().open_group("replay"));
  }

  fs::path path_;
};

TEST_F(ReplayFileTest, RoundTripIsExactForWrappedPartialAndEmptyBuffers) {
  ReplayBuffer wrapped(kDiscrete);
  fill(wrapped, 19, 3);  // capacity 7: wrapped twice, position 5
  ASSERT_TRUE(wrapped.full());
  ASSERT_EQ(wrapped.position(), 5u);
  ReplayBuffer partial(kContinuous);
  fill(partial, 3, 2);
  const ReplayBuffer empty(kContinuous);
  for (const ReplayBuffer* buffer : {&std::as_const(wrapped), &std::as_const(partial), &empty}) {
    const ReplayBuffer loaded = round_trip(*buffer);
    expect_same_buffer(*buffer, loaded);
    if (buffer->size() == 0) continue;
    Minibatch before;
    Minibatch after;
    RandomStream rng_before(stream_key(3, 9));
    RandomStream rng_after(stream_key(3, 9));
    buffer->sample(16, rng_before, before);
    loaded.sample(16, rng_after, after);
    expect_same_minibatch(before, after);
  }
}

TEST_F(ReplayFileTest, LayoutMatchesTheDocumentation) {
  ReplayBuffer buffer(kDiscrete);
  fill(buffer, 4, 4);
  round_trip(buffer);
  const h5::Group group = h5::File::open(path_).root().open_group("replay");
  EXPECT_EQ(group.attr_string("qshape_format"), "qshape-replay");
  EXPECT_EQ(group.attr_int("qshape_format_version"), 1);
  EXPECT_EQ(group.attr_int("capacity"), 7);
  EXPECT_EQ(group.attr_int("obs_dim"), 3);
  EXPECT_EQ(group.attr_string("action_kind"), "discrete");
  EXPECT_EQ(group.attr_int("action_dim"), 1);
  EXPECT_EQ(group.attr_int("potentials"), 1);
  EXPECT_EQ(group.attr_int("size"), 4);
  EXPECT_EQ(group.attr_int("position"), 4);
  EXPECT_EQ(group.children(), (std::vector<std::string>{"actions", "next_obs", "obs", "phi", "phi_next", "rewards",
                                                        "terminated", "truncated"}));
  EXPECT_EQ(group.open_dataset("obs").shape(), (h5::Shape{4, 3}));
  EXPECT_EQ(group.open_dataset("obs").dtype(), "float32");
  EXPECT_EQ(group.open_dataset("actions").dtype(), "int32");
  EXPECT_EQ(group.open_dataset("actions").shape(), (h5::Shape{4}));
  EXPECT_EQ(group.open_dataset("terminated").dtype(), "uint8");
}

TEST_F(ReplayFileTest, LoadRefusesOtherFormatsVersionsAndBrokenLayouts) {
  ReplayBuffer buffer(kDiscrete);
  fill(buffer, 9, 3);
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { h5::write_format(g, "qshape-results", 1); }); },
      {"'/replay'", "holds 'qshape-results' data, expected 'qshape-replay'"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("qshape_format_version", 2); }); },
      {"version 2", "newer"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("qshape_format_version", 0); }); },
      {"version 0", "older"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("position", 9); }); },
      {"inconsistent", "position 9", "capacity 7"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_string("action_kind", "hybrid"); }); },
      {"action_kind is 'hybrid'"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("capacity", 0); }); },
      {"'/replay'", "inconsistent"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("obs_dim", 0); }); },
      {"'/replay'", "obs_dim must be at least 1"});
  expect_error<std::runtime_error>(
      [&] { load_edited(buffer, [](const h5::Group& g) { g.set_attr_int("obs_dim", 4); }); },
      {"'/replay/obs'", "shape (7, 3)", "expected (7, 4)"});
  {
    h5::AtomicFileWriter writer(path_);
    writer.root().create_group("replay").write<float>("obs", std::vector<float>{1.0f});
    writer.commit();
  }
  expect_error<std::runtime_error>(
      [&] { read_replay_buffer(h5::File::open(path_).root().open_group("replay")); },
      {"'/replay'", "no qshape_format attribute"});
}

}  // namespace
}  // namespace qshape
