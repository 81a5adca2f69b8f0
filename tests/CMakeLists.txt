find_package(GTest REQUIRED)
include(GoogleTest)

# One test program per source area: tests/test_<area>.cpp.
file(GLOB QSHAPE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(source ${QSHAPE_TEST_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE qshape::qshape GTest::gtest_main qshape_flags)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/kernels)
  target_compile_definitions(${name} PRIVATE
    QSHAPE_CLI_PATH="$<TARGET_FILE:qshape_cli>"
    QSHAPE_TOOLS_DIR="${PROJECT_SOURCE_DIR}/tools")
  add_dependencies(${name} qshape_cli)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endforeach()
