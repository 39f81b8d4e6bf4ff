// `cvsid fit --population --predict-from F.h5` (cvsid.fit_population(predict_from=...)): a cohort evaluated at the population values of
// an earlier fit (F.h5's /population: covariate coefficients, shared parameters, Omega, sigma)
// without refitting them. The patients' empirical-Bayes modes, the Laplace -2LL of this cohort at
// those values and every diagnostic (--vpc) follow as for a fit; this is how a model fitted on
// one cohort is checked out of sample on another (fitting/README.md "Predicting another cohort").
//
// It works through the fit's own resume path: the values become a finished checkpoint with every
// eta at 0, from which fitting::fit_population only recomputes the modes and the outputs.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "fitting/fit_job.hpp"  // SettingNames
#include "fitting/population.hpp"
#include "studies/population_covariates.hpp"

namespace cvsid::fitting {

struct PopulationSettings;

// Refuses settings that contradict a prediction (InputError naming the setting as `names` says,
// and the rule): candidates (nothing is selected), scm (it fits models), bootstrap (it refits), laplace check, resume
// (`resume`: the caller asks to continue a stopped run).
void check_predict_settings(const PopulationSettings& s, bool resume, SettingNames names);

// The checkpoint that evaluates `n_patients` patients at the values of `path`. The population
// model of the job must be the file's: the same random parameters, covariate terms (names and
// formulas with their centres: a column centred at another cohort's median is another model) and
// shared parameters, in the same order, else InputError "<path>: --predict-from: ..." naming the
// first difference (`flag` names the setting); `covariates` gives the job's term formulas.
PopulationCheckpoint predict_checkpoint(const std::string& path, const PopulationOptions& job,
                                        const studies::PopulationCovariates& covariates, std::size_t n_patients,
                                        const std::string& flag = "--predict-from");

}  // namespace cvsid::fitting
