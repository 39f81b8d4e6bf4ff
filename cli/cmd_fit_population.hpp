// `cvsid fit --population`: a population (mixed-effects) fit of a cohort (fitting/population.hpp),
// written as /population (docs/schema.md, results/population_io.hpp); with --candidates, one
// population fit per candidate free set and the selection table.
#pragma once
#include "cli/commands.hpp"
#include "cli/fit_config.hpp"
#include "cli/mpi_session.hpp"

namespace cvsid::cli {

// Runs the population fit of the resolved settings `a` (a.population or a.candidates set). With
// MPI ranks every rank runs it, each evaluating its share of the patients (fitting/population.hpp);
// rank 0 alone prints progress and writes the file.
void run_fit_population(const FitArgs& a, const Common& common, const MpiSession& mpi);

}  // namespace cvsid::cli
