// `cvsid fit`: per-patient identification of a cohort (fitting/fit.hpp), written as /fit
// (docs/schema.md, results/fit_io.hpp). Wiring only: parsing, the manifest, progress, output.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>

#include "cli/commands.hpp"
#include "core/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "data/cohort.hpp"
#include "fitting/fit.hpp"
#include "results/fit_io.hpp"

namespace cvsid::cli {

namespace {

struct FitArgs {
  std::string cohort, model, free, site, out;
  std::vector<std::string> sets, bounds;
  int multistart = 1, max_iterations = 50, threads = 0;
  bool profile = false, global = false;
  std::string sens_errcon = "on", trial_runs = "plain", integrator;
  bool cvodes_knobs_given = false;  // --sens-errcon or --trial-runs on the command line
  double sigma = 0, rtol = 1e-6, atol = 1e-6, until = INFINITY;
  double function_tolerance = fitting::FitOptions{}.function_tolerance;    // Ceres stopping rules
  double parameter_tolerance = fitting::FitOptions{}.parameter_tolerance;
};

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

void run(const FitArgs& a, std::span<const ParamInfo> table, const Common& common) {
  const bool controller = a.model == "controller";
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
  for (int i : fo.free) fo.lower.push_back(table[i].value / 10), fo.upper.push_back(table[i].value * 10);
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
  const std::string integ = !a.integrator.empty() ? a.integrator : (controller ? "cvodes" : "lanes");
  if (controller && integ == "lanes")
    throw InputError("--integrator lanes: applies to --model closed-loop only (model C is fitted with cvodes)");
  if (integ == "lanes" && a.cvodes_knobs_given)
    throw InputError("--sens-errcon/--trial-runs: apply to --integrator cvodes only (the lanes kernel's derivatives "
                     "come with every run)");
  const fitting::FitIntegrator integrator = integ == "lanes" ? fitting::FitIntegrator::lanes : fitting::FitIntegrator::cvodes;
  CvodesOptions co;
  co.rtol = a.rtol;
  co.atol = a.atol;
  co.validate();
  const data::Cohort cohort = data::read_cohort(a.cohort);

  std::ostringstream cfg;
  cfg.precision(17);
  cfg << "model = \"" << a.model << "\"\ncohort = \"" << a.cohort << "\"\nfree = \"" << a.free << "\"\nsite = \""
      << (a.site.empty() ? "manifest" : a.site) << "\"\nmultistart = " << a.multistart << "\nglobal = " << a.global
      << "\nprofile = " << a.profile << "\nsigma = " << a.sigma << "\nintegrator = \"" << integ << "\"\nrtol = " << a.rtol
      << "\natol = " << a.atol
      << "\nsens_errcon = \"" << a.sens_errcon << "\"\ntrial_runs = \"" << a.trial_runs << "\"\nmax_iterations = " << a.max_iterations
      << "\nfunction_tolerance = " << fo.function_tolerance << "\nparameter_tolerance = " << fo.parameter_tolerance
      << "\nuntil = " << a.until << "\n[bounds]\n";
  for (size_t k = 0; k < fo.free.size(); ++k)
    cfg << table[fo.free[k]].name << " = [" << fo.lower[k] << ", " << fo.upper[k] << "]\n";
  cfg << "[params]\n";
  for (size_t i = 0; i < table.size(); ++i) cfg << table[i].name << " = " << p0[i] << "  # " << table[i].unit << "\n";
  auto file = results::File::create(a.out, {CVSID_VERSION, common.command_line, cfg.str(), {}});

  const auto& pts = cohort.patients;
  fitting::CohortJob job;
  job.n = pts.size();
  job.p0 = [&](size_t) { return p0; };
  job.sigma = [&](size_t i) { return pts[i].sigma_mmHg; };
  job.make = [&](size_t i) -> std::unique_ptr<fitting::Problem> {
    if (controller) return fitting::make_controller_problem(pts[i], co, a.until);
    const data::PatientData d = data::load_patient(pts[i], cohort.source);
    return fitting::make_closed_loop_problem(d, a.site.empty() ? pts[i].site : a.site, co, a.until, integrator);
  };
  const auto t0 = std::chrono::steady_clock::now();
  const int threads = a.threads > 0 ? a.threads : common.threads;
  auto progress = [&](size_t done, size_t total) {
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "cvsid fit: %zu/%zu patients done, %.0f s elapsed, ETA %.0f s\n", done, total, el,
                 el / done * (total - done));
  };
  std::fprintf(stderr, "cvsid fit: %zu patients, model %s, free %s, integrator %s, %d thread(s)\n", pts.size(),
               a.model.c_str(), a.free.c_str(), integ.c_str(), threads);
  auto results = fitting::fit_cohort(job, fo, threads, progress);

