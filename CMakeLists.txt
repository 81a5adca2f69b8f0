cmake_minimum_required(VERSION 3.25)
project(qshape VERSION 0.1.0 LANGUAGES C CXX)

option(QSHAPE_TESTS "Build the GoogleTest suite" ON)
option(QSHAPE_BENCH "Build the Google Benchmark programs" ON)
# Off, the binary runs on any machine of its architecture, and the Highway
# kernels (environment steps, float dense layers, the explicit potential's
# product) still pick the best code for the CPU at run time; on, Eigen's own
# products (double precision) and the potential kernels' GCC vectors are
# compiled for this machine too, and the binary runs only on CPUs like it.
option(QSHAPE_NATIVE "Compile everything for this machine's instruction set (-march=native)" OFF)
option(QSHAPE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(QSHAPE_MPI "qshape experiment spreads a grid over the ranks of an MPI launch" ON)
option(QSHAPE_FUZZ "Build the libFuzzer targets of tests/fuzz with clang, ASan and UBSan (tools/fuzz.sh)" OFF)

# Rebuilds of unchanged files come from ccache when it is installed, in any
# clone or build directory: paths are hashed relative to the source tree, and
# no header is precompiled (a precompiled header's bytes differ from one
# build to the next, and ccache, which hashes them, would miss on every file
# that uses it).
find_program(QSHAPE_CCACHE ccache)
if(QSHAPE_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(QSHAPE_CCACHE_LAUNCHER ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${PROJECT_SOURCE_DIR} ${QSHAPE_CCACHE})
  set(CMAKE_C_COMPILER_LAUNCHER ${QSHAPE_CCACHE_LAUNCHER})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${QSHAPE_CCACHE_LAUNCHER})
  set(CMAKE_DISABLE_PRECOMPILE_HEADERS ON)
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
# Google Highway: explicit SIMD compiled for several targets, the best of
# which each call runs (dynamic dispatch), for the environment steps.
find_package(hwy 1.0 REQUIRED)

# Flags shared by every target of ours, set per target (never globally).
set(QSHAPE_COMPILE_OPTIONS -Wall -Wextra -Wpedantic)
if(QSHAPE_NATIVE)
  list(APPEND QSHAPE_COMPILE_OPTIONS -march=native)
endif()
if(QSHAPE_SANITIZE)
  list(APPEND QSHAPE_COMPILE_OPTIONS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
endif()
add_library(qshape_flags INTERFACE)
target_compile_options(qshape_flags INTERFACE ${QSHAPE_COMPILE_OPTIONS})
if(QSHAPE_SANITIZE)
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
# mirrors include/qshape/<layer>/. Two libraries: `qshape` holds the layers
# below io, whose headers use neither HDF5 nor toml++ (installed for C++
# users as qshape::qshape, docs/install.md); `qshape_io` the layers from io
# up, on top of it. The reference twins (src/kernels/*_reference.cpp) must
# replay Gymnasium bit for bit, so they get no fused multiply-add contraction
# and no builtin folding of pow(x, 2.0) into x*x.
set(QSHAPE_CORE_LAYERS core kernels envs nn transfer agents)
set(QSHAPE_IO_LAYERS io bench experiment)
foreach(part CORE IO)
  set(QSHAPE_${part}_SOURCES "")
  foreach(layer ${QSHAPE_${part}_LAYERS})
    file(GLOB layer_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${layer}/*.cpp)
    list(APPEND QSHAPE_${part}_SOURCES ${layer_sources})
  endforeach()
endforeach()
file(GLOB QSHAPE_REFERENCE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/kernels/*_reference.cpp)
set_source_files_properties(${QSHAPE_REFERENCE_SOURCES} PROPERTIES
  COMPILE_OPTIONS "-ffp-contract=off;-fno-builtin"
  # A precompiled header must be built with the same options as its users.
  SKIP_PRECOMPILE_HEADERS ON)
# The Highway kernels (docs/kernels.md, "Kernel targets") are compiled for
# the architecture's baseline, so that every build, -march=native too,
# carries all of Highway's targets and picks one at run time; they fuse
# exactly the multiply-adds they spell (hn::MulAdd), the same in every lane.
# foreach_target.h includes the file again through its own folder.
set(QSHAPE_HIGHWAY_SOURCES "")
foreach(file env_fast fma_peak kernel_target mlp_simd)
  list(APPEND QSHAPE_HIGHWAY_SOURCES ${PROJECT_SOURCE_DIR}/src/kernels/${file}.cpp)
endforeach()
set(QSHAPE_HIGHWAY_OPTIONS -ffp-contract=off)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64)$")
  list(APPEND QSHAPE_HIGHWAY_OPTIONS -march=x86-64)
endif()
set_source_files_properties(${QSHAPE_HIGHWAY_SOURCES} PROPERTIES
  COMPILE_OPTIONS "${QSHAPE_HIGHWAY_OPTIONS}"
  INCLUDE_DIRECTORIES ${PROJECT_SOURCE_DIR}/src/kernels
  SKIP_PRECOMPILE_HEADERS ON)
# potential_kernels.cpp passes 64-byte GCC vectors between functions of its
# own; without AVX-512 GCC notes that their ABI differs, which does not
# matter for functions that no other file calls.
set_source_files_properties(${PROJECT_SOURCE_DIR}/src/kernels/potential_kernels.cpp
  PROPERTIES COMPILE_OPTIONS -Wno-psabi)
# The build tree, so that a program run from it finds the source tree's data/ (src/core/data_dir.cpp).
set_source_files_properties(${PROJECT_SOURCE_DIR}/src/core/data_dir.cpp PROPERTIES
  COMPILE_DEFINITIONS "QSHAPE_SOURCE_DIR=\"${PROJECT_SOURCE_DIR}\";QSHAPE_BINARY_DIR=\"${PROJECT_BINARY_DIR}\""
  SKIP_PRECOMPILE_HEADERS ON)

# Precompiled headers, where ccache is not installed: CLI11 and GoogleTest
# are parsed once per target instead of once per file (about 9% of a clean
# build's compile time). Eigen stays out: GCC 12's false AVX-512
# -Wmaybe-uninitialized warnings come back, as the pragmas of
# qshape/eigen.hpp do not survive precompilation.
set(QSHAPE_PCH_HEADERS <algorithm> <cmath> <cstdint> <stdexcept> <string> <vector>)
# Not in a fuzzing build: it has neither CLI11 nor GoogleTest to precompile,
# and clang's precompiled header holds the build directory's paths, so that
# ccache (which hashes the header's bytes) would miss on every file using it
# in any other clone or build directory; without it, a fresh clone's fuzzing
# build comes from the cache.
if(QSHAPE_FUZZ)
  set(CMAKE_DISABLE_PRECOMPILE_HEADERS ON)
endif()

# Provenance (include/qshape/kernels/build_info.hpp): the version, the commit
# the build was configured at ("-dirty" if tracked files differed from it;
# the configuration is redone when HEAD, its branch or the index changes),
# the compiler and the library's flags, given to src/kernels/build_info.cpp alone.
set(QSHAPE_BUILD_GIT_COMMIT unknown)
execute_process(COMMAND git -C ${PROJECT_SOURCE_DIR} rev-parse --short=12 HEAD
                OUTPUT_VARIABLE git_commit OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE git_failed)
if(NOT git_failed AND git_commit)
  set(QSHAPE_BUILD_GIT_COMMIT ${git_commit})
  execute_process(COMMAND git -C ${PROJECT_SOURCE_DIR} status --porcelain --untracked-files=no
                  OUTPUT_VARIABLE git_changes ERROR_QUIET)
  if(git_changes)
    string(APPEND QSHAPE_BUILD_GIT_COMMIT "-dirty")
  endif()
  execute_process(COMMAND git -C ${PROJECT_SOURCE_DIR} symbolic-ref -q HEAD
                  OUTPUT_VARIABLE git_branch OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  foreach(ref HEAD index packed-refs ${git_branch})
    execute_process(COMMAND git -C ${PROJECT_SOURCE_DIR} rev-parse --path-format=absolute --git-path ${ref}
                    OUTPUT_VARIABLE ref_path OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
    if(ref_path AND EXISTS ${ref_path})
      set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${ref_path})
    endif()
  endforeach()
endif()
string(TOUPPER "${CMAKE_BUILD_TYPE}" build_type)
string(JOIN " " QSHAPE_BUILD_FLAGS ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${build_type}} ${QSHAPE_COMPILE_OPTIONS})
string(STRIP "${CMAKE_BUILD_TYPE}: ${QSHAPE_BUILD_FLAGS}" QSHAPE_BUILD_FLAGS)
set_source_files_properties(${PROJECT_SOURCE_DIR}/src/kernels/build_info.cpp PROPERTIES
  COMPILE_DEFINITIONS "QSHAPE_BUILD_VERSION=\"${PROJECT_VERSION}\";QSHAPE_BUILD_GIT_COMMIT=\"${QSHAPE_BUILD_GIT_COMMIT}\";QSHAPE_BUILD_COMPILER=\"${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}\";QSHAPE_BUILD_FLAGS=\"${QSHAPE_BUILD_FLAGS}\""
  SKIP_PRECOMPILE_HEADERS ON)

include(GNUInstallDirs)
add_library(qshape ${QSHAPE_CORE_SOURCES})
add_library(qshape::qshape ALIAS qshape)
target_include_directories(qshape
  PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE ${PROJECT_SOURCE_DIR}/src)
# Users of the headers compile for the same instruction set: Eigen's
# alignment, and so the layout of its fixed-size members, depends on it.
target_compile_options(qshape INTERFACE $<$<BOOL:${QSHAPE_NATIVE}>:-march=native>)
target_link_libraries(qshape
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX
  PRIVATE $<BUILD_INTERFACE:qshape_flags> hwy::hwy)
# Highway's AVX3_DL target (Ice Lake, Zen 4 and later: AVX-512 with VNNI,
# VBMI2, ...) besides SSE4, AVX2 and AVX3; SSSE3 machines run the baseline,
# and SVE is left out (docs/kernels.md). Public, so that the tests enumerate
# the same targets as the kernels.
target_compile_definitions(qshape PUBLIC HWY_WANT_AVX3_DL=1
  "HWY_DISABLED_TARGETS=(HWY_SSSE3|HWY_SVE|HWY_SVE2|HWY_SVE_256|HWY_SVE2_128)")
target_precompile_headers(qshape PRIVATE ${QSHAPE_PCH_HEADERS})
# One training run is single-threaded and deterministic; parallelism comes
# from running many runs at once. Without this, Eigen would split its GEMMs
# over OpenMP threads (we link OpenMP for the environment batches).
target_compile_definitions(qshape PUBLIC EIGEN_DONT_PARALLELIZE)

add_library(qshape_io ${QSHAPE_IO_SOURCES})
add_library(qshape::io ALIAS qshape_io)
target_include_directories(qshape_io PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_include_directories(qshape_io PUBLIC ${HDF5_C_INCLUDE_DIRS})
target_link_libraries(qshape_io PUBLIC qshape ${HDF5_C_LIBRARIES} PRIVATE qshape_flags)
target_precompile_headers(qshape_io PRIVATE ${QSHAPE_PCH_HEADERS})
# toml++: Debian's shared library, or in a fuzzing build its parser compiled
# into ours, so that the fuzzers instrument it and its assertions are on.
foreach(library qshape qshape_io)
  if(QSHAPE_FUZZ)
    target_compile_definitions(${library} PRIVATE TOML_HEADER_ONLY=1)
  else()
    target_link_libraries(${library} PRIVATE tomlplusplus::tomlplusplus)
  endif()
endforeach()

file(GLOB QSHAPE_CLI_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/cli/*.cpp)
add_executable(qshape_cli ${QSHAPE_CLI_SOURCES})
set_target_properties(qshape_cli PROPERTIES OUTPUT_NAME qshape)
target_link_libraries(qshape_cli PRIVATE qshape::io CLI11::CLI11 qshape_flags)
target_precompile_headers(qshape_cli PRIVATE ${QSHAPE_PCH_HEADERS} <CLI/CLI.hpp>)
target_include_directories(qshape_cli PRIVATE ${PROJECT_SOURCE_DIR}/src/cli)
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
  set_target_properties(qshape qshape_io PROPERTIES POSITION_INDEPENDENT_CODE ON)
  target_compile_options(qshape PRIVATE -fno-semantic-interposition)
  target_compile_options(qshape_io PRIVATE -fno-semantic-interposition)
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

# `cmake --install` (docs/install.md): the program in bin/, its data (presets,
# tasks, grids, Gymnasium references) and the plotting tools in
# share/qshape/, where the program finds them wherever the prefix is moved;
# the library below io with its headers and a CMake package: find_package(qshape)
# gives qshape::qshape. The Python package goes in by python/CMakeLists.txt.
install(TARGETS qshape_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY data/presets data/tasks data/experiments data/reference
        DESTINATION ${CMAKE_INSTALL_DATADIR}/qshape)
install(FILES tools/plot_results.py tools/plot_potential.py tools/figure_common.py tools/check_run_file.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/qshape/tools)
foreach(layer ${QSHAPE_CORE_LAYERS})
  install(DIRECTORY include/qshape/${layer} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qshape)
endforeach()
install(TARGETS qshape EXPORT qshapeTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
set(QSHAPE_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/qshape)
install(EXPORT qshapeTargets NAMESPACE qshape:: DESTINATION ${QSHAPE_CMAKE_DIR})
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/qshapeConfig.cmake.in ${PROJECT_BINARY_DIR}/qshapeConfig.cmake
                              INSTALL_DESTINATION ${QSHAPE_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/qshapeConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/qshapeConfig.cmake ${PROJECT_BINARY_DIR}/qshapeConfigVersion.cmake
        DESTINATION ${QSHAPE_CMAKE_DIR})
