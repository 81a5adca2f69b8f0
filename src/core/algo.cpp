#include "qshape/core/algo.hpp"

#include <stdexcept>

#include "qshape/core/text.hpp"

namespace qshape {

namespace {

const std::vector<AlgoTraits>& table() {
  static const std::vector<AlgoTraits> traits{
      {"dqn", true, 0, {"q_network"}, "q_network"},
      {"td3", false, 2, {"actor", "critic_0", "critic_1"}, "critic_0"},
      {"ddpg", false, 1, {"actor", "critic_0"}, "critic_0"},
  };
  return traits;
}

}  // namespace

const AlgoTraits& algo_traits(Algo algo) { return table()[static_cast<std::size_t>(algo)]; }

const std::vector<std::string>& algo_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& t : table()) n.push_back(t.name);
    return n;
  }();
  return names;
}

Algo algo_by_name(const std::string& name) {
  for (std::size_t i = 0; i < table().size(); ++i)
    if (table()[i].name == name) return static_cast<Algo>(i);
  throw std::invalid_argument("unknown algo '" + name + "'; known algos: " + joined(algo_names()));
}

}  // namespace qshape
