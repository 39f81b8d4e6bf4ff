# CVSID_VERSION_STRING: `git describe --tags --always --dirty` when configured from a git checkout
# (so `cvsid --version` and every results file's engine_version name the exact source), else the
# project version. Evaluated at configure time: reconfigure (cmake -S . -B build) to refresh it.
set(CVSID_VERSION_STRING "${PROJECT_VERSION}")
find_package(Git QUIET)
if(GIT_FOUND AND EXISTS "${PROJECT_SOURCE_DIR}/.git")
  execute_process(COMMAND "${GIT_EXECUTABLE}" describe --tags --always --dirty
                  WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}"
                  OUTPUT_VARIABLE _cvsid_describe OUTPUT_STRIP_TRAILING_WHITESPACE
                  RESULT_VARIABLE _cvsid_describe_rc ERROR_QUIET)
  if(_cvsid_describe_rc EQUAL 0 AND NOT _cvsid_describe STREQUAL "")
    # Without a tag, describe prints only the abbreviated hash: prefix the project version.
    if(_cvsid_describe MATCHES "^v?[0-9]")
      set(CVSID_VERSION_STRING "${_cvsid_describe}")
    else()
      set(CVSID_VERSION_STRING "${PROJECT_VERSION}-g${_cvsid_describe}")
    endif()
  endif()
endif()
message(STATUS "cvsid version: ${CVSID_VERSION_STRING}")
