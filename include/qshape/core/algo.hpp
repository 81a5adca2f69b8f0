// The learning algorithms as a type, with one table of what differs between
// them; their names appear only where text is parsed (command lines, grid
// files, run-file attributes).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace qshape {

enum class Algo { Dqn, Td3, Ddpg };

struct AlgoTraits {
  std::string name;                    // "dqn", "td3", "ddpg": also the preset directory data/presets/<name>
  bool discrete;                       // dqn: discrete tasks; td3, ddpg: continuous ones
  std::size_t num_critics;             // td3: 2, ddpg: 1, dqn: 0
  std::vector<std::string> networks;   // saved under /model, in order: q_network; actor, critic_0, ...
  std::string embedding_network;       // the network whose last hidden layer is the embedding z
};

const AlgoTraits& algo_traits(Algo algo);
inline const std::string& algo_name(Algo algo) { return algo_traits(algo).name; }
// Every algorithm's name, in the enum's order.
const std::vector<std::string>& algo_names();
// The algorithm of that name; throws std::invalid_argument naming it and the known ones.
Algo algo_by_name(const std::string& name);

}  // namespace qshape
