// `cvsid fit`: per-patient identification of a cohort (fitting/fit.hpp), written as /fit
// (docs/schema.md, results/fit_io.hpp). Wiring only: settings (flags, --config: cli/fit_config.hpp),
// the manifest, the output file, the cohort runner (fitting/cohort_runner.hpp), MPI ranks.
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
#include <charconv>
#include <cmath>
#include <signal.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include "cli/cmd_fit_population.hpp"
#include "cli/commands.hpp"
#include "cli/fit_config.hpp"
#include "cli/mpi_session.hpp"
#include "core/format.hpp"
#include "core/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "data/cohort.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit.hpp"
#include "cli/fit_row.hpp"
#include "results/fit_io.hpp"
#include "results/output_file.hpp"
#include "studies/toml_reader.hpp"
#ifdef CVSID_HAVE_MPI
#include "fitting/cohort_mpi.hpp"
#endif

namespace cvsid::cli {

namespace {

std::atomic<bool> g_stop{false};
volatile std::sig_atomic_t g_signal = 0;
extern "C" void on_signal(int sig) {
  g_signal = sig;
  g_stop.store(true);
}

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

// FNV-1a 64 of a file's bytes as 16 hex digits, "missing" if it cannot be read: detects a data
// file changed between a run and its --resume (not a defence against deliberate collisions).
std::string content_hash(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) return "missing";
  std::uint64_t h = 1469598103934665603ull;
  char buf[1 << 16];
  while (in) {
    in.read(buf, sizeof buf);
    for (std::streamsize k = 0; k < in.gcount(); ++k) h = (h ^ static_cast<unsigned char>(buf[k])) * 1099511628211ull;
  }
  char s[17];
  std::snprintf(s, sizeof s, "%016llx", static_cast<unsigned long long>(h));
  return s;
}
std::string text_hash(const std::string& text) {
  std::uint64_t h = 1469598103934665603ull;
  for (char c : text) h = (h ^ static_cast<unsigned char>(c)) * 1099511628211ull;
  char s[17];
  std::snprintf(s, sizeof s, "%016llx", static_cast<unsigned long long>(h));
  return s;
}

void run(const FitArgs& a, ModelKind model, std::span<const ParamInfo> table, const Common& common, const MpiSession& mpi) {
  const bool controller = model == ModelKind::Controller;
  const bool lead = mpi.rank() == 0;
  // Free parameters: every unknown name is reported at once, with the model's names.
  fitting::FitOptions fo;
  std::vector<std::string> names = split(a.free, ','), unknown;
  for (const auto& n : names) {
    const int i = find_param(table, n);
    if (i < 0) unknown.push_back(n);
    else fo.free.push_back(i);
  }
  if (!unknown.empty()) {
    std::string u;
    for (const auto& n : unknown) u += (u.empty() ? "" : ",") + n;
    throw InputError("--free " + a.free + ": unknown parameter(s) " + u + " for model " + a.model + " (known: " +
                     param_names(table) + ")");
  }
  std::vector<double> p0 = default_params(table);
  apply_assignments(table, a.sets, p0, a.model);
  // --bounds NAME=LO:HI replaces [default/10, default*10] for that free parameter.
  for (int i : fo.free)
    fo.lower.push_back(table[i].value / fitting::kDefaultBoundFactor), fo.upper.push_back(table[i].value * fitting::kDefaultBoundFactor);
  for (const auto& b : a.bounds) {
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError("--bounds " + b + ": expected NAME=LOW:HIGH");
    const std::string n = b.substr(0, eq);
    size_t k = 0;
    while (k < fo.free.size() && n != table[fo.free[k]].name) ++k;
    if (k == fo.free.size()) throw InputError("--bounds " + b + ": " + n + " is not a free parameter (--free " + a.free + ")");
    fo.lower[k] = number(b.substr(eq + 1, colon - eq - 1), "--bounds " + b);
    fo.upper[k] = number(b.substr(colon + 1), "--bounds " + b);
  }
  fo.sigma = a.sigma;
  fo.multistart = a.multistart;
  fo.global = a.global;
  fo.profile = a.profile;
  fo.max_iterations = a.max_iterations;
  fo.function_tolerance = a.function_tolerance;
  fo.parameter_tolerance = a.parameter_tolerance;
  fo.sens_errcon = a.sens_errcon == "on"    ? fitting::SensErrcon::on
                   : a.sens_errcon == "off" ? fitting::SensErrcon::off
                                            : fitting::SensErrcon::at_optimum;
  fo.trial_runs = a.trial_runs == "sens" ? fitting::TrialRuns::with_sensitivities : fitting::TrialRuns::plain;
  fo.validate(static_cast<int>(table.size()));
  for (size_t k = 0; k < fo.free.size(); ++k)
    if (!(p0[fo.free[k]] >= fo.lower[k] && p0[fo.free[k]] <= fo.upper[k]))
      throw InputError(std::string(table[fo.free[k]].name) + "=" + std::to_string(p0[fo.free[k]]) +
                       ": start outside its bounds");
  if (!a.site.empty() && a.site != "ao" && a.site != "sa") throw InputError("--site " + a.site + ": must be ao or sa");
  if (!(a.until > 0)) throw InputError("--until: must be > 0 s");
  // The fit kernel (lanes) is model D's default; model C always runs on CVODES.
  const Integrator integrator = a.integrator.value_or(controller ? Integrator::cvodes : Integrator::lanes);
  if (controller && integrator == Integrator::lanes)
    throw InputError("--integrator lanes: applies to --model closed-loop only (model C is fitted with cvodes)");
  if (integrator == Integrator::lanes && (a.sens_errcon != "on" || a.trial_runs != "plain"))
    throw InputError("--sens-errcon/--trial-runs: apply to --integrator cvodes only (the lanes kernel's derivatives "
                     "come with every run)");
  // Default tolerances per integrator: the lanes kernel meets the accuracy CVODES needs 1e-6 for
  // at 1e-5 (readings within 2e-3 mmHg of rtol 1e-10, Jacobian within 4e-4: docs/benchmarks.md).
  const double def_tol = integrator == Integrator::lanes ? 1e-5 : 1e-6;
  const double rtol = std::isnan(a.rtol) ? def_tol : a.rtol, atol = std::isnan(a.atol) ? def_tol : a.atol;
  CvodesOptions co;
  co.rtol = rtol;
  co.atol = atol;
  co.validate();
  const data::Cohort cohort = data::read_cohort(a.cohort);
  const auto& pts = cohort.patients;
  const size_t N = pts.size();

  // The resolved configuration: a fit.toml that reruns this fit (cli/fit_config.hpp).
  std::ostringstream cfg;
  cfg << "model = " << studies::toml_quoted(a.model) << "\ncohort = " << studies::toml_quoted(a.cohort)
      << "\nfree = " << studies::toml_quoted(a.free) << "\nsite = \"" << (a.site.empty() ? "manifest" : a.site)
      << "\"\nmultistart = " << a.multistart << "\nglobal = " << (a.global ? "true" : "false")
      << "\nprofile = " << (a.profile ? "true" : "false") << "\nsigma = " << shortest(a.sigma) << "\nintegrator = \"" << to_string(integrator) << "\"\nrtol = " << shortest(rtol)
      << "\natol = " << shortest(atol) << "\nsens_errcon = \"" << a.sens_errcon << "\"\ntrial_runs = \"" << a.trial_runs
      << "\"\nmax_iterations = " << a.max_iterations << "\nfunction_tolerance = " << shortest(fo.function_tolerance)
      << "\nparameter_tolerance = " << shortest(fo.parameter_tolerance)
      << "\nuntil = " << (std::isfinite(a.until) ? shortest(a.until) : "inf") << "\n[bounds]\n";
  for (size_t k = 0; k < fo.free.size(); ++k)
    cfg << table[fo.free[k]].name << " = [" << shortest(fo.lower[k]) << ", " << shortest(fo.upper[k]) << "]\n";
  cfg << "[params]\n";
  for (size_t i = 0; i < table.size(); ++i) cfg << table[i].name << " = " << shortest(p0[i]) << "  # " << table[i].unit << "\n";
  const std::string config = cfg.str();

  results::FitLayout layout;
  layout.model = a.model;
  layout.site = controller ? "sa" : (a.site.empty() ? "manifest" : a.site);
  for (int i : fo.free) layout.param_names.push_back(table[i].name);
  std::string all_hashes = config + "manifest " + content_hash(a.cohort) + "\n";
  for (const auto& p : pts) {
    layout.patient_id.push_back(p.id);
    layout.age.push_back(p.age);
    layout.sex.push_back(std::string(1, p.sex));
    layout.data_hash.push_back("inputs " + content_hash(p.inputs_path) + ", measurements " + content_hash(p.measurements_path));
    all_hashes += layout.data_hash.back() + "\n";
  }
  layout.settings_hash = text_hash(all_hashes);
  layout.profile_points = a.profile ? static_cast<size_t>(2 * fo.profile_points + 1) : 0;
  layout.starts = static_cast<size_t>(a.multistart + (a.global ? 1 : 0));

  // The output (rank 0 only): a fresh OUT.part, or the one --resume continues. results::Output
  // locks OUT, refuses an OUT that is one of the inputs or (without --force) not a fit results
  // file, and renames OUT.part onto OUT when the fit completes.
  std::optional<results::Output> output;
  std::string part = results::part_path(a.out);
  std::vector<std::int64_t> status(N, -1);
  std::optional<results::File> file;
  bool complete = false;  // --resume found OUT complete
  if (lead) {
    results::OutputSpec spec;
    spec.path = a.out;
    spec.group = "/fit";
    spec.force = a.force;
    spec.kind = results::OutputSpec::Kind::Incremental;
    spec.inputs = {a.cohort};
    if (!a.config.empty()) spec.inputs.push_back(a.config);
    for (const auto& p : pts) spec.inputs.push_back(p.inputs_path), spec.inputs.push_back(p.measurements_path);
    output.emplace(spec);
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
    if (a.resume && output->has_part()) {
      file = output->resume();
      refuse_if_other(*file);
      status = results::read_fit_status(*file, layout);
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
        file = output->create({CVSID_VERSION, common.command_line, config, {}});
        results::create_fit(*file, layout);
      }
    }
  }
  std::vector<size_t> pending;
  for (size_t i = 0; i < N; ++i)
    if (status[i] < 0) pending.push_back(i);
  const size_t already = N - pending.size();

