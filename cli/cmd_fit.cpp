// `cvsid fit`: per-patient identification of a cohort (fitting/fit.hpp), written as /fit
// (docs/schema.md, results/fit_io.hpp). Wiring only: settings (flags, --config: cli/fit_config.hpp)
// parsed into the shared fit job (fitting/fit_job.hpp: problems, configuration, layout, hashes,
// rows), --resume's checks, MPI ranks and signals.
//
// Output: the run writes OUT.part and commits each patient as soon as it is fitted; at the end
// it writes /fit/message and renames OUT.part onto OUT. --resume reopens OUT.part after checking
// that the settings (the resolved configuration), the manifest and every data file are those
// that wrote it, and fits only the patients not committed yet. SIGINT/SIGTERM: the committed
// patients stay in OUT.part; the process ends at once with 130/143 and says how to resume.
//
// MPI (built with CVSID_WITH_MPI, launched by mpirun/srun): rank 0 hands out patients on demand
// and writes the one output file (fitting/cohort_mpi.hpp); results and file are those of a
// single process, for any rank or thread count.
#include <atomic>
#include <cmath>
#include <signal.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <sstream>

#include "cli/cmd_fit_population.hpp"
#include "cli/commands.hpp"
#include "cli/fit_config.hpp"
#include "cli/mpi_session.hpp"
#include "cli/signals.hpp"
#include "base/error.hpp"
#include "data/cohort.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit_job.hpp"
#include "fitting/warm_start.hpp"
#include "results/fit_io.hpp"
#include "results/output_file.hpp"
#ifdef CVSID_HAVE_MPI
#include "fitting/cohort_mpi.hpp"
#endif

namespace cvsid::cli {

namespace {

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string item; std::getline(ss, item, sep);)
    if (!item.empty()) out.push_back(item);
  return out;
}

double number(const std::string& s, const std::string& what) {
  size_t used = 0;
  double v = NAN;
  try { v = std::stod(s, &used); } catch (const std::exception&) { used = 0; }
  if (used != s.size() || !std::isfinite(v)) throw InputError(what + ": '" + s + "' is not a number");
  return v;
}

// The flags as typed settings of the shared fit job (fitting/fit_job.hpp).
fitting::FitSettings settings(const FitArgs& a, ModelKind model) {
  fitting::FitSettings s;
  s.model = model;
  s.cohort = a.cohort;
  s.free = split(a.free, ',');
  s.sets = a.sets;
  s.parameter_set = a.parameter_set;
  for (const auto& b : a.bounds) {  // NAME=LOW:HIGH
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError("--bounds " + b + ": expected NAME=LOW:HIGH");
    const double low = number(b.substr(eq + 1, colon - eq - 1), "--bounds " + b), high = number(b.substr(colon + 1), "--bounds " + b);
    if (const std::string why = fitting::bounds_violation(low, high); !why.empty())
      throw InputError("--bounds " + b + ": " + why);
    s.bounds.push_back({b.substr(0, eq), {low, high}});
  }
  s.site = a.site;
  s.multistart = a.multistart, s.max_iterations = a.max_iterations;
  s.global = a.global, s.profile = a.profile;
  s.sigma = a.sigma, s.until = a.until;
  s.integrator = a.integrator;
  s.rtol = a.rtol, s.atol = a.atol, s.envelope_tol = a.envelope_tol;
  s.sens_errcon = a.sens_errcon, s.trial_runs = a.trial_runs;
  s.function_tolerance = a.function_tolerance, s.parameter_tolerance = a.parameter_tolerance;
  s.warm_pilots = a.warm_pilots;
  return s;
}

