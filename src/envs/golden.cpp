#include "qshape/envs/golden.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"

namespace qshape {

namespace {

const std::vector<std::string> kPendulumHeader = {"seed", "episode", "t",   "action", "th",        "thdot",
                                                  "obs0", "obs1",    "obs2", "reward", "terminated", "truncated"};
const std::vector<std::string> kAcrobotHeader = {
    "seed", "episode", "t",    "action", "torque", "theta1", "theta2", "dtheta1",    "dtheta2",
    "obs0", "obs1",    "obs2", "obs3",   "obs4",   "obs5",   "reward", "terminated", "truncated"};

const char* const kAcrobotBoundNames[] = {"pi", "pi", "4 pi", "9 pi"};

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream s(line);
  while (std::getline(s, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

[[noreturn]] void fail(const std::string& path, std::size_t line, const std::string& what) {
  throw std::runtime_error(path + ":" + std::to_string(line) + ": " + what);
}

double parse_double(const std::string& path, std::size_t line, const std::string& column, const std::string& text) {
  if (text == "nan" || text == "NaN") return std::nan("");
  double value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc() || end != text.data() + text.size() || text.empty())
    fail(path, line, "column '" + column + "': '" + text + "' is not a number");
  return value;
}

long long parse_integer(const std::string& path, std::size_t line, const std::string& column,
                        const std::string& text) {
  long long value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc() || end != text.data() + text.size() || text.empty())
    fail(path, line, "column '" + column + "': '" + text + "' is not an integer");
  return value;
}

bool parse_flag(const std::string& path, std::size_t line, const std::string& column, const std::string& text) {
  if (text == "0") return false;
  if (text == "1") return true;
  fail(path, line, "column '" + column + "': '" + text + "' is not 0 or 1");
}

std::string join(const std::vector<std::string>& fields) {
  std::string s;
  for (const auto& f : fields) s += (s.empty() ? "" : ",") + f;
  return s;
}

}  // namespace

GoldenFile read_golden_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open golden CSV file");
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(path + ": empty file, expected a golden CSV header");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  const auto header = split_csv_line(line);
  GoldenFile file;
  if (header == kPendulumHeader)
    file.env = GoldenEnv::Pendulum;
  else if (header == kAcrobotHeader)
    file.env = GoldenEnv::Acrobot;
  else
    fail(path, 1, "unknown header '" + line + "'; expected the Pendulum header '" + join(kPendulumHeader) +
                      "' or the Acrobot header '" + join(kAcrobotHeader) + "'");
  const bool acrobot = file.env == GoldenEnv::Acrobot;
  const std::size_t state_dim = acrobot ? 4 : 2;
  const std::size_t obs_dim = acrobot ? 6 : 3;
  const std::size_t first_state = acrobot ? 5 : 4;
  const AcrobotParams acrobot_params;  // the replay's (Acrobot-v1)
  const std::size_t acrobot_actions = AcrobotSpec::action_space().num_actions();

  std::size_t line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const auto fields = split_csv_line(line);
    if (fields.size() != header.size())
      fail(path, line_number, "expected " + std::to_string(header.size()) + " fields, found " +
                                  std::to_string(fields.size()));
    const long long seed = parse_integer(path, line_number, header[0], fields[0]);
    const long long episode = parse_integer(path, line_number, header[1], fields[1]);
    GoldenRow row;
    row.t = parse_integer(path, line_number, header[2], fields[2]);
    row.action = parse_double(path, line_number, header[3], fields[3]);
    for (std::size_t k = 0; k < state_dim; ++k)
      row.state.push_back(parse_double(path, line_number, header[first_state + k], fields[first_state + k]));
    for (std::size_t k = 0; k < obs_dim; ++k) {
      const std::size_t c = first_state + state_dim + k;
      row.obs.push_back(parse_double(path, line_number, header[c], fields[c]));
    }
    const std::size_t reward_column = first_state + state_dim + obs_dim;
    row.reward = parse_double(path, line_number, "reward", fields[reward_column]);
    row.terminated = parse_flag(path, line_number, "terminated", fields[reward_column + 1]);
    row.truncated = parse_flag(path, line_number, "truncated", fields[reward_column + 2]);