  fitting::CohortJob job;
  job.n = N;
  job.p0 = [&](size_t) { return p0; };
  job.sigma = [&](size_t i) { return pts[i].sigma_mmHg; };
  job.make = [&](size_t i) -> std::unique_ptr<fitting::Problem> {
    if (controller) return fitting::make_controller_problem(pts[i], co, a.until);
    const data::PatientData d = data::load_patient(pts[i], cohort.source);
    return fitting::make_closed_loop_problem(d, a.site.empty() ? pts[i].site : a.site, co, a.until, integrator);
  };
  const int threads = a.threads > 0 ? a.threads : common.threads;
  if (lead && !complete)
    std::fprintf(stderr, "cvsid fit: %zu patients, model %s, free %s, %d thread(s)%s%s\n", N, a.model.c_str(),
                 a.free.c_str(), threads, mpi.size() > 1 ? (" x " + std::to_string(mpi.size()) + " MPI ranks").c_str() : "",
                 a.resume ? (", resuming: " + std::to_string(already) + " done").c_str() : "");
  fitting::Progress progress("cvsid fit", N, already);
  size_t ok = 0, failed = 0;
  auto commit = [&](size_t i, fitting::FitResult&& r) {
    const auto st = static_cast<std::int64_t>(r.summary.status);
    results::commit_fit_patient(*file, layout, i, fit_row(std::move(r)));
    status[i] = st;
    progress.done_one();
  };
  std::unique_ptr<fitting::WorkSource> src;
#ifdef CVSID_HAVE_MPI
  if (mpi.size() > 1) src = lead ? fitting::make_mpi_lead(pending, commit, mpi.size()) : fitting::make_mpi_worker();
#endif
  if (!src) src = std::make_unique<fitting::LocalSource>(pending, commit);

