# CVSID_VERSION_STRING: `git describe --tags --dirty` when configured from a git checkout with a
# tag, `<project version>-g<hash>[-dirty]` from a checkout without one (so `cvsid --version` and
# every results file's engine_version name the exact source), else the project version.
# Evaluated at configure time: reconfigure (cmake -S . -B build) to refresh it.
set(CVSID_VERSION_STRING "${PROJECT_VERSION}")
find_package(Git QUIET)
if(GIT_FOUND AND EXISTS "${PROJECT_SOURCE_DIR}/.git")
  execute_process(COMMAND "${GIT_EXECUTABLE}" describe --tags --dirty
                  WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}"
                  OUTPUT_VARIABLE _cvsid_describe OUTPUT_STRIP_TRAILING_WHITESPACE
                  RESULT_VARIABLE _cvsid_describe_rc ERROR_QUIET)
  if(_cvsid_describe_rc EQUAL 0 AND NOT _cvsid_describe STREQUAL "")
    set(CVSID_VERSION_STRING "${_cvsid_describe}")
  else()  # no tag yet: the abbreviated commit hash
    execute_process(COMMAND "${GIT_EXECUTABLE}" describe --always --dirty
                    WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}"
                    OUTPUT_VARIABLE _cvsid_describe OUTPUT_STRIP_TRAILING_WHITESPACE
                    RESULT_VARIABLE _cvsid_describe_rc ERROR_QUIET)
    if(_cvsid_describe_rc EQUAL 0 AND NOT _cvsid_describe STREQUAL "")
      set(CVSID_VERSION_STRING "${PROJECT_VERSION}-g${_cvsid_describe}")
    endif()
  endif()
endif()
message(STATUS "cvsid version: ${CVSID_VERSION_STRING}")
