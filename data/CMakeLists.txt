# cvsid_data — reading and validating recorded data; see data/README.md.
# No HDF5 and no engine: data/ builds on base/ only (errors, names, formatting, limits, output files).
# FLAC signal files (WFDB formats 508/516/524) are decoded by Debian's libFLAC (libflac-dev).
find_package(PkgConfig REQUIRED)
pkg_check_modules(FLAC REQUIRED IMPORTED_TARGET GLOBAL flac)  # GLOBAL: the tests encode FLAC too
add_library(cvsid_data STATIC
  csv.cpp
  bp_csv.cpp
  cohort.cpp
  protocols.cpp
  abp_beats.cpp
  wfdb.cpp
  wfdb_decode.cpp
  wfdb_import.cpp
  uci_heart.cpp
  instances.cpp  # simulate --batch instances (base/instance_table.hpp)
  output_files.cpp)  # import outputs (base/output_target.hpp)
target_include_directories(cvsid_data PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(cvsid_data PUBLIC cxx_std_20)
target_link_libraries(cvsid_data PUBLIC cvsid_base PRIVATE PkgConfig::FLAC)
