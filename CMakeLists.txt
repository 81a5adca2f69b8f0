cmake_minimum_required(VERSION 3.25)
project(qshape VERSION 0.1.0 LANGUAGES C CXX)

option(QSHAPE_TESTS "Build the GoogleTest suite" ON)
option(QSHAPE_BENCH "Build the Google Benchmark programs" ON)
option(QSHAPE_NATIVE "Compile for this machine's instruction set (-march=native)" ON)
option(QSHAPE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(QSHAPE_MPI "qshape experiment spreads a grid over the ranks of an MPI launch" ON)
option(QSHAPE_FUZZ "Build the libFuzzer targets of tests/fuzz with clang, ASan and UBSan (tools/fuzz.sh)" OFF)

# Rebuilds of unchanged files come from ccache when it is installed.
find_program(QSHAPE_CCACHE ccache)
if(QSHAPE_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_C_COMPILER_LAUNCHER ${QSHAPE_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${QSHAPE_CCACHE})
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(CLI11 REQUIRED)
find_package(tomlplusplus 3 REQUIRED)
if(QSHAPE_MPI)
  find_package(MPI REQUIRED COMPONENTS C)
endif()

# Flags shared by every target of ours, set per target (never globally).
add_library(qshape_flags INTERFACE)
target_compile_options(qshape_flags INTERFACE -Wall -Wextra -Wpedantic)
if(QSHAPE_NATIVE)
  target_compile_options(qshape_flags INTERFACE -march=native)
endif()
if(QSHAPE_SANITIZE)
  target_compile_options(qshape_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(qshape_flags INTERFACE -fsanitize=address,undefined)
endif()
if(QSHAPE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "QSHAPE_FUZZ=ON needs clang (libFuzzer): configure a fresh build directory with "
                        "CC=clang-14 CXX=clang++-14, as tools/fuzz.sh does")
  endif()
  # The library is instrumented for coverage; each fuzz target links libFuzzer's main.
  target_compile_options(qshape_flags INTERFACE -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                                                -fno-sanitize-recover=all -Wno-pass-failed)  # -O1: no `omp simd`
  target_link_options(qshape_flags INTERFACE -fsanitize=address,undefined)
endif()

# The library's layers, bottom up (docs/design.md, "Layers"): src/<layer>/
# mirrors include/qshape/<layer>/. The reference twins
# (src/kernels/*_reference.cpp) must replay Gymnasium bit for bit, so they get
# no fused multiply-add contraction and no builtin folding of pow(x, 2.0) into x*x.
set(QSHAPE_LAYERS core kernels envs nn transfer agents io bench experiment)
set(QSHAPE_LIBRARY_SOURCES "")
foreach(layer ${QSHAPE_LAYERS})
  file(GLOB layer_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${layer}/*.cpp)
  list(APPEND QSHAPE_LIBRARY_SOURCES ${layer_sources})
endforeach()
file(GLOB QSHAPE_REFERENCE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/kernels/*_reference.cpp)
set_source_files_properties(${QSHAPE_REFERENCE_SOURCES} PROPERTIES
  COMPILE_OPTIONS "-ffp-contract=off;-fno-builtin"
  # A precompiled header must be built with the same options as its users.
  SKIP_PRECOMPILE_HEADERS ON)

# Precompiled headers: CLI11 and GoogleTest are parsed once per target
# instead of once per file (about 9% of a clean build's compile time). Eigen
# stays out: GCC 12's false AVX-512 -Wmaybe-uninitialized warnings come back,
# as the pragmas of qshape/eigen.hpp do not survive precompilation.
set(QSHAPE_PCH_HEADERS <algorithm> <cmath> <cstdint> <stdexcept> <string> <vector>)

add_library(qshape ${QSHAPE_LIBRARY_SOURCES})
add_library(qshape::qshape ALIAS qshape)
target_include_directories(qshape
  PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(qshape
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX ${HDF5_C_LIBRARIES}
  PRIVATE qshape_flags)
if(QSHAPE_FUZZ)
  # toml++'s parser compiled into the library (not Debian's shared one), so
  # that the fuzzers instrument it and its assertions are on.
  target_compile_definitions(qshape PRIVATE TOML_HEADER_ONLY=1)
else()
  target_link_libraries(qshape PRIVATE tomlplusplus::tomlplusplus)
endif()
target_include_directories(qshape PUBLIC ${HDF5_C_INCLUDE_DIRS})
target_precompile_headers(qshape PRIVATE ${QSHAPE_PCH_HEADERS})
target_compile_definitions(qshape PUBLIC QSHAPE_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  # One training run is single-threaded and deterministic; parallelism comes
  # from running many runs at once. Without this, Eigen would split its GEMMs
  # over OpenMP threads (we link OpenMP for the environment batches).
  EIGEN_DONT_PARALLELIZE)

file(GLOB QSHAPE_CLI_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/cli/*.cpp)
add_executable(qshape_cli ${QSHAPE_CLI_SOURCES})
set_target_properties(qshape_cli PROPERTIES OUTPUT_NAME qshape)
target_link_libraries(qshape_cli PRIVATE qshape::qshape CLI11::CLI11 qshape_flags)
target_precompile_headers(qshape_cli PRIVATE ${QSHAPE_PCH_HEADERS} <CLI/CLI.hpp>)
target_include_directories(qshape_cli PRIVATE ${PROJECT_SOURCE_DIR}/src/cli)
# `qshape --version`: the project version and, in a git checkout, the commit
# the build was configured at.
execute_process(COMMAND git -C ${PROJECT_SOURCE_DIR} rev-parse --short=12 HEAD
                OUTPUT_VARIABLE QSHAPE_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
set(QSHAPE_VERSION_TEXT "${PROJECT_VERSION}")
if(QSHAPE_GIT_COMMIT)
  string(APPEND QSHAPE_VERSION_TEXT " (git ${QSHAPE_GIT_COMMIT})")
endif()
set_property(SOURCE ${PROJECT_SOURCE_DIR}/src/cli/main.cpp APPEND PROPERTY COMPILE_DEFINITIONS
             QSHAPE_VERSION_TEXT="${QSHAPE_VERSION_TEXT}")
# `qshape report --png` runs tools/plot_results.py from the source tree.
target_compile_definitions(qshape_cli PRIVATE QSHAPE_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools")
if(QSHAPE_MPI)
  # Only the CLI talks to MPI (src/cli/mpi_world.cpp); the library does not.
  target_link_libraries(qshape_cli PRIVATE MPI::MPI_C)
  target_compile_definitions(qshape_cli PRIVATE QSHAPE_MPI=1)
else()
  target_compile_definitions(qshape_cli PRIVATE QSHAPE_MPI=0)
endif()

# The Python module `qshape` (python/, docs/python.md): built by default when
# Python 3 (with its headers) and pybind11 are found. The interpreter is
# Debian's /usr/bin/python3 unless Python3_EXECUTABLE says otherwise (the
# `python3` on PATH may be a pyenv shim without Debian's packages).
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python the qshape module is built for and tested with")
endif()
find_package(Python3 3.8 COMPONENTS Interpreter Development.Module)
if(Python3_FOUND)
  find_package(pybind11 2.6 CONFIG QUIET)
endif()
set(QSHAPE_PYTHON_DEFAULT OFF)
if(NOT (Python3_FOUND AND pybind11_FOUND))
  message(STATUS "qshape: not building the Python module: needs Python 3 with its headers and pybind11 "
                 "(Debian: python3-dev pybind11-dev; tools/setup.sh installs them), then -DQSHAPE_PYTHON=ON")
elseif(QSHAPE_SANITIZE)
  # An extension built with AddressSanitizer loads only into a process that
  # starts with the ASan runtime, which /usr/bin/python3 does not.
  message(STATUS "qshape: not building the Python module under QSHAPE_SANITIZE (Python does not load the ASan runtime)")
else()
  set(QSHAPE_PYTHON_DEFAULT ON)
endif()
option(QSHAPE_PYTHON "Build the Python module qshape into build/python (needs Python 3 and pybind11)"
       ${QSHAPE_PYTHON_DEFAULT})
if(QSHAPE_PYTHON)
  if(NOT (Python3_FOUND AND pybind11_FOUND))
    message(FATAL_ERROR "QSHAPE_PYTHON=ON needs Python 3 with its headers and pybind11 (Debian: python3-dev pybind11-dev)")
  endif()
  # The extension links the static library into a shared object. Without
  # semantic interposition the library's code is compiled as it is without PIC.
  set_target_properties(qshape PROPERTIES POSITION_INDEPENDENT_CODE ON)
  target_compile_options(qshape PRIVATE -fno-semantic-interposition)
endif()

if(QSHAPE_FUZZ)
  set_target_properties(qshape_cli PROPERTIES EXCLUDE_FROM_ALL ON)  # a fuzzing build makes the fuzzers only
  add_subdirectory(tests/fuzz)
endif()
if(QSHAPE_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(QSHAPE_PYTHON)
  add_subdirectory(python)
endif()
if(QSHAPE_BENCH)
  add_subdirectory(bench)
endif()
