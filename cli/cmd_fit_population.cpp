// `cvsid fit --population`: wiring only. The flags (or fit.toml, cli/fit_config.hpp) are parsed
// into the population job's settings (fitting/population_job.hpp), which holds the population
// grammar, the configuration, the --resume rules, the candidates' fits, the diagnostics and the
// file; here: the output's lock and signal handling, threads and MPI ranks, and progress on stderr.
#include "cli/cmd_fit_population.hpp"

#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>

#include "cli/fit_config.hpp"
#include "cli/signals.hpp"
#include "base/error.hpp"
#include "fitting/population_job.hpp"
#include "results/output_file.hpp"
#ifdef CVSID_HAVE_MPI
#include "fitting/cohort_mpi.hpp"
#endif

namespace cvsid::cli {

namespace {

// The flags as the population job's typed settings. --bounds NAME=LOW:HIGH is split here; the
// job checks the name and the range.
fitting::PopulationSettings population_settings(const FitArgs& a) {
  fitting::PopulationSettings s;
  s.model = a.model.empty() ? ModelKind::ClosedLoop
                            : parse_model_kind(a.model, "--model", {ModelKind::ClosedLoop, ModelKind::Controller});
  s.cohort = a.cohort;
  s.random = a.random, s.fixed = a.fixed, s.covariates = a.covariates, s.candidates = a.candidates, s.scm = a.scm;
  s.omega = a.omega, s.laplace_check = a.laplace_check, s.predict_from = a.predict_from;
  s.sets = a.sets, s.parameter_set = a.parameter_set;
  for (const auto& b : a.bounds) {
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError("--bounds " + b + ": expected NAME=LOW:HIGH");
    double lo = NAN, hi = NAN;
    try {
      lo = std::stod(b.substr(eq + 1, colon - eq - 1)), hi = std::stod(b.substr(colon + 1));
    } catch (const std::exception&) {
    }
    s.bounds.push_back({b.substr(0, eq), {lo, hi}});
  }
  s.site = a.site, s.sigma = a.sigma, s.until = a.until;
  s.integrator = a.integrator, s.rtol = a.rtol, s.atol = a.atol;
  s.vpc = a.vpc, s.bootstrap = a.bootstrap, s.vpc_strata = a.vpc_strata, s.vpc_bins = a.vpc_bins, s.seed = a.seed;
  return s;
}

void log_line(const std::string& s) { std::fprintf(stderr, "cvsid fit --population: %s\n", s.c_str()); }

}  // namespace

void run_fit_population(const FitArgs& a, const Common& common, const MpiSession& mpi) {
  const bool lead = mpi.rank() == 0;
  if (a.out.empty()) throw InputError("--out: required with --population (on the command line or in --config)");
  if (!a.population) throw InputError("--candidates: needs --population (the candidates are fitted as populations)");
  if (!a.free.empty()) throw InputError("--free " + a.free + ": not used with --population (use --random and --fixed)");
  if (a.multistart != 1 || a.global || a.profile)
    throw InputError("--multistart/--global/--profile: apply to per-patient fits, not to --population");
  const fitting::PopulationJob job(population_settings(a), fitting::SettingNames::flags);

  // The output (rank 0 only): a fresh OUT.part, or the one --resume continues.
  std::optional<results::Output> output;
  std::optional<SignalGuard> on_signal;  // after the lock: a signal leaves OUT.part and says how to resume
  std::optional<results::File> file;
  bool complete = false;  // --resume found OUT (or OUT.part) finished: nothing to fit on any rank
  if (lead) {
    output.emplace(job.output_spec(a.out, a.force, a.config));  // locks and checks --out before the (long) fit
    on_signal.emplace(resume_on_signal("cvsid fit --population", a.out, common.command_line));
    file = job.open(*output, a.resume, CVSID_VERSION, common.command_line, log_line);
    complete = !file;
  }
#ifdef CVSID_HAVE_MPI
  if (mpi.size() > 1) {  // the other ranks learn whether there is anything to do
    std::vector<double> flag{complete ? 1.0 : 0.0};
    fitting::broadcast_from_lead(flag);
    complete = flag[0] != 0;
  }
#endif
  if (complete) return;

  fitting::PopulationRun run;
  run.threads = a.threads > 0 ? a.threads : common.threads;
  run.ranks = mpi.size();
  run.lead = lead;
  if (lead) run.log = log_line;
  std::unique_ptr<fitting::PopulationComm> comm;
#ifdef CVSID_HAVE_MPI
  if (mpi.size() > 1) comm = fitting::make_mpi_population_comm();
#endif
  run.comm = comm.get();
  job.run(run, lead ? &*output : nullptr, lead ? &*file : nullptr);
}

}  // namespace cvsid::cli
