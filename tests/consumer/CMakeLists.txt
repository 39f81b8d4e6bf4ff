# A project outside cvsid that uses its installed package (ctest install_consumer builds it).
cmake_minimum_required(VERSION 3.25)
project(cvsid_consumer LANGUAGES C CXX)
find_package(cvsid 0.1 CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE cvsid::core)
