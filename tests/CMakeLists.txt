# One GoogleTest executable per unit; `cvsid_test(NAME LIBS... [LABELS L...])` builds tests/NAME.cpp
# and gives its tests the ctest labels L (`ctest -L reliability` runs the reliability suite).
include(GoogleTest)
function(cvsid_test name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "LABELS")
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${arg_UNPARSED_ARGUMENTS} GTest::gtest_main GTest::gmock)
  add_dependencies(${name} cvsid)  # tests run the executable (CVSID_EXE)
  target_compile_definitions(${name} PRIVATE
    CVSID_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CVSID_BINARY_DIR="${PROJECT_BINARY_DIR}"
    CVSID_EXE="$<TARGET_FILE:cvsid>")
  if(arg_LABELS)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 LABELS "${arg_LABELS}")
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  endif()
endfunction()

# --- core
cvsid_test(test_controller cvsid_core cvsid_results)
cvsid_test(test_baroreflex cvsid_core cvsid_data cvsid_results)
cvsid_test(test_open_loop cvsid_core)
cvsid_test(test_integrator cvsid_core)
cvsid_test(test_vocabulary cvsid_core)
cvsid_test(test_batch cvsid_core cvsid_results OpenMP::OpenMP_CXX)
# --- results
cvsid_test(test_results cvsid_results)
# --- data
cvsid_test(test_data_validation cvsid_data)
cvsid_test(test_data_protocols cvsid_data)
cvsid_test(test_data_wfdb cvsid_data cvsid_results PkgConfig::FLAC)  # results: reads the --signals files
cvsid_test(test_data_uci cvsid_data)
# --- fitting
cvsid_test(test_fitting cvsid_fitting cvsid_results)
cvsid_test(test_fit_kernel cvsid_fitting cvsid_data OpenMP::OpenMP_CXX)
cvsid_test(test_envelope cvsid_fitting cvsid_data cvsid_results)  # envelope following vs full integration (core/batch/envelope.hpp)
cvsid_test(test_exercise cvsid_core cvsid_data)  # docs/model.md "Exercise response on the Bruce test"
cvsid_test(test_population cvsid_fitting cvsid_data cvsid_results)
cvsid_test(test_population_diagnostics cvsid_fitting cvsid_results)  # VPC, CWRES, shrinkage, bootstrap (fitting/population_diagnostics.hpp)
if(CVSID_WITH_MPI)  # mpirun -np 2 cvsid fit --population --vpc --bootstrap vs one process
  target_compile_definitions(test_population_diagnostics PRIVATE CVSID_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
cvsid_test(test_population_covariates cvsid_studies cvsid_fitting cvsid_data cvsid_results)  # studies/population_covariates.hpp
cvsid_test(test_population_predict cvsid_results)  # cvsid fit --population --predict-from (fitting/population_predict.hpp)
cvsid_test(test_population_scm cvsid_fitting cvsid_data cvsid_results)  # fitting/population_scm.hpp, cvsid fit --population --scm
if(CVSID_WITH_MPI)  # mpirun -np 2 cvsid fit --population --scm vs one process
  target_compile_definitions(test_population_scm PRIVATE CVSID_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
cvsid_test(test_population_validation cvsid_fitting cvsid_data)  # model D: correlated K2 and k_w recovered (--omega full)
if(CVSID_WITH_MPI)  # mpirun -np 2 cvsid fit --population vs one process
  target_compile_definitions(test_population PRIVATE CVSID_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
# --- studies
cvsid_test(test_tuning cvsid_studies cvsid_results)
cvsid_test(test_studies cvsid_studies cvsid_results)
add_dependencies(test_studies cvsid)  # runs CVSID_EXE (resume after SIGKILL, threads)
cvsid_test(test_study_runner cvsid_studies cvsid_results)  # studies/study_runner.hpp: resume, ranks
if(CVSID_WITH_MPI)  # mpirun -np 2 cvsid study vs one process
  cvsid_test(test_study_mpi cvsid_results)
  target_compile_definitions(test_study_mpi PRIVATE CVSID_MPIEXEC="${MPIEXEC_EXECUTABLE}")
  add_dependencies(test_study_mpi cvsid)
endif()
# --- cli
cvsid_test(test_cli cvsid_core cvsid_results)
cvsid_test(test_reliability cvsid_results LABELS reliability)  # docs/limits.md, results/README.md: every probe through the executable
cvsid_test(test_reliability_values cvsid_results LABELS reliability)  # docs/limits.md: numeric options, messages, exit codes, signals
cvsid_test(test_reliability_io cvsid_results LABELS reliability)  # docs/limits.md: inputs a config or manifest names, crashes, hangs, --resume after a stop
cvsid_test(test_bad_input_exit cvsid_core)  # base/error.hpp: a bad value in each config and data reader exits 2 with one line
# scripts/test_plot.py (Debian's python3 with h5py + matplotlib); temp files and matplotlib's cache in the build tree.
file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/test_out/plot_script)
add_test(NAME plot_script COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/test_plot.py)
set_tests_properties(plot_script PROPERTIES TIMEOUT 300 ENVIRONMENT
  "TMPDIR=${PROJECT_BINARY_DIR}/test_out/plot_script;MPLCONFIGDIR=${PROJECT_BINARY_DIR}/test_out/plot_script")
# --- the repository stands on its own (tests/check_tree.cmake), the docs' commands parse and their
# `ctest -R` citations match tests (tests/check_docs.py), the install and exported package work
# for an outside project (tests/consumer_test.cmake builds tests/consumer/ against an install).
find_package(Git REQUIRED)
add_test(NAME tree_stands_alone COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DGIT=${GIT_EXECUTABLE}
  -P ${PROJECT_SOURCE_DIR}/tests/check_tree.cmake)
add_test(NAME docs_commands COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/check_docs.py ${PROJECT_SOURCE_DIR}
  $<TARGET_FILE:cvsid> ${CMAKE_CTEST_COMMAND} ${PROJECT_BINARY_DIR})
add_test(NAME install_consumer COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DSRC=${PROJECT_SOURCE_DIR}
  -DWORK=${PROJECT_BINARY_DIR}/test_out/install_consumer -DPYDIR=${CVSID_PYTHON_INSTALL_DIR} -DWITH_PYTHON=${CVSID_PYTHON}
  -DPYTHON=${Python3_EXECUTABLE} -P ${PROJECT_SOURCE_DIR}/tests/consumer_test.cmake)
set_tests_properties(docs_commands install_consumer PROPERTIES TIMEOUT 600)
# --- cohort fits at scale (runner, per-patient commits, resume, config, MPI)
cvsid_test(test_fit_scale cvsid_fit_job)
if(CVSID_WITH_MPI)  # mpirun -np 2 cvsid fit vs one process
  target_compile_definitions(test_fit_scale PRIVATE CVSID_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
