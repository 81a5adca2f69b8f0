// Golden trajectories: Gymnasium episodes recorded as CSV (format in
// data/reference/README.md), and their replay through our batches.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace qshape {

enum class GoldenEnv { Pendulum, Acrobot };

// One time step of a recorded episode. Row t = 0 is the reset row (its action
// and reward are NaN); the row for t >= 1 holds the values after step t.
struct GoldenRow {
  long long t = 0;
  double action = 0;              // Pendulum: torque passed to step; Acrobot: action index
  std::vector<double> state;      // Pendulum: th, thdot; Acrobot: theta1, theta2, dtheta1, dtheta2
  std::vector<double> obs;        // float32 observation values
  double reward = 0;
  bool terminated = false;
  bool truncated = false;
};

struct GoldenEpisode {
  long long seed = 0;
  long long episode = 0;
  std::vector<GoldenRow> rows;  // rows[t], t = 0..T
};

struct GoldenFile {
  GoldenEnv env = GoldenEnv::Pendulum;
  std::vector<GoldenEpisode> episodes;
};

// Parses a golden CSV. The environment is detected from the header. Throws
// std::runtime_error naming the file, line and problem for an unreadable
// file, an unknown header, a wrong field count, a number that does not parse,
// a non-0/1 flag, a t that does not count up from 0 within an episode, a
// non-finite state, an Acrobot state outside Acrobot's state space (angles in
// [-pi, pi], velocities within 4 pi and 9 pi), or an Acrobot action that is
// not an index of its action space.
GoldenFile read_golden_csv(const std::string& path);

enum class GoldenPrecision { Double, Float };

// Largest absolute errors and flag mismatches of one replay.
struct GoldenReport {
  GoldenEnv env = GoldenEnv::Pendulum;
  double max_state_error = 0;
  double max_obs_error = 0;
  double max_reward_error = 0;
  std::size_t flag_mismatches = 0;
  std::size_t episodes = 0;
  std::size_t steps = 0;  // compared steps (t >= 1 rows), over all episodes
  // The tolerance the replay is judged against (absolute, every quantity).
  double tolerance = 0;
  bool passed() const;
  // One line: "pendulum double: episodes 5 steps 1000 max|err| state ... PASS".
  std::string summary() const;
};

// Absolute tolerance of a precision (see replay_golden).
double golden_tolerance(GoldenPrecision precision);

// Replays every episode of `file` together as one batch (env e = episode e)
// with the recorded actions, comparing state, observation, reward,
// terminated and truncated at every recorded step; an env whose episode has
// ended is stepped with a valid filler action and not compared further.
// `numpy2` selects numpy >= 2 promotion for Pendulum.
//   Double: free-running from each t = 0 row, the reference kernel; must
//           match Gymnasium to 1e-12 (in practice bit for bit).
//   Float:  the fast kernel, one step at a time: before step t every env is
//           set to the recorded state of row t - 1, because float rounding
//           grows exponentially along these chaotic trajectories; the
//           tolerance is float rounding of one step.
GoldenReport replay_golden(const GoldenFile& file, GoldenPrecision precision, bool numpy2);

}  // namespace qshape
