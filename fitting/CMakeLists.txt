# cvsid_fitting — per-patient weighted least squares (Ceres LM on CVODES sensitivities),
# uncertainty, identifiability, and the cohort runner (threads; MPI in cvsid_fitting_mpi); see fitting/README.md.
find_package(Threads REQUIRED)  # cohort_runner.cpp: std::thread workers
add_library(cvsid_fitting STATIC problem.cpp fit.cpp)
target_include_directories(cvsid_fitting PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cvsid_fitting PUBLIC cvsid_core cvsid_data)
target_link_libraries(cvsid_fitting PRIVATE Ceres::ceres ${NLOPT_LIBRARIES} Eigen3::Eigen Threads::Threads)
target_sources(cvsid_fitting PRIVATE cohort_runner.cpp)  # threads + on-demand hand-out, commits per patient
target_sources(cvsid_fitting PRIVATE warm_start.cpp)     # pilots first, the others from their median
target_sources(cvsid_fitting PRIVATE population.cpp)  # population (mixed-effects) fits, FOCE-I
target_sources(cvsid_fitting PRIVATE population_diagnostics.cpp)  # GOF, shrinkage, VPC, bootstrap of a population fit
target_sources(cvsid_fitting PRIVATE population_scm.cpp)  # stepwise covariate modelling (forward/backward LRT)
if(CVSID_WITH_MPI)  # the MPI work sources of `mpirun cvsid fit` (rank 0 hands out patients, commits results)
  add_library(cvsid_fitting_mpi STATIC cohort_mpi.cpp)
  target_link_libraries(cvsid_fitting_mpi PUBLIC cvsid_fitting PRIVATE MPI::MPI_CXX)
endif()
# The cohort fit of `cvsid fit` and cvsid.fit from typed settings: problems, options, resolved
# configuration, /fit layout, hashes and rows (fitting/fit_job.hpp); writes through cvsid_results.
add_library(cvsid_fit_job STATIC fit_job.cpp)
target_link_libraries(cvsid_fit_job PUBLIC cvsid_fitting cvsid_results PRIVATE tomlplusplus::tomlplusplus)
# The population fit of `cvsid fit --population` and cvsid.fit_population from typed settings:
# the population grammar, configuration, --resume rules, fits, diagnostics and /population
# (fitting/population_job.hpp); covariates and TOML quoting from cvsid_studies.
add_library(cvsid_population_job STATIC population_job.cpp population_predict.cpp)
target_link_libraries(cvsid_population_job PUBLIC cvsid_fit_job cvsid_studies cvsid_results)