  results::FitTable t;
  t.model = a.model;
  t.site = controller ? "sa" : (a.site.empty() ? "manifest" : a.site);
  for (int i : fo.free) t.param_names.push_back(table[i].name);
  size_t ok = 0, failed = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    t.patient_id.push_back(pts[i].id);
    t.age.push_back(pts[i].age);
    t.sex.push_back(std::string(1, pts[i].sex));
    ok += results[i].summary.status == 0;
    failed += results[i].summary.status == 2;
  }
  t.results = std::move(results);
  t.profiles = a.profile;
  results::write_fit(file, t);
  file.close();
  std::fprintf(stderr, "cvsid fit: %zu converged, %zu not converged, %zu failed -> %s\n", ok, pts.size() - ok - failed,
               failed, a.out.c_str());
}

}  // namespace

void add_fit(CLI::App& app, Common& common) {
  auto a = std::make_shared<FitArgs>();
  auto* sub = app.add_subcommand("fit", "fit a model to every patient of a cohort and write /fit");
  sub->add_option("--cohort", a->cohort, "cohort manifest patients.csv (DESIGN.md)")->required();
  sub->add_option("--model", a->model, "closed-loop (model D) or controller (model C)")
      ->required()
      ->check(CLI::IsMember({"closed-loop", "controller"}));
  sub->add_option("--free", a->free, "comma-separated docs/model.md names of the fitted parameters, e.g. K2,T1,T2")->required();
  sub->add_option("--site", a->site, "measurement site ao or sa (default: the manifest's site column)");
  sub->add_option("--multistart", a->multistart, "N Latin-hypercube starts in the log bounds, each polished (default 1)");
  sub->add_flag("--global", a->global, "NLopt DIRECT-L global search before the Ceres polish");
  sub->add_flag("--profile", a->profile, "profile likelihood of each free parameter (identifiability)");
  sub->add_option("--set", a->sets, "NAME=VALUE: fix a docs/model.md parameter (repeatable); also the start of free ones");
  sub->add_option("--bounds", a->bounds, "NAME=LOW:HIGH bounds of a free parameter (default default/10:default*10)");
  sub->add_option("--sigma", a->sigma, "noise sd in mmHg for patients without sigma_mmHg (default: from the residuals)");
  sub->add_option("--integrator", a->integrator,
                  "lanes (default for closed-loop): the fit kernel, readings and their derivatives from one SIMD "
                  "pass (fitting/README.md); cvodes: CVODES forward sensitivities, the reference path")
      ->check(CLI::IsMember({"lanes", "cvodes"}));
  sub->add_option("--rtol", a->rtol, "integrator relative tolerance of the final iterations and covariance (default 1e-6)");
  sub->add_option("--atol", a->atol, "integrator absolute tolerance in ml, ml/s (default 1e-6)");
  auto* errcon = sub->add_option("--sens-errcon", a->sens_errcon,
                                 "--integrator cvodes: whether the sensitivities take part in the integrator's error "
                                 "test (CVodeSetSensErrCon): on (default): in every run; off: in none; optimum: only in "
                                 "the run at the optimum that gives the covariance")
                     ->check(CLI::IsMember({"on", "off", "optimum"}));
  auto* trials = sub->add_option("--trial-runs", a->trial_runs,
                                 "--integrator cvodes: plain (default): trial points without sensitivities, one "
                                 "sensitivity run per accepted point; sens: every run with sensitivities")
                     ->check(CLI::IsMember({"plain", "sens"}));
  sub->add_option("--max-iterations", a->max_iterations, "Ceres iterations per start (default 50)");
  sub->add_option("--function-tolerance", a->function_tolerance,
                  "Ceres: stop when the cost changes by less than this fraction; 0 (default): statistical, a "
                  "change below 5e-4 chi-square units");
  sub->add_option("--parameter-tolerance", a->parameter_tolerance,
                  "Ceres: stop when the log-parameter step is below this fraction (default 1e-4)");
  sub->add_option("--until", a->until, "fit only readings up to T_S seconds");
  sub->add_option("--threads", a->threads, "worker threads across patients (default: the global --threads)")
      ->check(CLI::Range(1, 1024));
  sub->add_option("--out", a->out, "output HDF5 file")->required();
  sub->callback([a, &common, errcon, trials] {
    a->cvodes_knobs_given = errcon->count() > 0 || trials->count() > 0;
    if (a->model == "controller") run(*a, models::Controller::params(), common);
    else run(*a, models::ClosedLoop::params(), common);
  });
}

}  // namespace cvsid::cli
