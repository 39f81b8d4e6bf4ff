# The Python package `cvsid`: python/cvsid/ (pure Python: readers, plots, the wrappers) and the
# compiled module cvsid._cvsid (target cvsid_python, pybind11) over the C++ libraries.
# Build tree: build/python/cvsid/ holds links to the package's .py files and the module, so
# `PYTHONPATH=build/python /usr/bin/python3 -c "import cvsid"` works after a build.
# Install: <prefix>/${CVSID_PYTHON_INSTALL_DIR}/cvsid, by default lib/python3.<minor>/dist-packages,
# which Debian's python3 has on sys.path for the prefixes /usr and /usr/local.
file(GLOB CVSID_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cvsid/*.py)
set(CVSID_PY_BUILD_DIR ${CMAKE_CURRENT_BINARY_DIR}/cvsid)
file(MAKE_DIRECTORY ${CVSID_PY_BUILD_DIR})
foreach(f IN LISTS CVSID_PY_FILES)
  get_filename_component(n ${f} NAME)
  file(CREATE_LINK ${f} ${CVSID_PY_BUILD_DIR}/${n} SYMBOLIC)
endforeach()

if(DEFINED Python3_VERSION_MINOR)
  set(cvsid_py_default "${CMAKE_INSTALL_LIBDIR}/python3.${Python3_VERSION_MINOR}/dist-packages")
else()
  set(cvsid_py_default "${CMAKE_INSTALL_LIBDIR}/python3/dist-packages")
endif()
set(CVSID_PYTHON_INSTALL_DIR "${cvsid_py_default}" CACHE STRING
    "where cmake --install puts the Python package cvsid, relative to the prefix")
install(FILES ${CVSID_PY_FILES} DESTINATION ${CVSID_PYTHON_INSTALL_DIR}/cvsid)

if(CVSID_PYTHON)
  pybind11_add_module(cvsid_python MODULE src/module.cpp src/simulate.cpp src/fit.cpp src/population.cpp src/study.cpp src/wfdb.cpp)
  set_target_properties(cvsid_python PROPERTIES OUTPUT_NAME _cvsid LIBRARY_OUTPUT_DIRECTORY ${CVSID_PY_BUILD_DIR})
  target_link_libraries(cvsid_python PRIVATE cvsid_core cvsid_data cvsid_results cvsid_fitting cvsid_fit_job cvsid_population_job cvsid_studies
                        cvsid_record_signals
                        OpenMP::OpenMP_CXX)
  target_compile_definitions(cvsid_python PRIVATE CVSID_VERSION="${CVSID_VERSION_STRING}")
  install(TARGETS cvsid_python LIBRARY DESTINATION ${CVSID_PYTHON_INSTALL_DIR}/cvsid)
  if(CVSID_BUILD_TESTS)
    enable_testing()  # this directory is added before the top level enables testing for tests/
    # python/tests (pytest) against the build tree; temp files and matplotlib's cache in the build tree.
    set(work ${PROJECT_BINARY_DIR}/test_out/python)
    file(MAKE_DIRECTORY ${work})
    add_test(NAME python_pytest COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests
             WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    add_test(NAME python_example_fit_cohort
             COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/examples/fit_cohort.py --until 30 --out ${work}/example_fit)
    add_test(NAME python_example_age_sex
             COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/examples/age_sex_sweep.py --short --out ${work}/example_age_sex)
    set_tests_properties(python_pytest python_example_fit_cohort python_example_age_sex PROPERTIES TIMEOUT 900 ENVIRONMENT
      "PYTHONPATH=${CMAKE_CURRENT_BINARY_DIR};CVSID_EXE=$<TARGET_FILE:cvsid>;CVSID_SOURCE_DIR=${PROJECT_SOURCE_DIR};TMPDIR=${work};MPLCONFIGDIR=${work}")
  endif()
endif()
