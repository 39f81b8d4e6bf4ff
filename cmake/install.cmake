# `cmake --install build [--prefix P]`: the executable, the plotting script `cvsid plot` runs, the
# documentation, and the libraries as an exported CMake package:
#   find_package(cvsid CONFIG REQUIRED)
#   target_link_libraries(app PRIVATE cvsid::core)   # also cvsid::base, ::data, ::results, ::fitting, ::fit_job, ::population_job, ::studies
# Layout (GNUInstallDirs): bin/cvsid, share/cvsid/plot.py, lib/python3.<minor>/dist-packages/cvsid/ (the
# Python package, python/CMakeLists.txt), share/doc/cvsid/, include/cvsid/<folder>/*.hpp,
# lib/libcvsid_*.a, lib/cmake/cvsid/. tests/consumer/ is the project CI builds against it.
include(CMakePackageConfigHelpers)

set(CVSID_EXPORTED_LIBS cvsid_base cvsid_core cvsid_data cvsid_results cvsid_fitting cvsid_fit_job cvsid_population_job cvsid_studies)
set(CVSID_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/cvsid")
foreach(lib IN LISTS CVSID_EXPORTED_LIBS)
  string(REPLACE "cvsid_" "" short "${lib}")
  # Headers are included as "core/...", "data/...": the repository root in the build tree, the
  # include/cvsid directory once installed.
  set_target_properties(${lib} PROPERTIES EXPORT_NAME ${short} INTERFACE_INCLUDE_DIRECTORIES
    "$<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>;$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/cvsid>")
  add_library(cvsid::${short} ALIAS ${lib})
  target_compile_features(${lib} PUBLIC cxx_std_20)  # the public headers are C++20
endforeach()

install(TARGETS cvsid RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS ${CVSID_EXPORTED_LIBS} EXPORT cvsidTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
foreach(dir base core data results fitting studies)
  install(DIRECTORY ${dir}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/cvsid/${dir}
          FILES_MATCHING PATTERN "*.hpp" PATTERN "sets" EXCLUDE PATTERN "examples" EXCLUDE)
endforeach()
install(EXPORT cvsidTargets NAMESPACE cvsid:: DESTINATION ${CVSID_INSTALL_CMAKEDIR})
configure_package_config_file(cmake/cvsidConfig.cmake.in ${PROJECT_BINARY_DIR}/cvsidConfig.cmake
                              INSTALL_DESTINATION ${CVSID_INSTALL_CMAKEDIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/cvsidConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/cvsidConfig.cmake ${PROJECT_BINARY_DIR}/cvsidConfigVersion.cmake
        DESTINATION ${CVSID_INSTALL_CMAKEDIR})

# `cvsid plot` looks for the script at this path relative to its own executable (cli/cmd_plot.cpp);
# the installed copy finds the installed Python package (python/CMakeLists.txt) relative to itself.
file(RELATIVE_PATH cvsid_plot_to_package "${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_DATADIR}/cvsid"
     "${CMAKE_INSTALL_PREFIX}/${CVSID_PYTHON_INSTALL_DIR}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS scripts/plot.py)
file(READ scripts/plot.py cvsid_plot_text)
string(REPLACE "PACKAGE_DIR = \"../python\"" "PACKAGE_DIR = \"${cvsid_plot_to_package}\"" cvsid_plot_text "${cvsid_plot_text}")
file(GENERATE OUTPUT ${PROJECT_BINARY_DIR}/installed/plot.py CONTENT "${cvsid_plot_text}")
install(PROGRAMS ${PROJECT_BINARY_DIR}/installed/plot.py DESTINATION ${CMAKE_INSTALL_DATADIR}/cvsid)
install(FILES README.md LICENSE CHANGELOG.md CITATION.cff DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)
install(DIRECTORY studies/examples/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples)
