cmake_minimum_required(VERSION 3.25)
# C must be enabled: SUNDIALS' nvecopenmp target links OpenMP::OpenMP_C.
project(cvsid VERSION 0.1.0 LANGUAGES C CXX)
include(GNUInstallDirs)
include(cmake/version.cmake)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Portable by default: the compiler's x86-64 baseline, so an installed or packaged build runs on any
# x86-64 node (a binary built with -march=native on a login node can die with SIGILL on an older
# compute node). scripts/demo, scripts/test and local benchmarks pass -DCVSID_NATIVE=ON.
option(CVSID_NATIVE "Compile for the host CPU only (-march=native: AVX2/AVX-512 SIMD lanes)" OFF)
option(CVSID_BUILD_TESTS "Build the GoogleTest suite" ON)
option(CVSID_BUILD_BENCH "Build the benchmarks" ON)
option(CVSID_WITH_MPI "Build MPI distribution of studies (OpenMPI)" ON)
option(CVSID_FUZZ "Build libFuzzer harnesses (needs clang)" OFF)
# The Python module `cvsid` (python/): on by default when Debian's python3-dev and pybind11-dev
# are there. Debian's /usr/bin/python3 is the interpreter (h5py, pandas, matplotlib are its packages).
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter of the cvsid module")
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG QUIET)
if(Python3_FOUND AND pybind11_FOUND)
  option(CVSID_PYTHON "Build the Python module cvsid (python/, pybind11)" ON)
else()
  option(CVSID_PYTHON "Build the Python module cvsid (python/, pybind11)" OFF)
  message(STATUS "cvsid: Python module off: needs python3-dev and pybind11-dev (bash scripts/setup)")
endif()
if(CVSID_PYTHON)
  if(NOT Python3_FOUND OR NOT pybind11_FOUND)
    message(FATAL_ERROR "CVSID_PYTHON=ON needs python3-dev and pybind11-dev (bash scripts/setup), or -DCVSID_PYTHON=OFF")
  endif()
  # The module is a shared object linking the static libraries: they must be position independent.
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)
endif()

add_compile_options(-Wall -Wextra)
# GCC 12's AVX-512 intrinsics headers initialise locals with themselves (`__m256d __Y = __Y;`),
# which -Wmaybe-uninitialized reports wherever Eigen or xsimd inline them (GCC bug 105593).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  add_compile_options(-Wno-maybe-uninitialized)
endif()
if(CVSID_NATIVE)
  add_compile_options(-march=native)
endif()
# No -ffast-math: the batch integrator promises bit-identical results across batch layouts.
add_compile_options(-ffp-contract=off)

find_package(SUNDIALS 6.4 REQUIRED CONFIG COMPONENTS cvodes nvecserial sunlinsoldense sunmatrixdense)
find_package(Eigen3 3.4 REQUIRED CONFIG)
# xsimd (libxsimd-dev) is header-only: used by core/batch; its CMake target drags xtl, so not linked.
find_package(OpenMP REQUIRED COMPONENTS CXX)
set(HDF5_PREFER_PARALLEL OFF)
find_package(HDF5 1.10 REQUIRED COMPONENTS C CXX)
find_package(CLI11 REQUIRED CONFIG)
find_package(tomlplusplus REQUIRED CONFIG)
find_package(nlohmann_json REQUIRED CONFIG)
find_package(Ceres 2.1 REQUIRED)
find_package(NLopt 2.7 REQUIRED CONFIG)
if(CVSID_WITH_MPI)
  find_package(MPI REQUIRED COMPONENTS CXX)
endif()

add_subdirectory(base)
add_subdirectory(core)
add_subdirectory(data)
add_subdirectory(results)
add_subdirectory(fitting)
add_subdirectory(studies)
add_subdirectory(cli)
add_subdirectory(python)  # the pure-Python package always (cvsid plot); the compiled module with CVSID_PYTHON
include(cmake/install.cmake)  # cmake --install: executable, plot script, docs, exported package cvsid::
if(CVSID_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED CONFIG)
  add_subdirectory(tests)
endif()
if(CVSID_BUILD_BENCH)
  find_package(benchmark REQUIRED CONFIG)
  add_subdirectory(bench)
endif()
