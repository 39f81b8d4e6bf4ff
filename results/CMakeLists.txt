# cvsid_results — the HDF5 schema writer/reader; see results/README.md and docs/schema.md.
# HDF5 is PRIVATE: public headers use plain C++ types, so users never see HDF5 headers.
# Includes core/ and results/ only (plain types and core's vocabulary): the other libraries' results
# reach it as plain tables (BatchTable, FitRow, StudyAnalysis, TuneTable).
add_library(cvsid_results STATIC h5file.cpp simulation_io.cpp output_file.cpp)
target_link_libraries(cvsid_results PUBLIC cvsid_core)
target_include_directories(cvsid_results PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cvsid_results PRIVATE HDF5::HDF5)
target_sources(cvsid_results PRIVATE tune_io.cpp)  # /tune (cvsid tune)
target_sources(cvsid_results PRIVATE fit_io.cpp)
target_sources(cvsid_results PRIVATE population_io.cpp)  # /population (cvsid fit --population)
target_sources(cvsid_results PRIVATE population_diagnostics_io.cpp)  # /population/diagnostics: VPC, GOF, bootstrap
target_sources(cvsid_results PRIVATE batch_io.cpp)  # /batch (cvsid simulate --batch)
target_sources(cvsid_results PRIVATE study_io.cpp)  # /study (cvsid study)
target_sources(cvsid_results PRIVATE record_io.cpp)  # /record (cvsid import wfdb --signals)
