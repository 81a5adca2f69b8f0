# A C++ user's project: find_package(qshape) and one program on qshape::qshape
# (tests/install/test_install.sh builds it against an installed, moved prefix).
cmake_minimum_required(VERSION 3.25)
project(qshape_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(qshape 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE qshape::qshape)
