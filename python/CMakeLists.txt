# The Python module qshape (docs/python.md): the extension _qshape
# (src/python/*.cpp) next to the pure-Python package python/qshape/, both in
# build/python/qshape/, so that `PYTHONPATH=build/python` imports it.
set(QSHAPE_PYTHON_BUILD_DIR ${PROJECT_BINARY_DIR}/python)

file(GLOB QSHAPE_PYTHON_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/python/*.cpp)
# NO_EXTRAS: no link-time optimisation (the library is not built for it) and no stripping.
pybind11_add_module(_qshape MODULE NO_EXTRAS ${QSHAPE_PYTHON_SOURCES})
target_link_libraries(_qshape PRIVATE qshape::io qshape_flags)
target_include_directories(_qshape PRIVATE ${PROJECT_SOURCE_DIR}/src/python)
# The library's symbols stay inside the extension.
target_link_options(_qshape PRIVATE -Wl,--exclude-libs,ALL)
set_target_properties(_qshape PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${QSHAPE_PYTHON_BUILD_DIR}/qshape)

# The pure-Python part, copied into the build tree (again whenever a file changes).
file(GLOB QSHAPE_PYTHON_PACKAGE CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/qshape/*.py)
foreach(file ${QSHAPE_PYTHON_PACKAGE})
  get_filename_component(name ${file} NAME)
  configure_file(${file} ${QSHAPE_PYTHON_BUILD_DIR}/qshape/${name} COPYONLY)
endforeach()

# `cmake --install` puts the package into a site-packages directory under the
# prefix: PYTHONPATH=<prefix>/lib/python3.X/site-packages imports it.
set(QSHAPE_PYTHON_INSTALL_DIR
    "lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/site-packages"
    CACHE STRING "Where `cmake --install` puts the Python package qshape, relative to the prefix")
install(TARGETS _qshape LIBRARY DESTINATION ${QSHAPE_PYTHON_INSTALL_DIR}/qshape)
install(FILES ${QSHAPE_PYTHON_PACKAGE} DESTINATION ${QSHAPE_PYTHON_INSTALL_DIR}/qshape)

if(QSHAPE_TESTS)
  # The C++ side of the bit-for-bit comparisons: steps a batch from the
  # library directly and writes every column (python/tests/vec_trace.cpp).
  add_executable(qshape_vec_trace ${CMAKE_CURRENT_SOURCE_DIR}/tests/vec_trace.cpp)
  target_link_libraries(qshape_vec_trace PRIVATE qshape::io qshape_flags)
  set_target_properties(qshape_vec_trace PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${QSHAPE_PYTHON_BUILD_DIR})

  # One ctest test per python/tests/test_*.py, run with pytest by the
  # interpreter the module was built for.
  file(GLOB QSHAPE_PYTHON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.py)
  foreach(test ${QSHAPE_PYTHON_TESTS})
    get_filename_component(name ${test} NAME_WE)
    add_test(NAME python.${name}
             COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${test})
    set_tests_properties(python.${name} PROPERTIES ENVIRONMENT
      "PYTHONPATH=${QSHAPE_PYTHON_BUILD_DIR};PYTHONDONTWRITEBYTECODE=1;QSHAPE_CLI=$<TARGET_FILE:qshape_cli>;QSHAPE_VEC_TRACE=$<TARGET_FILE:qshape_vec_trace>;QSHAPE_DATA_DIR=${PROJECT_SOURCE_DIR}/data")
  endforeach()
endif()