void run(const FitArgs& a, ModelKind model, const Common& common, const MpiSession& mpi) {
  const bool lead = mpi.rank() == 0;
  fitting::FitJob fit(settings(a, model), {}, fitting::SettingNames::flags);
  const std::string& config = fit.config();
  const results::FitLayout& layout = fit.layout();
  const auto& pts = fit.cohort().patients;
  const size_t N = fit.size();

  // The output (rank 0 only): a fresh OUT.part, or the one --resume continues. results::Output
  // locks OUT, refuses an OUT that is one of the inputs or (without --force) not a fit results
  // file, and renames OUT.part onto OUT when the fit completes.
  std::optional<results::Output> output;
  std::string part = results::part_path(a.out);
  std::vector<std::int64_t> status(N, -1);
  std::optional<results::File> file;
  bool complete = false;  // --resume found OUT complete
  if (lead) {
    output.emplace(fit.output_spec(a.out, a.force, a.config));
    part = output->temp();
    // Readers (h5py, `cvsid plot`) may open OUT.part while this run writes it: HDF5 1.10 would
    // otherwise hold an exclusive lock on it until the end. Crash safety does not rest on the
    // lock (results/fit_io.hpp: commit markers); a user's explicit setting is kept.
    setenv("HDF5_USE_FILE_LOCKING", "FALSE", 0);
    auto refuse_if_other = [&](const results::File& f) {
      const std::string diff = config_differences(f.read_root_info().config, config);
      if (!diff.empty())
        throw InputError(f.path() + ": --resume: settings differ from the file's: " + diff +
                         " (rerun without --resume to start over)");
      if (f.read_strings("/fit/patient_id") != layout.patient_id)
        throw InputError(f.path() + ": --resume: the manifest " + a.cohort + " lists other patients than the file");
      const std::vector<std::string> old = results::read_fit_data_hash(f);
      for (size_t i = 0; i < N && i < old.size(); ++i)
        if (old[i] != layout.data_hash[i])
          throw InputError(f.path() + ": --resume: the data files of patient " + pts[i].id + " changed (file: " + old[i] +
                           ", now: " + layout.data_hash[i] + ")");
      if (f.read_attr_string("/fit", "settings_hash") != layout.settings_hash)
        throw InputError(f.path() + ": --resume: the manifest " + a.cohort + " changed since the file was written");
    };
    // A .part that a run killed (or failed on a full disk) while creating it holds no patient:
    // --resume starts over instead of refusing for ever (a Slurm script always passes it).
    std::string unusable;
    if (a.resume && output->has_part()) {
      try {
        file = output->resume();
        if (!file->exists("/fit/status")) unusable = "it holds no /fit table yet: the run stopped while creating it";
      } catch (const InputError& e) {
        unusable = e.what();
      }
      if (!unusable.empty()) {
        file.reset();
        std::fprintf(stderr, "cvsid fit: --resume: %s cannot be continued (%s): starting the fit anew\n", part.c_str(),
                     unusable.c_str());
      }
    }
    if (file) {
      refuse_if_other(*file);
      status = results::read_fit_status(*file, layout);
    } else if (!unusable.empty()) {
      file.emplace(fit.create_output(*output, CVSID_VERSION, common.command_line));
    } else {
      if (a.resume && std::filesystem::exists(output->target())) {
        const results::File done = results::File::open(output->target(), results::Mode::ReadOnly);
        refuse_if_other(done);
        std::fprintf(stderr, "cvsid fit: --resume: %s is complete, nothing to do\n", a.out.c_str());
        complete = true;  // no work: the runner below tells the other MPI ranks so
        status.assign(N, 0);
      } else {
        if (a.resume) std::fprintf(stderr, "cvsid fit: --resume: no %s yet, starting the fit\n", part.c_str());
        else if (std::filesystem::exists(part))
          std::fprintf(stderr, "cvsid fit: replacing %s of an earlier run (--resume would continue it)\n", part.c_str());
        file.emplace(fit.create_output(*output, CVSID_VERSION, common.command_line));
      }
    }
  }
  std::vector<size_t> pending;
  for (size_t i = 0; i < N; ++i)
    if (status[i] < 0) pending.push_back(i);
  const size_t already = N - pending.size();

  const int threads = a.threads > 0 ? a.threads : common.threads;
  if (lead && !complete)
    std::fprintf(stderr, "cvsid fit: %zu patients, model %s, free %s, %d thread(s)%s%s\n", N, a.model.c_str(),
                 a.free.c_str(), threads, mpi.size() > 1 ? (" x " + std::to_string(mpi.size()) + " MPI ranks").c_str() : "",
                 a.resume ? (", resuming: " + std::to_string(already) + " done").c_str() : "");
  fitting::Progress progress("cvsid fit", N, already);
  size_t ok = 0, failed = 0;
  auto commit = [&](size_t i, fitting::FitResult&& r) {
    const auto st = static_cast<std::int64_t>(r.summary.status);
    fit.commit(*file, i, std::move(r));
    status[i] = st;
    progress.done_one();
  };
  // --warm-start pilot:K: the pilots (patients 0..K-1, from the given start) in a first phase, the
  // others from the pilots' median in a second (fitting/warm_start.hpp); without it, one phase.
  const std::vector<std::vector<size_t>> phases = fitting::pilot_phases(pending, a.warm_pilots);

  std::optional<SignalGuard> on_signal(std::in_place);  // stop mode: the runner finishes and commits, then we exit
  fitting::CohortOutcome outcome;
  for (size_t phase = 0; phase < phases.size(); ++phase) {
    if (phase == 1) {  // the pilots are committed (now or by the run --resume continues)
      std::vector<double> p_rest = fit.start();
      if (lead && file) {
        const auto st = results::read_fit_status(*file, layout);
        const auto start = fitting::pilot_start(fit.start(), fit.options().free, file->read_doubles("/fit/estimate").data,
                                                st, a.warm_pilots);
        if (start) p_rest = *start;
        else std::fprintf(stderr, "cvsid fit: --warm-start: no pilot converged; the others start from the given values\n");
      }
#ifdef CVSID_HAVE_MPI
      if (mpi.size() > 1) fitting::broadcast_from_lead(p_rest);
#endif
      fit.set_start_after_pilots(std::move(p_rest));
    }
    std::unique_ptr<fitting::WorkSource> src;
#ifdef CVSID_HAVE_MPI
    if (mpi.size() > 1) src = lead ? fitting::make_mpi_lead(phases[phase], commit, mpi.size()) : fitting::make_mpi_worker();
#endif
    if (!src) src = std::make_unique<fitting::LocalSource>(phases[phase], commit);
    fitting::CohortOutcome o;
    try {
      o = fit.run(*src, threads, on_signal->stop_flag());
    } catch (const std::exception&) {
      // E.g. the disk is full: say where the committed patients are before main reports the error.
      if (lead && file) std::fprintf(stderr, "cvsid fit: the committed patients stay in %s (--resume continues)\n", part.c_str());
      throw;
    }
    outcome.fitted += o.fitted;
    outcome.interrupted = o.interrupted;
    if (o.interrupted) break;
  }
  if (outcome.interrupted) {
    // Workers still run on `fit` (fitting/cohort_runner.hpp): close the file and end the process here.
    const int sig = on_signal->signal(), code = 128 + sig;
    if (lead) {
      file->close();
      size_t committed = 0;
      for (auto s : status) committed += s >= 0;
      std::string again = common.command_line;
      if (again.find(" --resume") == std::string::npos) again += " --resume";
      std::fprintf(stderr,
                   "cvsid fit: interrupted by signal %d: %zu of %zu patients committed in %s; continue with:\n  %s\n",
                   sig, committed, N, part.c_str(), again.c_str());
    }
    std::fflush(stderr);
    output.reset();  // releases OUT.lock (Kind::Incremental: OUT.part stays for --resume)
    if (mpi.active()) mpi.abort(code);
    std::_Exit(code);
  }
  on_signal.reset();
  if (!lead || complete) return;
  results::finish_fit(*file, layout);
  output->commit(*file);
  for (auto s : status)
    ok += s == static_cast<std::int64_t>(FitStatus::Converged), failed += s == static_cast<std::int64_t>(FitStatus::Failed);
  std::fprintf(stderr, "cvsid fit: %zu converged, %zu not converged, %zu failed -> %s\n", ok, N - ok - failed, failed,
               a.out.c_str());
  if (mpi.size() > 1)
    std::fprintf(stderr, "cvsid fit: this run fitted %zu patients on rank 0, %zu on the other ranks\n", outcome.fitted,
                 pending.size() - outcome.fitted);
  // Nothing usable came out (as for a batch or a study): the statuses are written, the exit is not 0.
  if (failed == N)
    throw InputError("all " + std::to_string(N) + " patients failed; each one's reason is in " + a.out + " (/fit/message)");
}

}  // namespace

