// The identity of a training run: what its file stores as root attributes.
#pragma once

#include <cstdint>
#include <string>

#include "qshape/core/algo.hpp"

namespace qshape {

struct RunInfo {
  std::string task;
  Algo algo = Algo::Dqn;
  std::string method = "scratch";  // the method's label (method.hpp, MethodSpec::label)
  std::uint64_t seed = 0;
  std::string config_toml;  // every setting, as TOML
  std::string source_model;  // transfer methods: path of the source run file ("" for scratch)
  std::string source_hash;   // transfer methods: network_hash of the source's embedding network
  std::string z_file;        // shaping methods: path of the Z file
  std::int64_t format_version = 0;  // of the file it was read from (0: a run in memory)
};

}  // namespace qshape
