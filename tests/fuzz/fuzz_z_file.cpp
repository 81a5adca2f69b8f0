// libFuzzer target: the Z-file reader on arbitrary bytes (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/io/z_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  qshape::fuzz::refuse_or_read([&] { qshape::read_z_file(qshape::fuzz::file_of(data, size)); });
  return 0;
}