    const bool starts_episode = file.episodes.empty() || file.episodes.back().seed != seed ||
                                file.episodes.back().episode != episode;
    if (starts_episode) {
      if (row.t != 0) fail(path, line_number, "episode starts at t = " + std::to_string(row.t) + ", expected t = 0");
      file.episodes.push_back({seed, episode, {}});
    } else {
      const auto& previous = file.episodes.back().rows.back();
      if (row.t != previous.t + 1)
        fail(path, line_number, "t = " + std::to_string(row.t) + " follows t = " + std::to_string(previous.t));
      if (previous.terminated || previous.truncated)
        fail(path, line_number, "row after the episode ended at t = " + std::to_string(previous.t));
    }
    for (double x : row.state)
      if (!std::isfinite(x)) fail(path, line_number, "state values must be finite");
    // Acrobot's state space, which every recorded state lies in: the angles
    // wrapped into [-pi, pi], the velocities clamped. The replay steps from
    // these states, and its angle wrap (Gymnasium's while loops) would run
    // for hours from a huge one.
    if (acrobot)
      for (std::size_t k = 0; k < state_dim; ++k) {
        const double bound = k < 2 ? std::numbers::pi : k == 2 ? acrobot_params.max_vel_1 : acrobot_params.max_vel_2;
        if (!(std::abs(row.state[k]) <= bound))
          fail(path, line_number, "column '" + header[first_state + k] + "': " + fields[first_state + k] +
                                      " is outside Acrobot's state space [-" + kAcrobotBoundNames[k] + ", " +
                                      kAcrobotBoundNames[k] + "]");
      }
    if (row.t > 0) {
      if (!std::isfinite(row.action)) fail(path, line_number, "action must be a number for t >= 1");
      if (acrobot && !(row.action >= 0 && row.action < double(acrobot_actions) && row.action == std::floor(row.action)))
        fail(path, line_number, "Acrobot action must be an action index 0.." + std::to_string(acrobot_actions - 1) +
                                    ", found " + fields[3]);
    }
    file.episodes.back().rows.push_back(std::move(row));
  }
  if (file.episodes.empty()) throw std::runtime_error(path + ": no rows after the header");
  for (const auto& e : file.episodes)
    if (e.rows.size() < 2)
      throw std::runtime_error(path + ": episode (seed " + std::to_string(e.seed) + ", episode " +
                               std::to_string(e.episode) + ") has no steps");
  return file;
}

double golden_tolerance(GoldenPrecision precision) {
  // Float: one step from a recorded state. The largest magnitudes are Acrobot's
  // velocities (up to 9 pi) and Pendulum's cost (up to 16.3), where a float
  // ulp is 1.9e-6; a step rounds a handful of times, so a few ulps of the
  // largest value (measured: at most 5.6e-6) must stay below 2e-5.
  return precision == GoldenPrecision::Double ? 1e-12 : 2e-5;
}

bool GoldenReport::passed() const {
  return flag_mismatches == 0 && max_state_error <= tolerance && max_obs_error <= tolerance &&
         max_reward_error <= tolerance;
}

std::string GoldenReport::summary() const {
  std::ostringstream s;
  s.precision(3);
  s << (env == GoldenEnv::Pendulum ? "pendulum" : "acrobot") << ": episodes " << episodes << " steps " << steps
    << " max|err| state " << max_state_error << " obs " << max_obs_error << " reward " << max_reward_error
    << " flag mismatches " << flag_mismatches << " (tolerance " << tolerance << ") "
    << (passed() ? "PASS" : "FAIL");
  return s.str();
}

