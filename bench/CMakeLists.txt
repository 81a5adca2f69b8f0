find_package(benchmark REQUIRED)

# Google Benchmark programs: bench/bench_<area>.cpp.
file(GLOB QSHAPE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(source ${QSHAPE_BENCH_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE qshape::io benchmark::benchmark_main qshape_flags)
endforeach()
