// libFuzzer target: the replay-buffer reader on arbitrary bytes, read from
// the group /replay as in a run file (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/io/replay_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace qshape;
  fuzz::refuse_or_read([&] {
    read_replay_buffer(h5::File::open(fuzz::file_of(data, size)).root().open_group("replay"));
  });
  return 0;
}
