# ctest `tree_stands_alone`: fails if any tracked file refers to the sibling data directory of the
# development checkout or builds a path out of the repository from the source directory.
#   cmake -DSRC=<source dir> -DGIT=<git> -P check_tree.cmake
# The patterns are regular expressions, so this file does not match itself.
execute_process(COMMAND "${GIT}" -C "${SRC}" grep -n -I -E
                        "\\.\\./shared|(SOURCE_DIR|source_dir)[})\"]*[ +]*\"?/\\.\\./"
                RESULT_VARIABLE rc OUTPUT_VARIABLE hits ERROR_VARIABLE err)
if(rc EQUAL 0)
  message(FATAL_ERROR "files refer to paths outside the repository:\n${hits}")
elseif(NOT rc EQUAL 1)
  message(FATAL_ERROR "git grep failed (${rc}): ${err}")
endif()
message(STATUS "no tracked file refers to a path outside the repository")
