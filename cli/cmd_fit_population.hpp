// `cvsid fit --population`: a population (mixed-effects) fit of a cohort (fitting/population.hpp),
// written as /population (docs/schema.md, results/population_io.hpp); with --candidates, one
// population fit per candidate free set and the selection table.
#pragma once
#include "cli/commands.hpp"
#include "cli/fit_config.hpp"

namespace cvsid::cli {

// Runs the population fit of the resolved settings `a` (a.population or a.candidates set).
void run_fit_population(const FitArgs& a, const Common& common);

}  // namespace cvsid::cli
