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
  target_link_libraries(${name} PRIVATE qshape::qshape GTest::gtest_main qshape_flags)
  target_compile_definitions(${name} PRIVATE
    QSHAPE_CLI_PATH="$<TARGET_FILE:qshape_cli>"
    QSHAPE_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools"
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