void add_fit(CLI::App& app, Common& common) {
  auto a = std::make_shared<FitArgs>();
  auto* sub = app.add_subcommand("fit", "fit a model to every patient of a cohort and write /fit");
  sub->add_option("--config", a->config,
                  "fit.toml holding any of these settings (keys: the flag names with '_'; [params], [bounds]; "
                  "fitting/README.md); flags given as well override it");
  sub->add_option("--cohort", a->cohort, "cohort manifest patients.csv (data/README.md)");
  sub->add_option("--model", a->model, "closed-loop (model D) or controller (model C)")
      ->check(CLI::IsMember(std::vector<std::string>{std::string(to_string(ModelKind::ClosedLoop)),
                                                     std::string(to_string(ModelKind::Controller))}));
  sub->add_option("--free", a->free, "comma-separated docs/model.md names of the fitted parameters, e.g. K2,T1,T2");
  sub->add_option("--site", a->site, "measurement site ao or sa (default: the manifest's site column)")
      ->check(CLI::IsMember({"ao", "sa"}));
  sub->add_option("--multistart", a->multistart, "N Latin-hypercube starts in the log bounds, each polished (default 1)")
      ->check(CLI::Range(1, 100000));
  sub->add_flag("--global", a->global, "NLopt DIRECT-L global search before the Ceres polish");
  sub->add_flag("--profile", a->profile, "profile likelihood of each free parameter (identifiability)");
  sub->add_option("--set", a->sets, "NAME=VALUE: fix a docs/model.md parameter (repeatable); also the start of free ones");
  sub->add_option("--parameter-set", a->parameter_set,
                  "named defaults --set starts from (docs/model.md \"Parameter sets\"): default or legacy-exercise");
  sub->add_option("--bounds", a->bounds, "NAME=LOW:HIGH bounds of a free parameter (default default/10:default*10)");
  sub->add_option("--sigma", a->sigma, "noise sd in mmHg for patients without sigma_mmHg (default: from the residuals)")
      ->check(number_rule(limits::fit_sigma_violation));
  add_choice(sub, "--integrator", a->integrator,
             "lanes (default for closed-loop): the fit kernel, readings and their derivatives from one SIMD "
             "pass (fitting/README.md); envelope: the same kernel integrating a few beats exactly and stepping "
             "over the smooth stretches along the beats' envelope (core/batch/README.md); cvodes: CVODES forward "
             "sensitivities, the reference path",
             {Integrator::lanes, Integrator::envelope, Integrator::cvodes});
  sub->add_option("--envelope-tol", a->envelope_tol,
                  "--integrator envelope: extrapolation error allowed per jump in ml, ml/s, mmHg (default 0.002)")
      ->check(number_rule(finite_violation));
  sub->add_option("--rtol", a->rtol, "integrator relative tolerance of the final iterations and covariance (default: lanes 1e-5, cvodes 1e-6)")
      ->check(number_rule(finite_violation));
  sub->add_option("--atol", a->atol, "integrator absolute tolerance in ml, ml/s (default: as --rtol)")
      ->check(number_rule(finite_violation));
  add_choice(sub, "--sens-errcon", a->sens_errcon,
             "--integrator cvodes: whether the sensitivities take part in the integrator's error test "
             "(CVodeSetSensErrCon): on (default): in every run; off: in none; optimum: only in the run at the "
             "optimum that gives the covariance");
  add_choice(sub, "--trial-runs", a->trial_runs,
             "--integrator cvodes: plain (default): trial points without sensitivities, one sensitivity run per "
             "accepted point; sens: every run with sensitivities");
  sub->add_option("--max-iterations", a->max_iterations, "Ceres iterations per start (default 50)");
  sub->add_option("--function-tolerance", a->function_tolerance,
                  "Ceres: stop when the cost changes by less than this fraction; 0 (default): statistical, a change "
                  "below 5e-4 chi-square units");
  sub->add_option("--parameter-tolerance", a->parameter_tolerance,
                  "Ceres: stop when the log-parameter step is below this fraction (default 1e-4)");
  sub->add_option("--until", a->until, "fit only readings up to T_S seconds");
  sub->add_option_function<std::string>(
      "--warm-start", [a](const std::string& v) { a->warm_pilots = parse_warm_start(v, "--warm-start"); },
      "none (default) or pilot[:N]: fit the first N patients (default " + std::to_string(kDefaultPilots) +
          ") from the given start first, then start the others from the median of their converged estimates");
  sub->add_option("--threads", a->threads, "worker threads across patients (default: the global --threads)")
      ->check(CLI::Range(1, 1024));
  sub->add_option("--out", a->out, "output HDF5 file (written as OUT.part until the fit completes)");
  sub->add_flag("--force", a->force, "replace --out even if it is not a fit results file");
  sub->add_flag("--allow-outside-files", a->allow_outside_files,
                "read patient files the manifest names outside its own folder (refused by default: a manifest "
                "must not make the fit read any file of the machine)");
  sub->add_flag("--resume", a->resume,
                "continue an interrupted fit from OUT.part: fit only the patients not committed yet, or (--population) "
                "continue from the last outer iteration; refused if settings, manifest or data files differ");
  sub->add_flag("--population", a->population,
                "population (mixed-effects) fit instead of per-patient fits: --random, --fixed, --covariates, "
                "--candidates; writes /population (fitting/README.md)");
  sub->add_option("--random", a->random, "--population: parameters with log-normal random effects, e.g. K2");
  sub->add_option("--fixed", a->fixed, "--population: parameters shared by every patient (estimated), e.g. k_w,k_v");
  sub->add_option("--covariates", a->covariates,
                  "--population: covariate models of the random parameters' log means, e.g. \"K2: age, sex, thaldur\" "
                  "(age: age - 40, sex: 1 for women, a numeric manifest column: centred at its median unless 0/1, or "
                  "a formula over age, sex_female and the columns); rules separated by ';'");
  sub->add_option("--candidates", a->candidates,
                  "--population: candidate free sets separated by ';', each the --random parameters plus shared ones, "
                  "e.g. \"K2,k_v; K2,k_w; K2,k_w,k_v\", or RANDOM | SHARED to vary the random set too, e.g. "
                  "\"K2 | k_w,k_v; K2,k_w | k_v\": each is fitted, AIC/AICc/BIC and likelihood-ratio tests written");
  sub->add_option("--scm", a->scm,
                  "--population: stepwise covariate modelling over candidate relations, e.g. \"K2: age, sex, thalach; "
                  "k_w: age\" (terms as --covariates, added to it): forward inclusion p < 0.05, backward elimination "
                  "p < 0.01 by likelihood ratio; every step in /population/scm, the final model in /population");
  sub->add_option("--omega", a->omega,
                  "--population: correlations of the random effects: diagonal (default: none), full (every pair), or "
                  "block:K2,k_w;T1,K1 (within each block)");
  sub->add_flag("--laplace-check", a->laplace_check,
                "--population: once the alternation has settled, Newton steps on the Laplace -2LL move its fixed point to "
                "the Laplace minimum (2 model runs per patient and population parameter at least; fitting/README.md)");
  sub->add_option("--predict-from", a->predict_from,
                  "--population: evaluate this cohort at the population values of an earlier fit F.h5 (no refit: modes, "
                  "-2LL, diagnostics, --vpc); the same --random, --fixed, --covariates as that fit");
  sub->add_option("--vpc", a->vpc,
                  "--population: visual predictive check with N replicates simulated from the fitted model (0: none)")
      ->check(CLI::Range(0, 100000));
  sub->add_option("--vpc-strata", a->vpc_strata, "--population: stratify the VPC by a manifest column: sex, site, age or any other column, "
                  "numeric or text (at most 20 distinct values)");
  sub->add_option("--vpc-bins", a->vpc_bins,
                  "--population: VPC bins: reading (the k-th reading of each patient, default) or time:N (N equal-count "
                  "time bins)");
  sub->add_option("--bootstrap", a->bootstrap,
                  "--population: case-resampling bootstrap with B replicates, percentile intervals (0: none)")
      ->check(CLI::Range(0, 100000));
  sub->add_option("--seed", a->seed, "--population: seed of the VPC and bootstrap draws (default 1)")
      ->check(CLI::Range(std::int64_t{0}, INT64_MAX));
  sub->callback([a, sub, &common] {
    std::vector<std::string> given;
    for (const CLI::Option* o : sub->get_options())
      if (o->count() > 0) given.push_back(o->get_name());
    const FitArgs m = a->config.empty() ? *a : merge_fit_args(read_fit_config(a->config), *a, given);
    const bool population = m.population;
    if (!population && (m.vpc > 0 || m.bootstrap > 0 || !m.vpc_strata.empty()))
      throw InputError("--vpc/--vpc-strata/--bootstrap: diagnose population fits; they need --population");
    if (!population && (m.omega != "diagonal" || m.laplace_check))
      throw InputError("--omega/--laplace-check: shape population fits; they need --population");
    // The population path takes the kernel's default tolerances and records no envelope
    // settings: the envelope is offered for per-patient fits only.
    if (population && (m.integrator == Integrator::envelope || !std::isnan(m.envelope_tol)))
      throw InputError("--integrator envelope/--envelope-tol: per-patient fits only (a --population fit integrates every "
                       "beat: --integrator lanes or cvodes)");
    if (!population) {
      // Population settings without --population would be ignored: a silently different fit.
      for (auto [value, flag] : {std::pair{&m.candidates, "--candidates"}, std::pair{&m.random, "--random"},
                                 std::pair{&m.fixed, "--fixed"}, std::pair{&m.covariates, "--covariates"},
                                 std::pair{&m.predict_from, "--predict-from"}, std::pair{&m.scm, "--scm"}})
        if (!value->empty())
          throw InputError(std::string(flag) + ": needs --population (a per-patient fit has no random effects, shared " +
                           "parameters, covariates or candidate sets)");
      for (auto [value, flag] : {std::pair{&m.cohort, "--cohort"}, std::pair{&m.model, "--model"},
                                 std::pair{&m.free, "--free"}, std::pair{&m.out, "--out"}})
        if (value->empty()) throw InputError(std::string(flag) + ": required (on the command line or in --config)");
    }
    if (!m.cohort.empty() && !m.allow_outside_files)
      data::require_files_inside(data::read_cohort(m.cohort), m.cohort, "--allow-outside-files");
    MpiSession mpi;
    try {
      if (population)
        run_fit_population(m, common, mpi);
      else
        run(m, parse_model_kind(m.model, "--model", {ModelKind::ClosedLoop, ModelKind::Controller}), common, mpi);
    } catch (const std::exception& e) {
      if (mpi.size() <= 1) throw;  // main prints it and sets the exit code
      std::fprintf(stderr, "cvsid: error: rank %d: %s\n", mpi.rank(), e.what());
      mpi.abort(dynamic_cast<const InputError*>(&e) ? 2 : 3);
    }
  });
}

}  // namespace cvsid::cli
