// libFuzzer target: the grid parser on arbitrary text must throw
// std::exception or return, never crash, leak or hit undefined behaviour.
// Not part of the CMake build; with Debian's clang, after a build in build/:
//   clang++ -std=c++20 -O1 -g -fsanitize=fuzzer,address,undefined -Iinclude -Isrc \
//     -I/usr/include/eigen3 -I/usr/include/hdf5/serial -DEIGEN_DONT_PARALLELIZE \
//     src/experiment/experiment_config.cpp tests/fuzz/fuzz_grid.cpp build/libqshape_io.a build/libqshape.a \
//     -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5 -ltomlplusplus -fopenmp -o fuzz_grid
//   mkdir -p corpus && QSHAPE_DATA_DIR=$PWD/data ./fuzz_grid -max_total_time=120 -max_len=4096 corpus data/experiments
#include <cstddef>
#include <cstdint>
#include <exception>
#include <string>

#include "qshape/experiment/experiment_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    qshape::parse_grid_config(std::string(reinterpret_cast<const char*>(data), size), "fuzz.toml");
  } catch (const std::exception&) {
  }
  return 0;
}
