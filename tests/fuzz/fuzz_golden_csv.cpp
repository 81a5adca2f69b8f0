// libFuzzer target: the golden-trajectory CSV reader on arbitrary bytes, and
// the replay of what it accepts, as `qshape verify-golden` does (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/envs/golden.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace qshape;
  const std::string path = fuzz::file_of(data, size);
  fuzz::refuse_or_read([&] {
    const GoldenFile file = read_golden_csv(path);
    for (const GoldenPrecision precision : {GoldenPrecision::Double, GoldenPrecision::Float})
      for (const bool numpy2 : {false, true})
        if (!numpy2 || file.env == GoldenEnv::Pendulum) replay_golden(file, precision, numpy2);
  });
  return 0;
}
