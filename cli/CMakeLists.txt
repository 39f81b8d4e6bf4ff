# cvsid — the command-line executable: argument parsing and wiring only (cli/commands.hpp).
add_executable(cvsid main.cpp cmd_simulate.cpp cmd_plot.cpp)
target_link_libraries(cvsid PRIVATE cvsid_core cvsid_results CLI11::CLI11)
target_compile_definitions(cvsid PRIVATE CVSID_VERSION="${CVSID_VERSION_STRING}" CVSID_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# Each further subcommand adds its source and libraries here, one line each:
# target_sources(cvsid PRIVATE cmd_<name>.cpp)
# target_link_libraries(cvsid PRIVATE cvsid_<lib>)
target_sources(cvsid PRIVATE cmd_baroreflex.cpp)
target_sources(cvsid PRIVATE cmd_fit.cpp fit_config.cpp)  # fit_config: flags + fit.toml (studies/toml_reader.hpp)
target_sources(cvsid PRIVATE cmd_fit_population.cpp)  # cvsid fit --population
target_sources(cvsid PRIVATE population_diagnostics.cpp)  # --vpc, --bootstrap, GOF of cvsid fit --population
target_sources(cvsid PRIVATE population_scm.cpp)  # --scm: stepwise covariate modelling of cvsid fit --population
target_link_libraries(cvsid PRIVATE tomlplusplus::tomlplusplus)
target_link_libraries(cvsid PRIVATE cvsid_fitting cvsid_fit_job)  # cmd_fit.cpp: the shared fit job (fitting/fit_job.hpp)
target_link_libraries(cvsid PRIVATE cvsid_data)
target_sources(cvsid PRIVATE cmd_simulate_controller.cpp cmd_tune.cpp)
target_link_libraries(cvsid PRIVATE cvsid_studies)
target_sources(cvsid PRIVATE cmd_import.cpp)
# import wfdb --signals and cvsid.read_wfdb: a record as results/record_io.hpp's table (data -> results)
add_library(cvsid_record_signals STATIC wfdb_signals.cpp)
target_link_libraries(cvsid_record_signals PUBLIC cvsid_data cvsid_results)
target_link_libraries(cvsid PRIVATE cvsid_record_signals)
target_sources(cvsid PRIVATE cmd_simulate_batch.cpp)  # simulate --batch (core/batch)
target_link_libraries(cvsid PRIVATE OpenMP::OpenMP_CXX)  # core/batch/run_batch.hpp: threads over instances
target_sources(cvsid PRIVATE cmd_study.cpp)
if(CVSID_WITH_MPI)  # cmd_study.cpp: `mpirun -np N cvsid study` (per-rank files merged by rank 0)
  target_link_libraries(cvsid PRIVATE MPI::MPI_CXX)
  target_compile_definitions(cvsid PRIVATE CVSID_HAVE_MPI)
  target_link_libraries(cvsid PRIVATE cvsid_fitting_mpi)  # cmd_fit.cpp: rank 0 hands out patients
endif()
# Installed layout: `cvsid plot` finds scripts/plot.py at this path relative to the executable.
file(RELATIVE_PATH CVSID_PLOT_FROM_BIN "${CMAKE_INSTALL_FULL_BINDIR}" "${CMAKE_INSTALL_FULL_DATADIR}/cvsid/plot.py")
target_compile_definitions(cvsid PRIVATE CVSID_PLOT_FROM_BIN="${CVSID_PLOT_FROM_BIN}")
