# libFuzzer targets, one per tests/fuzz/fuzz_<reader>.cpp (tools/fuzz.sh builds and runs them).
file(GLOB QSHAPE_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(source ${QSHAPE_FUZZ_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE qshape::io qshape_flags)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
