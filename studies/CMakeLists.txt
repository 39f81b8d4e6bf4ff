# cvsid_studies — parameter studies over many instances (sampling designs, covariate models,
# controller tuning); drives core/ (and fitting/) and returns plain tables that results/ writes.
# Each study adds its sources and libraries here, one line each.
add_library(cvsid_studies STATIC)
target_include_directories(cvsid_studies PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cvsid_studies PUBLIC cvsid_core cvsid_data)
target_link_libraries(cvsid_studies PRIVATE OpenMP::OpenMP_CXX)
# controller tuning (model C): toml++ config, NLopt COBYLA
target_sources(cvsid_studies PRIVATE tune_config.cpp tune_evaluate.cpp tune_optimise.cpp)
target_include_directories(cvsid_studies PRIVATE ${NLOPT_INCLUDE_DIRS})
target_link_libraries(cvsid_studies PRIVATE ${NLOPT_LIBRARIES} tomlplusplus::tomlplusplus)
# parameter studies (designs, Sobol/Morris, covariate models; `cvsid study`): toml++ config, Boost.Random's
# Joe-Kuo Sobol sequence and Boost.Math's normal quantile (header-only, libboost-dev)
target_sources(cvsid_studies PRIVATE design.cpp sensitivity.cpp covariates.cpp study_config.cpp study.cpp)
# population-fit covariates from the cohort manifest (`cvsid fit --population --covariates`)
target_sources(cvsid_studies PRIVATE population_covariates.cpp)
find_package(Boost 1.74 REQUIRED CONFIG)
target_link_libraries(cvsid_studies PRIVATE Boost::headers)
# the study runner (`cvsid study`: batches committed to the results file, resume, ranks): writes /study
# through results/ (study_io.hpp, output_file.hpp)
target_sources(cvsid_studies PRIVATE study_runner.cpp)
target_link_libraries(cvsid_studies PUBLIC cvsid_results)