  struct sigaction sa = {}, old_int = {}, old_term = {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  fitting::CohortOutcome outcome;
  try {
    outcome = fitting::run_cohort(*src, threads, [&](size_t i) { return fitting::fit_one(job, fo, i); }, &g_stop);
  } catch (const std::exception&) {
    // E.g. the disk is full: say where the committed patients are before main reports the error.
    if (lead && file) std::fprintf(stderr, "cvsid fit: the committed patients stay in %s (--resume continues)\n", part.c_str());
    throw;
  }
  if (outcome.interrupted) {
    // Workers still run on `job` (fitting/cohort_runner.hpp): close the file and end the process here.
    const int code = 128 + static_cast<int>(g_signal);
    if (lead) {
      file->close();
      size_t committed = 0;
      for (auto s : status) committed += s >= 0;
      std::string again = common.command_line;
      if (again.find(" --resume") == std::string::npos) again += " --resume";
      std::fprintf(stderr,
                   "cvsid fit: interrupted by signal %d: %zu of %zu patients committed in %s; continue with:\n  %s\n",
                   static_cast<int>(g_signal), committed, N, part.c_str(), again.c_str());
    }
    std::fflush(stderr);
    if (mpi.active()) mpi.abort(code);
    std::_Exit(code);
  }
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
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
  sub->add_option("--bounds", a->bounds, "NAME=LOW:HIGH bounds of a free parameter (default default/10:default*10)");
  sub->add_option("--sigma", a->sigma, "noise sd in mmHg for patients without sigma_mmHg (default: from the residuals)");
  add_choice(sub, "--integrator", a->integrator,
             "lanes (default for closed-loop): the fit kernel, readings and their derivatives from one SIMD "
             "pass (fitting/README.md); cvodes: CVODES forward sensitivities, the reference path",
             {Integrator::lanes, Integrator::cvodes});
  sub->add_option("--rtol", a->rtol, "integrator relative tolerance of the final iterations and covariance (default: lanes 1e-5, cvodes 1e-6)");
  sub->add_option("--atol", a->atol, "integrator absolute tolerance in ml, ml/s (default: as --rtol)");
  sub->add_option("--sens-errcon", a->sens_errcon,
                  "--integrator cvodes: whether the sensitivities take part in the integrator's error test "
                  "(CVodeSetSensErrCon): on (default): in every run; off: in none; optimum: only in the run at the "
                  "optimum that gives the covariance")
      ->check(CLI::IsMember({"on", "off", "optimum"}));
  sub->add_option("--trial-runs", a->trial_runs,
                  "--integrator cvodes: plain (default): trial points without sensitivities, one sensitivity run per "
                  "accepted point; sens: every run with sensitivities")
      ->check(CLI::IsMember({"plain", "sens"}));
  sub->add_option("--max-iterations", a->max_iterations, "Ceres iterations per start (default 50)");
  sub->add_option("--function-tolerance", a->function_tolerance,
                  "Ceres: stop when the cost changes by less than this fraction; 0 (default): statistical, a change "
                  "below 5e-4 chi-square units");
  sub->add_option("--parameter-tolerance", a->parameter_tolerance,
                  "Ceres: stop when the log-parameter step is below this fraction (default 1e-4)");
  sub->add_option("--until", a->until, "fit only readings up to T_S seconds");
  sub->add_option("--threads", a->threads, "worker threads across patients (default: the global --threads)")
      ->check(CLI::Range(1, 1024));
  sub->add_option("--out", a->out, "output HDF5 file (written as OUT.part until the fit completes)");
  sub->add_flag("--force", a->force, "replace --out even if it is not a fit results file");
  sub->add_flag("--resume", a->resume,
                "continue an interrupted fit from OUT.part: fit only the patients not committed yet (refused if "
                "settings, manifest or data files differ)");
  sub->add_flag("--population", a->population,
                "population (mixed-effects) fit instead of per-patient fits: --random, --fixed, --covariates, "
                "--candidates; writes /population (fitting/README.md)");
  sub->add_option("--random", a->random, "--population: parameters with log-normal random effects, e.g. K2");
  sub->add_option("--fixed", a->fixed, "--population: parameters shared by every patient (estimated), e.g. k_w,k_v");
  sub->add_option("--covariates", a->covariates,
                  "--population: covariate models of the random parameters' log means, e.g. \"K2: age, sex\" (age: "
                  "age - 40, sex: 1 for women, or a formula over age and sex_female); rules separated by ';'");
  sub->add_option("--candidates", a->candidates,
                  "--population: candidate free sets separated by ';', each the --random parameters plus shared ones, "
                  "e.g. \"K2,k_v; K2,k_w; K2,k_w,k_v\": each is fitted, AIC/AICc/BIC and likelihood-ratio tests written");
  sub->callback([a, sub, &common] {
    std::vector<std::string> given;
    for (const CLI::Option* o : sub->get_options())
      if (o->count() > 0) given.push_back(o->get_name());
    const FitArgs m = a->config.empty() ? *a : merge_fit_args(read_fit_config(a->config), *a, given);
    if (m.population || !m.candidates.empty()) return run_fit_population(m, common);
    for (auto [value, flag] : {std::pair{&m.cohort, "--cohort"}, std::pair{&m.model, "--model"},
                               std::pair{&m.free, "--free"}, std::pair{&m.out, "--out"}})
      if (value->empty()) throw InputError(std::string(flag) + ": required (on the command line or in --config)");
    const ModelKind model = parse_model_kind(m.model, "--model", {ModelKind::ClosedLoop, ModelKind::Controller});
    MpiSession mpi;
    try {
      if (model == ModelKind::Controller) run(m, model, models::Controller::params(), common, mpi);
      else run(m, model, models::ClosedLoop::params(), common, mpi);
    } catch (const std::exception& e) {
      if (mpi.size() <= 1) throw;  // main prints it and sets the exit code
      std::fprintf(stderr, "cvsid: error: rank %d: %s\n", mpi.rank(), e.what());
      mpi.abort(dynamic_cast<const InputError*>(&e) ? 2 : 3);
    }
  });
}

}  // namespace cvsid::cli