namespace {

// Env-family glue for the replay: state columns, actions and set_state.
template <class Real>
struct PendulumReplay {
  using Batch = PendulumBatch<Real>;
  static Batch make(std::size_t n, bool numpy2) {
    PendulumParams p;
    p.numpy2 = numpy2;
    return Batch(n, 0, p);
  }
  using Action = Real;
  static Action action(const GoldenRow& r) { return static_cast<Real>(r.action); }
  static Action filler() { return 0; }
  static void set_state(Batch& b, std::size_t i, const GoldenRow& r) { b.set_state(i, r.state[0], r.state[1]); }
  static double state(const Batch& b, std::size_t k, std::size_t i) { return k == 0 ? b.th[i] : b.thdot[i]; }
};

template <class Real>
struct AcrobotReplay {
  using Batch = AcrobotBatch<Real>;
  static Batch make(std::size_t n, bool) { return Batch(n, 0); }
  using Action = std::int32_t;
  static Action action(const GoldenRow& r) { return static_cast<std::int32_t>(r.action); }
  static Action filler() { return 0; }
  static void set_state(Batch& b, std::size_t i, const GoldenRow& r) {
    b.set_state(i, r.state[0], r.state[1], r.state[2], r.state[3]);
  }
  static double state(const Batch& b, std::size_t k, std::size_t i) {
    const Real* columns[] = {b.theta1.data(), b.theta2.data(), b.dtheta1.data(), b.dtheta2.data()};
    return columns[k][i];
  }
};

template <class Family>
GoldenReport replay(const GoldenFile& file, GoldenPrecision precision, bool numpy2) {
  const std::size_t n = file.episodes.size();
  auto batch = Family::make(n, numpy2);
  GoldenReport report;
  report.env = file.env;
  report.episodes = n;
  report.tolerance = golden_tolerance(precision);
  const bool one_step = precision == GoldenPrecision::Float;
  std::size_t longest = 0;
  for (std::size_t e = 0; e < n; ++e) {
    Family::set_state(batch, e, file.episodes[e].rows[0]);
    longest = std::max(longest, file.episodes[e].rows.size());
  }
  std::vector<typename Family::Action> actions(n);
  auto& out = batch.out;
  for (std::size_t t = 1; t < longest; ++t) {
    for (std::size_t e = 0; e < n; ++e) {
      const auto& rows = file.episodes[e].rows;
      const bool live = t < rows.size();
      actions[e] = live ? Family::action(rows[t]) : Family::filler();
      if (live && one_step) {
        Family::set_state(batch, e, rows[t - 1]);
        out.episode_step[e] = static_cast<std::int32_t>(t - 1);
      }
    }
    batch.step(actions.data());
    for (std::size_t e = 0; e < n; ++e) {
      const auto& rows = file.episodes[e].rows;
      if (t >= rows.size()) continue;
      const GoldenRow& want = rows[t];
      const bool done = out.terminated[e] || out.truncated[e];
      const auto& obs = done ? out.final_obs : out.obs;
      for (std::size_t k = 0; k < want.state.size(); ++k) {
        const double got = done ? double(out.final_state[k * n + e]) : Family::state(batch, k, e);
        report.max_state_error = std::max(report.max_state_error, std::abs(got - want.state[k]));
      }
      for (std::size_t k = 0; k < want.obs.size(); ++k)
        report.max_obs_error = std::max(report.max_obs_error, std::abs(double(obs[k * n + e]) - want.obs[k]));
      report.max_reward_error = std::max(report.max_reward_error, std::abs(double(out.reward[e]) - want.reward));
      report.flag_mismatches += (bool(out.terminated[e]) != want.terminated) + (bool(out.truncated[e]) != want.truncated);
      ++report.steps;
    }
  }
  return report;
}

}  // namespace

GoldenReport replay_golden(const GoldenFile& file, GoldenPrecision precision, bool numpy2) {
  const bool pendulum = file.env == GoldenEnv::Pendulum;
  if (precision == GoldenPrecision::Double)
    return pendulum ? replay<PendulumReplay<double>>(file, precision, numpy2)
                    : replay<AcrobotReplay<double>>(file, precision, numpy2);
  return pendulum ? replay<PendulumReplay<float>>(file, precision, numpy2)
                  : replay<AcrobotReplay<float>>(file, precision, numpy2);
}

}  // namespace qshape
