// The diagnostics of `cvsid fit --population` (--vpc, --vpc-strata, --vpc-bins, --bootstrap,
// --seed): wiring only. The settings are parsed here, the computation is
// fitting/population_diagnostics.hpp, the layout results/population_diagnostics_io.hpp.
#pragma once
#include <string>
#include <vector>

#include "cli/fit_config.hpp"
#include "data/cohort.hpp"
#include "fitting/population.hpp"
#include "results/h5file.hpp"
#include "results/population_diagnostics_io.hpp"

namespace cvsid::cli {

// Refuses bad diagnostics settings (InputError naming the flag, value and rule) before the fit.
void check_diagnostics_args(const FitArgs& a, const data::Cohort& cohort);

struct DiagnosticsRun {
  const std::vector<fitting::PopulationPatient>* patients = nullptr;
  const fitting::PopulationOptions* fit = nullptr;  // the options the result came from
  const fitting::PopulationResult* result = nullptr;
  const data::Cohort* cohort = nullptr;
  std::vector<std::string> covariate_names;  // (C) the covariates eta is plotted against
  std::vector<double> covariates;            // (N, C)
  int threads = 1;
  fitting::PopulationComm* comm = nullptr;   // every rank runs this; rank 0 (lead) writes
  bool lead = true;
  results::File* file = nullptr;             // lead: OUT.part, where bootstrap replicates are checkpointed
  std::string settings_hash;
};

// Goodness of fit and shrinkage always; the VPC and the bootstrap when asked for. On every rank.
results::PopulationDiagnosticsTable run_population_diagnostics(const FitArgs& a, const DiagnosticsRun& run);

}  // namespace cvsid::cli
