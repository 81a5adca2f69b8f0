find_package(GTest REQUIRED)
include(GoogleTest)

# The MPI launcher the CLI's distributed grid is tested with (empty: not built with MPI).
set(QSHAPE_TEST_MPIEXEC "")
if(QSHAPE_MPI)
  set(QSHAPE_TEST_MPIEXEC "${MPIEXEC_EXECUTABLE}")
endif()

# One test program per source area: tests/test_<area>.cpp.
file(GLOB QSHAPE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(source ${QSHAPE_TEST_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE qshape::io GTest::gtest_main qshape_flags hwy::hwy)
  target_compile_definitions(${name} PRIVATE
    QSHAPE_CLI_PATH="$<TARGET_FILE:qshape_cli>"
    QSHAPE_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools"
    QSHAPE_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
    QSHAPE_MPIEXEC="${QSHAPE_TEST_MPIEXEC}")
  add_dependencies(${name} qshape_cli)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  # All test programs share one precompiled header, built with the first.
  if(NOT QSHAPE_TEST_PCH_OWNER)
    set(QSHAPE_TEST_PCH_OWNER ${name})
    target_precompile_headers(${name} PRIVATE ${QSHAPE_PCH_HEADERS} <gtest/gtest.h>)
  else()
    target_precompile_headers(${name} REUSE_FROM ${QSHAPE_TEST_PCH_OWNER})
  endif()
endforeach()

# The layers (docs/design.md, "Layers"): no include runs up a layer, and no
# header below io reaches HDF5 or toml++ (tools/check_layers.py reads the
# include graph) ...
if(Python3_Interpreter_FOUND)
  add_test(NAME Layers.NoIncludeRunsUp
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/check_layers.py ${PROJECT_SOURCE_DIR})
endif()
# ... and each of those headers compiles alone with neither HDF5's include
# path nor the library's: one translation unit per header, built with the tests.
if(NOT QSHAPE_SANITIZE)
  set(QSHAPE_HEADER_CHECK_SOURCES "")
  foreach(layer core kernels envs nn transfer agents)
    file(GLOB headers CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/include/qshape/${layer}/*.hpp)
    foreach(header ${headers})
      get_filename_component(name ${header} NAME_WE)
      set(source ${CMAKE_CURRENT_BINARY_DIR}/header_check/${layer}_${name}.cpp)
      file(CONFIGURE OUTPUT ${source} CONTENT "#include \"qshape/${layer}/${name}.hpp\"\n")
      list(APPEND QSHAPE_HEADER_CHECK_SOURCES ${source})
    endforeach()
  endforeach()
  add_library(qshape_header_check OBJECT ${QSHAPE_HEADER_CHECK_SOURCES})
  target_include_directories(qshape_header_check PRIVATE ${PROJECT_SOURCE_DIR}/include)
  target_link_libraries(qshape_header_check PRIVATE Eigen3::Eigen OpenMP::OpenMP_CXX qshape_flags)
endif()

# `cmake --install` into a scratch prefix, moved elsewhere: the moved program
# trains with its own data, and a find_package(qshape) project builds and runs
# against it (tests/install/test_install.sh).
set(QSHAPE_INSTALL_TEST_DIR ${CMAKE_CURRENT_BINARY_DIR}/install_test)
set(QSHAPE_INSTALL_TEST ${CMAKE_CURRENT_SOURCE_DIR}/install/test_install.sh)
add_test(NAME Install.Prefix COMMAND ${QSHAPE_INSTALL_TEST} setup ${PROJECT_BINARY_DIR} ${QSHAPE_INSTALL_TEST_DIR})
add_test(NAME Install.MovedPrefixTrains COMMAND ${QSHAPE_INSTALL_TEST} train ${QSHAPE_INSTALL_TEST_DIR})
set_tests_properties(Install.Prefix PROPERTIES FIXTURES_SETUP qshape_installed)
set_tests_properties(Install.MovedPrefixTrains PROPERTIES FIXTURES_REQUIRED qshape_installed)
# The consumer builds without sanitizers, so it cannot link a sanitizer build's library.
if(NOT QSHAPE_SANITIZE)
  add_test(NAME Install.FindPackageConsumer
           COMMAND ${QSHAPE_INSTALL_TEST} consumer ${QSHAPE_INSTALL_TEST_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/install/consumer)
  set_tests_properties(Install.FindPackageConsumer PROPERTIES FIXTURES_REQUIRED qshape_installed)
endif()
