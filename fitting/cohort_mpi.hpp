// MPI work sources for fitting/cohort_runner.hpp and the rank exchange of population fits (target cvsid_fitting_mpi, built with
// CVSID_WITH_MPI; the other libraries stay MPI-free).
//
// Rank 0 (the lead) owns the list of pending patients and the only output file: it fits
// patients on its own threads like every rank and, between them, answers the other ranks. A
// worker rank asks the lead for one patient index whenever one of its threads is free (on
// demand: a rank with slow patients simply asks less often) and sends each finished result back
// (fitting::serialize: bit-exact). The lead commits every result, so the file, --resume and the
// progress line are those of a single process, whatever the rank count. Only the thread that
// calls run_cohort calls MPI (MPI_THREAD_FUNNELED suffices). MPI must be initialised by the
// caller (cli/mpi_session.hpp).
#pragma once
#include <cstddef>
#include <functional>
#include <memory>
#include <vector>

#include "fitting/cohort_runner.hpp"
#include "fitting/population.hpp"

namespace cvsid::fitting {

// For rank 0 of `ranks`: hands out `pending` in order, commit(i, r) for every result (its own
// and the other ranks'); serve() is true until every other rank has said it is done.
std::unique_ptr<WorkSource> make_mpi_lead(std::vector<std::size_t> pending,
                                          std::function<void(std::size_t, FitResult&&)> commit, int ranks);
// For ranks 1..ranks-1.
std::unique_ptr<WorkSource> make_mpi_worker();
// Rank 0's v to every rank (all ranks call it, with v of the same size): what the lead alone
// knows between two phases of a run, e.g. the start from the pilots (fitting/warm_start.hpp).
void broadcast_from_lead(std::vector<double>& v);
// The processes of MPI_COMM_WORLD for a population fit (fitting/population.hpp): inside each
// pass the ranks take patients on demand from rank 0 (make_mpi_lead / make_mpi_worker), then
// every rank gets every patient's state.
std::unique_ptr<PopulationComm> make_mpi_population_comm();

}  // namespace cvsid::fitting
