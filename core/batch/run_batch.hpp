// Thread-parallel drivers over many instances (BatchJob, core/batch/rosenbrock.hpp):
//   run_batch  — RODAS4 on SIMD lanes; each thread owns one RosenbrockBatch and pulls the next
//                job from a shared counter whenever one of its lanes frees up.
//   run_cvodes — the per-instance CVODES reference (core/cvodes.hpp), one job at a time per thread.
//   run_lanes  — the fit kernel (models with held modes: model D), consecutive jobs with the same
//                inputs and span packed into the lanes of one group (see below).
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
#include <utility>
#include <vector>

#include "core/batch/group_rodas.hpp"
#include "core/batch/rosenbrock.hpp"
#include "core/cvodes.hpp"
#include "core/simulation_config.hpp"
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

// The fit kernel (core/batch/group_rodas.hpp) over many instances of a model with held modes
// (model D): consecutive jobs with the same inputs, span and pack_key share one pack of lanes and one step
// and event sequence — each lane still ends an event step on its own zero, so the step count
// hardly grows with the pack (docs/benchmarks.md: 8 model-D instances in one pack cost 1.1 solo
// runs, a fifth of the batch integrator's time). A failing instance retires from its pack with
// its own status and the others go on. Packs are cut in job order, never by thread, so results
// are bitwise the same for any thread count.
// Packs here are of the widest SIMD width (LanesPack), not the fit kernel's 256-bit one: with every
// lane an instance of its own the step is throughput-bound (docs/benchmarks.md: 32 instances of
// model D 16x faster than CVODES on 8 lanes against 11x on 4).
using LanesPack = xsimd::batch<double>;

template <HeldModeModel M>
std::vector<SimOutcome> run_lanes(const M& model, std::span<const BatchJob> jobs, const BatchOptions& opt,
                                  int threads = 1) {
  opt.validate();
  validate_jobs<M>(jobs);
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
  using Kernel = GroupRodas<M, LanesPack>;
  constexpr std::size_t L = Kernel::L;
  std::vector<std::pair<std::size_t, std::size_t>> packs;  // [begin, end) of jobs
  for (std::size_t b = 0; b < jobs.size();) {
    std::size_t e = b + 1;
    while (e < jobs.size() && e - b < L && jobs[e].pack_key == jobs[b].pack_key && jobs[e].inputs == jobs[b].inputs &&
           jobs[e].t0 == jobs[b].t0 && jobs[e].t_end == jobs[b].t_end)
      ++e;
    packs.emplace_back(b, e);
    b = e;
  }
  std::vector<SimOutcome> out(jobs.size());
  const long n = static_cast<long>(packs.size());
  CVSID_OMP(omp parallel num_threads(threads))
  {
    std::unique_ptr<Kernel> kernel;
    CVSID_OMP(omp for schedule(dynamic, 1))
    for (long k = 0; k < n; ++k) {
      const auto [b, e] = packs[static_cast<std::size_t>(k)];
      try {
        if (!kernel) {
          kernel = std::make_unique<Kernel>(model, opt);  // large: keep it off the stack
          kernel->isolate_failures(true);
        }
        std::vector<std::vector<double>> params, starts;
        std::vector<std::vector<Observer*>> observers;
        bool any_start = false;
        for (std::size_t j = b; j < e; ++j) any_start = any_start || !jobs[j].x0.empty();
        for (std::size_t j = b; j < e; ++j) {
          params.emplace_back(jobs[j].params.begin(), jobs[j].params.end());
          observers.emplace_back(jobs[j].observers.begin(), jobs[j].observers.end());
          if (!any_start) continue;
          std::vector<double> x(M::NX);
          if (jobs[j].x0.empty()) model.template initial_state<double>(params.back().data(), x.data());
          else x.assign(jobs[j].x0.begin(), jobs[j].x0.end());
          starts.push_back(std::move(x));
        }
        kernel->run(params, jobs[b].inputs, jobs[b].t0, jobs[b].t_end, observers, starts);
        for (std::size_t j = b; j < e; ++j) out[j] = kernel->lane_outcomes()[j - b];
      } catch (const std::exception& e2) {  // exceptions never leave the parallel region
        for (std::size_t j = b; j < e; ++j) {
          out[j].status = SimStatus::SolverError;
          out[j].message = std::string("not integrated: ") + e2.what();
        }
      }
    }
  }
  return out;
}

// Instances per pack of run_lanes for model M (the SIMD width this build compiled for).
template <HeldModeModel M>
constexpr std::size_t lanes_pack_width() {
  return static_cast<std::size_t>(GroupRodas<M, LanesPack>::L);
}

// The integrator chosen at the edge over `jobs` at one set of tolerances; lanes only for models
// with held modes (InputError otherwise).
template <class M>
std::vector<SimOutcome> run_jobs(const M& model, std::span<const BatchJob> jobs, Integrator integrator, const Tolerances& tol,
                                 int threads = 1) {
  if (integrator == Integrator::lanes) {
    check_lanes_applies(integrator, std::string_view(M::name), "integrator");
    if constexpr (HeldModeModel<M>) return run_lanes(model, jobs, BatchOptions{tol}, threads);
    else throw LibraryError("integrator lanes: model " + std::string(M::name) + " has no held-mode form");
  }
  return integrator == Integrator::cvodes ? run_cvodes(model, jobs, CvodesOptions{tol}, threads)
                                          : run_batch(model, jobs, BatchOptions{tol}, threads);
}

// Throws InputError naming the field, value and rule when `integrator` refuses `tol`.
inline void check_tolerances(Integrator integrator, const Tolerances& tol) {
  if (integrator == Integrator::cvodes) CvodesOptions{tol}.validate();
  else BatchOptions{tol}.validate();
  // Looser lanes steps miss valve events (1 % at rtol 1e-2, readings 1.3 mmHg off: docs/benchmarks.md).
  if (integrator == Integrator::lanes && tol.rtol > 1e-3)
    throw InputError("rtol=" + std::to_string(tol.rtol) + ": the lanes kernel needs rtol <= 1e-3");
}

}  // namespace cvsid::batch
