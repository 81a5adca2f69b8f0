// Action spaces as data (docs/design.md, "Action spaces and action maps").
//
// A discrete space is a table of torques: action index k applies torques[k].
// A continuous space is a sorted union of disjoint closed torque intervals;
// an action outside it is projected onto the nearest point of the union (ties
// go to the lower interval). The space has its true shape: the restricted
// Acrobot {-1, +1} has exactly two actions.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace qshape {

struct TorqueInterval {
  double low;
  double high;
};

class ActionSpace {
 public:
  enum class Kind { Discrete, Continuous };

  // A discrete space over `torques` (at least one, finite, distinct).
  static ActionSpace discrete(std::vector<double> torques);
  // A continuous space over the union of `intervals` (at least one, finite,
  // low <= high, given in increasing order and pairwise disjoint).
  static ActionSpace continuous(std::vector<TorqueInterval> intervals);

  Kind kind() const { return kind_; }
  bool is_discrete() const { return kind_ == Kind::Discrete; }
  // Number of discrete actions (0 for a continuous space).
  std::size_t num_actions() const { return torques_.size(); }
  const std::vector<double>& torques() const { return torques_; }
  const std::vector<TorqueInterval>& intervals() const { return intervals_; }
  // Lowest and highest torque of the space.
  double low() const;
  double high() const;

  // Torque of discrete action `index`; throws std::out_of_range naming the
  // index and the space when it is not an action of this space.
  double torque(long long index) const;
  // Nearest point of a continuous space to torque `u` (u must be finite).
  double project(double u) const;

  // For example "Discrete{-1, 1}" or "Box[-2, -1] U [1, 2]".
  std::string describe() const;
  bool operator==(const ActionSpace&) const = default;

 private:
  ActionSpace() = default;
  Kind kind_ = Kind::Discrete;
  std::vector<double> torques_;
  std::vector<TorqueInterval> intervals_;
  friend bool operator==(const TorqueInterval& a, const TorqueInterval& b) {
    return a.low == b.low && a.high == b.high;
  }
};

}  // namespace qshape
