#include "qshape/core/action_space.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace qshape {

namespace {
std::string format_number(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}
}  // namespace

ActionSpace ActionSpace::discrete(std::vector<double> torques) {
  if (torques.empty()) throw std::invalid_argument("discrete action space needs at least one torque");
  for (std::size_t k = 0; k < torques.size(); ++k) {
    if (!std::isfinite(torques[k]))
      throw std::invalid_argument("discrete action space: torque " + std::to_string(k) + " is " +
                                  format_number(torques[k]));
    for (std::size_t j = 0; j < k; ++j)
      if (torques[j] == torques[k])
        throw std::invalid_argument("discrete action space: torque " + format_number(torques[k]) +
                                    " appears twice (actions " + std::to_string(j) + " and " +
                                    std::to_string(k) + ")");
  }
  ActionSpace space;
  space.kind_ = Kind::Discrete;
  space.torques_ = std::move(torques);
  return space;
}

ActionSpace ActionSpace::continuous(std::vector<TorqueInterval> intervals) {
  if (intervals.empty()) throw std::invalid_argument("continuous action space needs at least one interval");
  for (std::size_t k = 0; k < intervals.size(); ++k) {
    const auto [low, high] = intervals[k];
    if (!std::isfinite(low) || !std::isfinite(high) || low > high)
      throw std::invalid_argument("continuous action space: interval [" + format_number(low) + ", " +
                                  format_number(high) + "] is not a finite interval with low <= high");
    if (k > 0 && !(intervals[k - 1].high < low))
      throw std::invalid_argument("continuous action space: intervals must be increasing and disjoint, but [" +
                                  format_number(intervals[k - 1].low) + ", " + format_number(intervals[k - 1].high) +
                                  "] is followed by [" + format_number(low) + ", " + format_number(high) + "]");
  }
  ActionSpace space;
  space.kind_ = Kind::Continuous;
  space.intervals_ = std::move(intervals);
  return space;
}

double ActionSpace::low() const {
  return is_discrete() ? *std::min_element(torques_.begin(), torques_.end()) : intervals_.front().low;
}

double ActionSpace::high() const {
  return is_discrete() ? *std::max_element(torques_.begin(), torques_.end()) : intervals_.back().high;
}

double ActionSpace::torque(long long index) const {
  if (!is_discrete() || index < 0 || index >= static_cast<long long>(torques_.size()))
    throw std::out_of_range("action " + std::to_string(index) + " is not in the action space " + describe());
  return torques_[static_cast<std::size_t>(index)];
}

double ActionSpace::project(double u) const {
  double best = std::clamp(u, intervals_.front().low, intervals_.front().high);
  for (std::size_t k = 1; k < intervals_.size(); ++k) {
    const double candidate = std::clamp(u, intervals_[k].low, intervals_[k].high);
    if (std::abs(candidate - u) < std::abs(best - u)) best = candidate;
  }
  return best;
}

std::string ActionSpace::describe() const {
  std::ostringstream s;
  if (is_discrete()) {
    s << "Discrete{";
    for (std::size_t k = 0; k < torques_.size(); ++k) s << (k ? ", " : "") << torques_[k];
    s << "}";
  } else {
    s << "Box";
    for (std::size_t k = 0; k < intervals_.size(); ++k)
      s << (k ? " U " : "") << "[" << intervals_[k].low << ", " << intervals_[k].high << "]";
  }
  return s.str();
}

}  // namespace qshape
