# ctest `install_consumer`: installs the build into PREFIX, then configures, builds and runs
# tests/consumer/ (find_package(cvsid) + cvsid::core) against that prefix only.
# Then the installed Python package: `cvsid plot` draws through it, and (with the module built)
# it imports from PREFIX/PYDIR and simulates.
#   cmake -DBUILD=<build dir> -DSRC=<source dir> -DWORK=<scratch dir> -DPYDIR=<package dir, relative>
#         -DWITH_PYTHON=ON|OFF -DPYTHON=<python3> -P consumer_test.cmake
file(REMOVE_RECURSE "${WORK}")
set(prefix "${WORK}/prefix")
macro(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "failed (${rc}): ${ARGN}\n${out}")
  endif()
endmacro()
run("${CMAKE_COMMAND}" --install "${BUILD}" --prefix "${prefix}")
foreach(f bin/cvsid share/cvsid/plot.py share/doc/cvsid/README.md share/doc/cvsid/LICENSE
          share/doc/cvsid/docs/model.md lib/cmake/cvsid/cvsidConfig.cmake include/cvsid/core/models/open_loop.hpp)
  if(NOT EXISTS "${prefix}/${f}")
    message(FATAL_ERROR "cmake --install did not install ${f}")
  endif()
endforeach()
# Twice: a project with C and C++ enabled, and one declared `project(x CXX)` (the package's
# dependency lookups must not need the C language).
foreach(langs "C,CXX" "CXX")
  string(REPLACE "," "_" tag "${langs}")
  run("${CMAKE_COMMAND}" -S "${SRC}/tests/consumer" -B "${WORK}/consumer_${tag}" -DCMAKE_BUILD_TYPE=Release
      "-DCMAKE_PREFIX_PATH=${prefix}" "-DCONSUMER_LANGUAGES=${langs}")
  run("${CMAKE_COMMAND}" --build "${WORK}/consumer_${tag}")
  run("${WORK}/consumer_${tag}/consumer")
  message(STATUS "consumer (${langs}): ${out}")
endforeach()
run("${prefix}/bin/cvsid" --version)
message(STATUS "installed cvsid --version: ${out}")
# The installed `cvsid plot` runs the installed script, not the source tree's: with /bin/echo as
# the interpreter it prints the script path it would run (on a results file the installed
# executable writes, since plot checks its input before starting the script).
run("${prefix}/bin/cvsid" simulate --model open-loop --beats 2 --out "${WORK}/one.h5")
set(ENV{CVSID_PYTHON} /bin/echo)
run("${prefix}/bin/cvsid" plot "${WORK}/one.h5" --out "${WORK}/plots")
string(FIND "${out}" "${prefix}/share/cvsid/plot.py" at)
if(at EQUAL -1)
  message(FATAL_ERROR "installed cvsid plot does not use ${prefix}/share/cvsid/plot.py: ${out}")
endif()
message(STATUS "installed cvsid plot runs ${prefix}/share/cvsid/plot.py")

# The installed script runs the installed package (not the source tree's): a real plot of the file.
unset(ENV{CVSID_PYTHON})
foreach(f __init__.py plot_command.py readers.py plots.py)
  if(NOT EXISTS "${prefix}/${PYDIR}/cvsid/${f}")
    message(FATAL_ERROR "cmake --install did not install ${PYDIR}/cvsid/${f}")
  endif()
endforeach()
set(ENV{MPLCONFIGDIR} "${WORK}")
run("${prefix}/bin/cvsid" plot "${WORK}/one.h5" --out "${WORK}/plots")
if(NOT EXISTS "${WORK}/plots/fig_3_7_systemic_pulmonary.png")
  message(FATAL_ERROR "installed cvsid plot wrote no fig_3_7_systemic_pulmonary.png: ${out}")
endif()
# (Python snippets go through files: a ';' would split a CMake argument.)
file(WRITE "${WORK}/which_plot.py" "import sys\nsys.path.insert(0, '${prefix}/${PYDIR}')\nimport cvsid.plot_command\nprint(cvsid.plot_command.__file__)\n")
run("${PYTHON}" "${WORK}/which_plot.py")
string(FIND "${out}" "${prefix}/${PYDIR}/cvsid/plot_command.py" at)
if(at EQUAL -1)
  message(FATAL_ERROR "the installed package is not the one imported: ${out}")
endif()
if(WITH_PYTHON)
  set(ENV{PYTHONPATH} "${prefix}/${PYDIR}")
  file(WRITE "${WORK}/simulate.py" "import cvsid\ns = cvsid.simulate('open-loop', beats=2)\nassert s.ok and s.beats == 2, s\nprint(cvsid.__file__)\n")
  run("${PYTHON}" "${WORK}/simulate.py")
  string(FIND "${out}" "${prefix}/${PYDIR}/cvsid/__init__.py" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "import cvsid did not load the installed package: ${out}")
  endif()
  message(STATUS "installed Python package: ${out}")
endif()
