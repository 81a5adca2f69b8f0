// libFuzzer target: the run-file readers on arbitrary bytes (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/io/run_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace qshape;
  const std::string path = fuzz::file_of(data, size);
  fuzz::refuse_or_read([&] { read_run_info(path); });
  fuzz::refuse_or_read([&] { read_run_task(path); });
  fuzz::refuse_or_read([&] { read_run_curves(h5::File::open(path).root()); });
  fuzz::refuse_or_read([&] { load_run_model(path, "q_network"); });
  fuzz::refuse_or_read([&] { load_run_model(path, "actor"); });
  fuzz::refuse_or_read([&] { load_source_model(path); });
  return 0;
}
