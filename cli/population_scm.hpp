// Stepwise covariate modelling of `cvsid fit --population --scm` (fitting/README.md "Stepwise
// covariate modelling"): wiring only. The candidate relations are parsed here, the search is
// fitting/population_scm.hpp, each model a population fit of cli/cmd_fit_population.cpp, the
// steps /population/scm (results/population_io.hpp).
#pragma once
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "cli/fit_config.hpp"
#include "fitting/population.hpp"
#include "fitting/population_scm.hpp"
#include "results/population_io.hpp"
#include "studies/population_covariates.hpp"

namespace cvsid::cli {

struct ScmSettings {
  std::vector<studies::CovariateRelation> base;        // --covariates: in every model
  std::vector<studies::CovariateRelation> candidates;  // --scm: tested
  fitting::ScmOptions options;
  // The base and every candidate. Read once against the manifest before anything is fitted
  // (the column rules), and its exclusions (empty cells) apply to every model: the -2LLs the
  // search compares must be over the same patients.
  std::string full_text() const;
  // The covariates of the model with the candidates `included`; `with_base` false: those only.
  std::string model_text(const std::vector<std::size_t>& included, bool with_base = true) const;
};

// --scm with --population: InputError for --scm with --candidates, a text that is not
// "PARAM: term, ...", a relation listed twice or already in --covariates. Empty without --scm.
ScmSettings parse_scm(const FitArgs& a);

// The search. fit(text, k) fits the population with covariates `text` as the k-th distinct model
// (0: the base) and returns its result (read at once). lead: prints the steps.
fitting::ScmResult run_scm_search(const ScmSettings& s,
                                  const std::function<const fitting::PopulationResult&(const std::string&, std::size_t)>& fit,
                                  bool lead);

results::PopulationScmTable scm_table(const fitting::ScmResult& r, const ScmSettings& s);

}  // namespace cvsid::cli
