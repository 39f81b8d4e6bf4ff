# cvsid_base — what every other library shares and the engine does not own: the error types
# (error.hpp), enum name tables (names.hpp), number formatting (format.hpp), size and memory
# limits (limits.hpp), the output-file rules (output_target.hpp: flock, fsync, rename), the
# InstanceTable plain table, the TOML config reader (toml_reader.hpp, header-only over toml++:
# its users link tomlplusplus) and the formula compiler (formula.hpp). Depends on nothing of cvsid.
add_library(cvsid_base STATIC formula.cpp)
target_include_directories(cvsid_base PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(cvsid_base PUBLIC cxx_std_20)
