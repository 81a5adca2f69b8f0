// libFuzzer target: the task-file parser on arbitrary text (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/io/task_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  qshape::fuzz::refuse_or_read([&] { qshape::parse_task_toml(qshape::fuzz::text_of(data, size), "fuzz.toml"); });
  return 0;
}
