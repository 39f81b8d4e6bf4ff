# ctest `tree_stands_alone`: fails if any file of the source tree refers to the sibling data
# directory of the development checkout or builds a path out of the repository from the source
# directory. A git checkout is searched with `git grep` (tracked files); a tree without .git
# (an unpacked release) file by file, skipping build directories.
#   cmake -DSRC=<source dir> -DGIT=<git> -P check_tree.cmake
# The pattern is a regular expression, so this file does not match itself.
set(pattern "\\.\\./shared|(SOURCE_DIR|source_dir)[})\"]*[ +]*\"?/\\.\\./")
if(EXISTS "${SRC}/.git")
  execute_process(COMMAND "${GIT}" -C "${SRC}" grep -n -I -E "${pattern}"
                  RESULT_VARIABLE rc OUTPUT_VARIABLE hits ERROR_VARIABLE err)
  if(NOT rc EQUAL 0 AND NOT rc EQUAL 1)
    message(FATAL_ERROR "git grep failed (${rc}): ${err}")
  endif()
else()
  set(hits "")
  file(GLOB_RECURSE files LIST_DIRECTORIES false RELATIVE "${SRC}" "${SRC}/*")
  foreach(f IN LISTS files)
    if(f MATCHES "^(build[^/]*|out)/" OR f MATCHES "\\.(png|h5|dat|data)$")
      continue()
    endif()
    file(STRINGS "${SRC}/${f}" lines REGEX "${pattern}")
    foreach(l IN LISTS lines)
      string(APPEND hits "${f}: ${l}\n")
    endforeach()
  endforeach()
endif()
if(NOT hits STREQUAL "")
  message(FATAL_ERROR "files refer to paths outside the repository:\n${hits}")
endif()
message(STATUS "no file of the source tree refers to a path outside the repository")
