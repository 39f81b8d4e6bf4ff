# cvsid_core — the engine: models A–D as pure templated right-hand sides, the integrators
# (per-instance SUNDIALS CVODES; the vectorized multi-instance batch integrator) and observables.
# No I/O, no threads, no HDF5 (errors, names, formatting, limits and output files: base/).
add_library(cvsid_core STATIC
  params.cpp
  sundials.cpp
  options.cpp
  models/open_loop.cpp
)
target_include_directories(cvsid_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cvsid_core PUBLIC cvsid_base SUNDIALS::cvodes SUNDIALS::nvecserial SUNDIALS::sunlinsoldense
  SUNDIALS::sunmatrixdense Eigen3::Eigen)

# Each model / integrator adds its sources here, one line each.
# target_sources(cvsid_core PRIVATE ...)
target_sources(cvsid_core PRIVATE models/baroreflex.cpp)
target_sources(cvsid_core PRIVATE models/closed_loop.cpp)
target_sources(cvsid_core PRIVATE models/parameter_sets.cpp)
target_sources(cvsid_core PRIVATE models/controller.cpp)
target_sources(cvsid_core PRIVATE batch/options.cpp)  # batch integrator (header-only templates + options)
target_sources(cvsid_core PRIVATE batch/envelope.cpp)  # envelope following on the fit kernel
