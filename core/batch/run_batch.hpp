// Thread-parallel drivers over many instances (BatchJob, core/batch/rosenbrock.hpp):
//   run_batch  — RODAS4 on SIMD lanes; each thread owns one RosenbrockBatch and pulls the next
//                job from a shared counter whenever one of its lanes frees up.
//   run_cvodes — the per-instance CVODES reference (core/cvodes.hpp), one job at a time per thread.
// Both return one SimOutcome per job (index-aligned) and never throw for a failing instance; the
// jobs' observers are called only from the thread running that job. Results are bitwise the same
// for any thread count (lane arithmetic is lane-wise; CVODES instances are independent).
//
// Why here and header-only: cvsid_core stays free of threads (the layering rule "core/: no threads") —
// no source of the library uses OpenMP and it links no thread runtime. The OpenMP pragmas take
// effect only in the consumer's translation unit (cli, fitting, studies, tests, bench), which
// links OpenMP::OpenMP_CXX; compiled without OpenMP the drivers run on the calling thread.
// The loop lives next to the integrator rather than in cli/ because fitting and studies drive
// the same batches. Thread-safety: the model must be immutable (models are); jobs are read-only.
#pragma once
#include <memory>
#include <stdexcept>
#include <span>
#include <string>
#include <vector>

#include "core/batch/rosenbrock.hpp"
#include "core/cvodes.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"

#if defined(_OPENMP)
#include <omp.h>
#define CVSID_OMP(x) _Pragma(#x)
#else
#define CVSID_OMP(x)
#endif

namespace cvsid::batch {

// True when the including translation unit was compiled with OpenMP (threads > 1 take effect).
constexpr bool parallel_available() {
#if defined(_OPENMP)
  return true;
#else
  return false;
#endif
}

namespace detail {
inline void mark_unfinished(std::vector<SimOutcome>& out, const std::string& why) {
  for (auto& o : out)
    if (o.status == SimStatus::SolverError && o.message.empty()) o.message = why;
}
}  // namespace detail

template <class M>
std::vector<SimOutcome> run_batch(const M& model, std::span<const BatchJob> jobs, const BatchOptions& opt,
                                  int threads = 1, BatchStats* stats = nullptr) {
  opt.validate();
  validate_jobs<M>(jobs);
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
  std::vector<SimOutcome> out(jobs.size());
  for (auto& o : out) o.status = SimStatus::SolverError;  // overwritten when the job finishes
  const long n = static_cast<long>(jobs.size());
  long counter = 0;
  std::string fatal;
  BatchStats total;
  CVSID_OMP(omp parallel num_threads(threads))
  {
    try {
      auto integ = std::make_unique<RosenbrockBatch<M>>(model, opt);
      integ->run(jobs, out, [&] {
        long i;
        CVSID_OMP(omp atomic capture)
        i = counter++;
        return i < n ? i : -1L;
      });
      CVSID_OMP(omp critical(cvsid_batch_stats))
      {
        const BatchStats& s = integ->stats();
        total.iterations += s.iterations;
        total.lane_slots += s.lane_slots;
        total.attempts += s.attempts;
        total.accepted += s.accepted;
        total.rejected += s.rejected;
      }
    } catch (const std::exception& e) {  // exceptions never leave the parallel region
      CVSID_OMP(omp critical(cvsid_batch_fatal))
      if (fatal.empty()) fatal = e.what();
    }
  }
  detail::mark_unfinished(out, "not integrated: " + (fatal.empty() ? std::string("internal error") : fatal));
  if (stats) *stats = total;
  return out;
}

template <class M>
std::vector<SimOutcome> run_cvodes(const M& model, std::span<const BatchJob> jobs, const CvodesOptions& opt,
                                   int threads = 1) {
  opt.validate();
  validate_jobs<M>(jobs);
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
  std::vector<SimOutcome> out(jobs.size());
  const long n = static_cast<long>(jobs.size());
  CVSID_OMP(omp parallel for schedule(dynamic, 1) num_threads(threads))
  for (long i = 0; i < n; ++i) {
    const BatchJob& j = jobs[static_cast<size_t>(i)];
    try {
      Cvodes<M> cv(model, j.params, j.inputs, opt);
      std::vector<double> x0 = j.x0.empty() ? cv.initial_state() : std::vector<double>(j.x0.begin(), j.x0.end());
      out[static_cast<size_t>(i)] = cv.run(j.t0, x0, j.t_end, j.observers);
    } catch (const std::exception& e) {
      out[static_cast<size_t>(i)].status = SimStatus::SolverError;
      out[static_cast<size_t>(i)].message = e.what();
    }
  }
  return out;
}

// The integrator chosen at the edge (cvodes | batch) over `jobs` at one set of tolerances.
template <class M>
std::vector<SimOutcome> run_jobs(const M& model, std::span<const BatchJob> jobs, Integrator integrator, const Tolerances& tol,
                                 int threads = 1) {
  if (integrator == Integrator::lanes) throw std::invalid_argument("run_jobs: the lanes kernel integrates fits only");
  return integrator == Integrator::cvodes ? run_cvodes(model, jobs, CvodesOptions{tol}, threads)
                                          : run_batch(model, jobs, BatchOptions{tol}, threads);
}

// Throws InputError naming the field, value and rule when `integrator` refuses `tol`.
inline void check_tolerances(Integrator integrator, const Tolerances& tol) {
  if (integrator == Integrator::cvodes) CvodesOptions{tol}.validate();
  else BatchOptions{tol}.validate();
}

}  // namespace cvsid::batch
