// libFuzzer target: the grid parser on arbitrary text (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/experiment/experiment_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  qshape::fuzz::refuse_or_read([&] { qshape::parse_grid_config(qshape::fuzz::text_of(data, size), "fuzz.toml"); });
  return 0;
}
