# ctest `install_consumer`: installs the build into PREFIX, then configures, builds and runs
# tests/consumer/ (find_package(cvsid) + cvsid::core) against that prefix only.
#   cmake -DBUILD=<build dir> -DSRC=<source dir> -DWORK=<scratch dir> -P consumer_test.cmake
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
run("${CMAKE_COMMAND}" -S "${SRC}/tests/consumer" -B "${WORK}/consumer" -DCMAKE_BUILD_TYPE=Release
    "-DCMAKE_PREFIX_PATH=${prefix}")
run("${CMAKE_COMMAND}" --build "${WORK}/consumer")
run("${WORK}/consumer/consumer")
message(STATUS "${out}")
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
