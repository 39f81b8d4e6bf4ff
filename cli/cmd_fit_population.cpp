// `cvsid fit --population`: wiring only. Settings (flags / fit.toml, cli/fit_config.hpp) are
// parsed into the random-effect and shared parameters and the covariate design here, the
// patients' problems are those of `cvsid fit` (fitting/problem.hpp), the estimation is
// fitting/population.hpp and the file results/population_io.hpp. With --candidates each
// candidate free set (the --random parameters plus shared ones) is fitted as a population; the
// one with the lowest AIC is written in full, every candidate in /population/selection. With
// --scm the covariate models are fitted as the stepwise search asks for them
// (cli/population_scm.hpp); the final one is written in full, every step in /population/scm.
#include "cli/cmd_fit_population.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <sstream>

#include "core/error.hpp"
#include "core/format.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/params.hpp"
#include "data/cohort.hpp"
#include "cli/fit_config.hpp"
#include "cli/population_diagnostics.hpp"
#include "cli/population_scm.hpp"
#include "cli/signals.hpp"
#include "fitting/fit.hpp"
#include "fitting/fit_job.hpp"
#include "fitting/population.hpp"
#include "results/output_file.hpp"
#ifdef CVSID_HAVE_MPI
#include "fitting/cohort_mpi.hpp"
#endif
#include "results/population_io.hpp"
#include "results/schema.hpp"
#include "studies/population_covariates.hpp"
#include "studies/toml_reader.hpp"

namespace cvsid::cli {

namespace {

constexpr double kZ95 = 1.959963984540054;
// Individual values are kept within [value/100, value*100] unless --bounds says otherwise: a
// log-normal population spreads wider than one patient's fit box, and beyond that the model
// leaves its physiological range.
constexpr double kPopBoundFactor = 100;

using studies::split_top_level;

std::vector<int> param_indices(std::span<const ParamInfo> table, const std::vector<std::string>& names,
                               const std::string& flag, const std::string& model) {
  std::vector<int> out;
  for (const auto& n : names) {
    const int i = find_param(table, n);
    if (i < 0) throw InputError(flag + ": unknown parameter " + n + " for model " + model + " (known: " + param_names(table) + ")");
    if (std::find(out.begin(), out.end(), i) != out.end()) throw InputError(flag + ": " + n + " listed twice");
    out.push_back(i);
  }
  return out;
}

// The parsed population model of one candidate.
struct Spec {
  std::vector<int> random, shared;           // table indices
  const studies::PopulationCovariates* cov;  // the covariate terms and values (studies/population_covariates.hpp)
  std::string name;                          // "K2,k_w,k_v" or "K2,k_w | k_v" (RANDOM | SHARED)
  std::vector<int> omega_block;              // per random parameter (fitting::PopulationOptions); empty: diagonal
};

// --omega: "diagonal", "full" or "block:K2,k_w;T1,K1", as block numbers of the random
// parameters `random` (empty: diagonal). A block's parameters that are not random in this
// candidate are left out of it there; a name that is random in no candidate is an error
// (checked by the caller through `known`).
std::vector<int> parse_omega(const std::string& text, std::span<const ParamInfo> table, const std::vector<int>& random,
                             const std::vector<int>& known) {
  if (text == "diagonal" || text.empty()) return {};
  std::vector<int> block(random.size());
  if (text == "full") return block;  // one block: every pair correlated
  if (text.rfind("block:", 0) != 0)
    throw InputError("--omega " + text + ": must be diagonal, full or block:A,B[;C,D] (random-effect parameters)");
  for (size_t j = 0; j < random.size(); ++j) block[j] = -1 - static_cast<int>(j);  // alone unless listed
  int b = 0;
  for (const auto& group : split_top_level(text.substr(6), ';')) {
    for (const auto& name : split_top_level(group, ',')) {
      const int idx = find_param(table, name);
      if (idx < 0 || std::find(known.begin(), known.end(), idx) == known.end())
        throw InputError("--omega " + text + ": " + name + " is not a random-effect parameter");
      const auto it = std::find(random.begin(), random.end(), idx);
      if (it != random.end()) block[it - random.begin()] = b;
    }
    ++b;
  }
  return block;
}

struct Resolved {
  std::string model;
  std::span<const ParamInfo> table;
  std::vector<double> p0;
  std::vector<std::pair<double, double>> bounds;  // per table parameter (natural units)
  CvodesOptions co;
  Integrator integrator = Integrator::lanes;
  data::Cohort cohort;
};

// The checkpoint in the file's terms and back (results/ knows no fitting types).
results::PopulationCheckpointTable to_table(const fitting::PopulationCheckpoint& c, std::size_t n_patients) {
  results::PopulationCheckpointTable t;
  t.outer_iterations = c.outer_iterations;
  t.beta = c.beta, t.phi = c.phi, t.omega = c.omega, t.sigma = c.sigma, t.eta = c.eta, t.n_patients = n_patients;
  t.omega_corr = c.omega_corr;
  t.step_newton.assign(c.step_newton.begin(), c.step_newton.end());
  t.m2ll_trace = c.m2ll_trace, t.outer_wall_s = c.outer_wall_s;
  t.step_halvings.assign(c.step_halvings.begin(), c.step_halvings.end());
  t.step_extrapolation = c.step_extrapolation, t.last_step = c.last_step;
  t.patient_simulations.assign(c.patient_simulations.begin(), c.patient_simulations.end());
  t.finished = c.finished, t.converged = c.converged, t.message = c.message;
  return t;
}
fitting::PopulationCheckpoint from_table(const results::PopulationCheckpointTable& t) {
  fitting::PopulationCheckpoint c;
  c.outer_iterations = static_cast<int>(t.outer_iterations);
  c.beta = t.beta, c.phi = t.phi, c.omega = t.omega, c.sigma = t.sigma, c.eta = t.eta;
  c.omega_corr = t.omega_corr;
  c.step_newton.assign(t.step_newton.begin(), t.step_newton.end());
  c.m2ll_trace = t.m2ll_trace, c.outer_wall_s = t.outer_wall_s;
  c.step_halvings.assign(t.step_halvings.begin(), t.step_halvings.end());
  c.step_extrapolation = t.step_extrapolation, c.last_step = t.last_step;
  c.patient_simulations.assign(t.patient_simulations.begin(), t.patient_simulations.end());
  c.finished = t.finished, c.converged = t.converged, c.message = t.message;
  return c;
}

// A candidate's patients and options, as fit_population takes them.
struct SpecJob {
  std::vector<fitting::PopulationPatient> patients;
  fitting::PopulationOptions opt;
};

SpecJob make_job(const Spec& s, const Resolved& rs, const FitArgs& a, int threads, bool lead,
                 fitting::PopulationComm* comm, const fitting::PopulationCheckpoint* resume,
                 std::function<void(const fitting::PopulationCheckpoint&)> on_checkpoint) {
  const auto& pts = rs.cohort.patients;
  std::vector<int> idx = s.random;
  idx.insert(idx.end(), s.shared.begin(), s.shared.end());
  fitting::PopulationOptions o;
  std::size_t B = 0;
  for (size_t j = 0; j < s.random.size(); ++j) {
    const std::string n = rs.table[s.random[j]].name;
    o.random_names.push_back(n);
    o.beta_names.push_back(n + ":intercept");
    o.beta0.push_back(std::log(rs.p0[s.random[j]]));
    for (const auto& t : s.cov->terms(j)) o.beta_names.push_back(n + ":" + t.label), o.beta0.push_back(0.0);
    o.omega0.push_back(0.5);
    o.psi_lo.push_back(std::log(rs.bounds[s.random[j]].first));
    o.psi_hi.push_back(std::log(rs.bounds[s.random[j]].second));
  }
  B = o.beta_names.size();
  for (int k : s.shared) o.shared_names.push_back(rs.table[k].name), o.phi0.push_back(std::log(rs.p0[k]));
  o.omega_block = s.omega_block;
  o.newton_check = a.laplace_check;
  o.sigma = a.sigma;
  o.threads = threads;
  o.comm = comm;
  o.resume = resume;
  o.on_checkpoint = std::move(on_checkpoint);
  if (lead)
    o.on_iteration = [](int it, double m2ll, double change, double factor, int halvings, double wall) {
      std::string how;
      if (factor != 1) how += ", step x" + significant(factor, 3);
      if (halvings > 0) how += ", step halved " + std::to_string(halvings) + "x";
      std::fprintf(stderr, "cvsid fit --population: iteration %d: -2LL %.4f, largest change %.3g SE%s, %.1f s\n", it,
                   m2ll, change, how.c_str(), wall);
    };
  std::vector<fitting::PopulationPatient> patients;
  for (size_t i = 0; i < pts.size(); ++i) {
    // X_i: row j holds 1 and the terms of random parameter j in its block of beta.
    std::vector<double> X = s.cov->design(i);
    if (X.size() != s.random.size() * B) throw LibraryError("population design of " + pts[i].id + " has the wrong size");
    auto make = [&rs, &a, &pts, i, idx, missing = s.cov->missing(i)]() -> std::unique_ptr<fitting::PatientModel> {
      if (!missing.empty()) throw InputError(missing);  // excluded with this reason (no covariate value)
      std::unique_ptr<fitting::Problem> pb;
      if (rs.model == to_string(ModelKind::Controller)) {
        pb = fitting::make_controller_problem(pts[i], rs.co, a.until);
      } else {
        const data::PatientData d = data::load_patient(pts[i], rs.cohort.source);
        pb = fitting::make_closed_loop_problem(d, a.site.empty() ? pts[i].site : a.site, rs.co, a.until, rs.integrator);
      }
      return fitting::make_problem_model(std::move(pb), rs.p0, idx);
    };
    patients.push_back({make, std::move(X)});
  }
  return {std::move(patients), std::move(o)};
}

fitting::PopulationResult fit_spec(const Spec& s, const Resolved& rs, const FitArgs& a, int threads, bool lead,
                                   fitting::PopulationComm* comm, const fitting::PopulationCheckpoint* resume,
                                   std::function<void(const fitting::PopulationCheckpoint&)> on_checkpoint) {
  const SpecJob job = make_job(s, rs, a, threads, lead, comm, resume, std::move(on_checkpoint));
  return fitting::fit_population(job.patients, job.opt);
}

// What eta is plotted against: age and sex, then every other covariate term (its value).
void covariate_table(const Spec& s, const Resolved& rs, DiagnosticsRun& run) {
  run.covariate_names = {"age", "sex_female"};
  std::vector<std::pair<std::size_t, std::size_t>> extra;  // (random parameter, term) of each further column
  for (std::size_t j = 0; j < s.cov->n_random(); ++j)
    for (std::size_t k = 0; k < s.cov->terms(j).size(); ++k) {
      const std::string& label = s.cov->terms(j)[k].label;
      if (label != "age" && label != "sex" &&
          std::find(run.covariate_names.begin(), run.covariate_names.end(), label) == run.covariate_names.end())
        run.covariate_names.push_back(label), extra.emplace_back(j, k);
    }
  const auto& pts = rs.cohort.patients;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    run.covariates.insert(run.covariates.end(), {pts[i].age, pts[i].sex == 'F' ? 1.0 : 0.0});
    for (const auto& [j, k] : extra) run.covariates.push_back(s.cov->value(i, j, k));
  }
}

std::string random_label(const Spec& s, const Resolved& rs) {
  std::string out;
  for (int i : s.random) out += (out.empty() ? "" : ",") + std::string(rs.table[i].name);
  return out;
}

results::PopulationTable to_table(const fitting::PopulationResult& r, const Spec& s, const Resolved& rs,
                                  const FitArgs& a) {
  results::PopulationTable t;
  const auto& pts = rs.cohort.patients;
  const size_t R = s.random.size(), N = pts.size();
  t.model = rs.model;
  t.site = a.site.empty() ? "manifest" : a.site;
  t.method = "FOCE-I";
  t.message = r.message;
  t.converged = r.converged;
  t.sigma_known = a.sigma > 0;
  t.outer_iterations = r.outer_iterations;
  t.n_params = r.n_params;
  t.n_obs = r.n_obs;
  t.n_patients_used = r.n_patients_used;
  t.simulations = r.simulations;
  t.m2ll = r.m2ll, t.aic = r.aic, t.aicc = r.aicc, t.bic = r.bic, t.wall_s = r.wall_s;
  auto add_theta = [&](const std::string& name, const std::string& kind, const std::string& param, const std::string& term,
                       double v, double se) {
    t.theta_names.push_back(name), t.theta_kind.push_back(kind), t.theta_param.push_back(param), t.theta_term.push_back(term);
    t.theta.push_back(v), t.theta_se.push_back(se);
    t.theta_ci95_low.push_back(v - kZ95 * se), t.theta_ci95_high.push_back(v + kZ95 * se);
  };
  size_t b = 0;
  std::vector<std::vector<size_t>> beta_of(R);  // beta indices of each random parameter
  for (size_t j = 0; j < R; ++j) {
    const std::string n = rs.table[s.random[j]].name;
    beta_of[j].push_back(b);
    add_theta(n + ":intercept", "covariate", n, "intercept", r.beta[b], r.beta_se[b]), ++b;
    for (const auto& term : s.cov->terms(j)) {
      beta_of[j].push_back(b);
      add_theta(n + ":" + term.label, "covariate", n, term.formula.text(), r.beta[b], r.beta_se[b]), ++b;
    }
  }
  for (size_t k = 0; k < s.shared.size(); ++k) {
    const std::string n = rs.table[s.shared[k]].name;
    add_theta(n, "shared", n, "log value", r.phi[k], r.phi_se[k]);
  }
  t.theta_cov = r.gamma_cov;
  for (size_t j = 0; j < R; ++j) {
    t.random_names.push_back(rs.table[s.random[j]].name);
    t.omega.push_back(r.omega[j]);
    t.omega_se.push_back(r.omega_se[j]);
    // on the log scale, as the optimiser sees it: omega exp(+-1.96 se / omega)
    const double sl = r.omega_se[j] / r.omega[j];
    t.omega_ci95_low.push_back(r.omega[j] * std::exp(-kZ95 * sl));
    t.omega_ci95_high.push_back(r.omega[j] * std::exp(kZ95 * sl));
    t.shrinkage.push_back(r.shrinkage[j]);
  }
  t.sigma = r.sigma, t.sigma_se = r.sigma_se;
  const double ss = r.sigma > 0 ? r.sigma_se / r.sigma : 0;
  t.sigma_ci95_low = r.sigma * std::exp(-kZ95 * ss), t.sigma_ci95_high = r.sigma * std::exp(kZ95 * ss);
  t.m2ll_trace = r.m2ll_trace;
  t.step_halvings.assign(r.step_halvings.begin(), r.step_halvings.end());
  t.step_extrapolation = r.step_extrapolation;
  t.step_newton.assign(r.step_newton.begin(), r.step_newton.end());
  t.outer_wall_s = r.outer_wall_s;
  t.omega_structure = s.omega_block.empty() ? "diagonal" : a.omega == "full" ? "full" : "block";
  t.omega_matrix = r.omega_cov;
  t.omega_correlation = r.omega_corr;
  t.omega_correlation_se = r.omega_corr_se;
  const size_t T = t.theta.size();
  for (size_t i = 0; i < N; ++i) {
    const auto& pr = r.patients[i];
    t.patient_id.push_back(pts[i].id);
    t.age.push_back(pts[i].age);
    t.sex.push_back(std::string(1, pts[i].sex));
    t.status.push_back(static_cast<std::int64_t>(pr.status));
    t.patient_message.push_back(pr.message);
    t.n_readings.push_back(pr.n);
    t.patient_simulations.push_back(pr.simulations);
    t.rmse_mmHg.push_back(pr.n > 0 ? pr.rmse_mmHg : NAN);
    for (size_t j = 0; j < R; ++j) {
      t.eta.push_back(pr.eta[j]);
      t.eta_se.push_back(pr.eta_se[j]);
      t.individual.push_back(std::exp(pr.psi[j]));
      // typical value of a patient with these covariates, and its 95 % band from Cov(beta)
      std::vector<double> x(T, 0.0);
      x[beta_of[j][0]] = 1;
      for (size_t k = 0; k < s.cov->terms(j).size(); ++k) x[beta_of[j][k + 1]] = s.cov->value(i, j, k);
      double mu = 0, var = 0;
      for (size_t p = 0; p < T; ++p) {
        mu += x[p] * t.theta[p];
        for (size_t q = 0; q < T; ++q) var += x[p] * x[q] * t.theta_cov[p * T + q];
      }
      t.population.push_back(std::exp(mu));
      t.population_ci95_low.push_back(std::exp(mu - kZ95 * std::sqrt(var)));
      t.population_ci95_high.push_back(std::exp(mu + kZ95 * std::sqrt(var)));
    }
    for (int k = 0; k < pr.n; ++k) {
      const bool known = k < static_cast<int>(pr.reading_data.size());
      const double obs = known ? pr.reading_data[k] : NAN;  // residuals are prediction - data
      t.reading_patient.push_back(static_cast<std::int64_t>(i));
      t.reading_kind.push_back(known ? pr.reading_kind[k] : "");
      t.reading_time_s.push_back(known ? pr.reading_time_s[k] : NAN);
      t.observed.push_back(obs);
      t.ipred.push_back(obs + pr.residual[k]);
      t.pred.push_back(obs + pr.residual_pop[k]);
    }
  }
  return t;
}

}  // namespace

void run_fit_population(const FitArgs& a, const Common& common, const MpiSession& mpi) {
  const bool lead = mpi.rank() == 0;
  // Candidates written RANDOM | SHARED name their own random sets: --random is then optional.
  const bool random_in_candidates = !a.candidates.empty() && a.candidates.find('|') != std::string::npos;
  for (auto [value, flag] : {std::pair{&a.cohort, "--cohort"}, std::pair{&a.random, "--random"}, std::pair{&a.out, "--out"}})
    if (value->empty() && !(value == &a.random && random_in_candidates))
      throw InputError(std::string(flag) + ": required with --population (on the command line or in --config)");
  if (!a.population) throw InputError("--candidates: needs --population (the candidates are fitted as populations)");
  if (!a.free.empty()) throw InputError("--free " + a.free + ": not used with --population (use --random and --fixed)");
  if (a.multistart != 1 || a.global || a.profile)
    throw InputError("--multistart/--global/--profile: apply to per-patient fits, not to --population");
  Resolved rs;
  rs.model = a.model.empty() ? std::string(to_string(ModelKind::ClosedLoop)) : a.model;
  const ModelKind kind = parse_model_kind(rs.model, "--model", {ModelKind::ClosedLoop, ModelKind::Controller});
  const bool controller = kind == ModelKind::Controller;
  rs.table = controller ? models::Controller::params() : models::ClosedLoop::params();
  const std::vector<double> base = models::set_defaults(rs.table, rs.model, a.parameter_set);
  rs.p0 = base;
  apply_assignments(rs.table, a.sets, rs.p0, rs.model);
  for (size_t i = 0; i < rs.table.size(); ++i) rs.bounds.push_back({base[i] / kPopBoundFactor, base[i] * kPopBoundFactor});
  for (const auto& b : a.bounds) {
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError("--bounds " + b + ": expected NAME=LOW:HIGH");
    const int i = find_param(rs.table, b.substr(0, eq));
    if (i < 0) throw InputError("--bounds " + b + ": unknown parameter (known: " + param_names(rs.table) + ")");
    double lo = NAN, hi = NAN;
    try {
      lo = std::stod(b.substr(eq + 1, colon - eq - 1)), hi = std::stod(b.substr(colon + 1));
    } catch (const std::exception&) {
    }
    if (!(lo > 0 && hi > lo)) throw InputError("--bounds " + b + ": must be 0 < LOW < HIGH");
    rs.bounds[i] = {lo, hi};
  }
  if (!a.site.empty() && a.site != "ao" && a.site != "sa") throw InputError("--site " + a.site + ": must be ao or sa");
  if (!(a.until > 0)) throw InputError("--until: must be > 0 s");
  if (!(a.sigma >= 0)) throw InputError("--sigma " + shortest(a.sigma) + ": must be >= 0 mmHg (0 = estimated)");
  rs.integrator = a.integrator.value_or(controller ? Integrator::cvodes : Integrator::lanes);
  if (controller && rs.integrator == Integrator::lanes)
    throw InputError("--integrator lanes: applies to --model closed-loop only (model C is fitted with cvodes)");
  const double def_tol = rs.integrator == Integrator::lanes ? 1e-5 : 1e-6;
  rs.co.rtol = std::isnan(a.rtol) ? def_tol : a.rtol;
  rs.co.atol = std::isnan(a.atol) ? def_tol : a.atol;
  rs.co.validate();

  // Candidates: each is the random parameters plus shared ones, or RANDOM | SHARED.
  const std::vector<int> random = param_indices(rs.table, split_top_level(a.random, ','), "--random " + a.random, rs.model);
  std::vector<std::pair<std::vector<int>, std::vector<int>>> sets;  // (random, shared) per candidate
  if (a.candidates.empty()) {
    if (random.empty()) throw InputError("--random \"" + a.random + "\": names no parameter (e.g. --random K2)");
    sets.emplace_back(random, param_indices(rs.table, split_top_level(a.fixed, ','), "--fixed " + a.fixed, rs.model));
  } else {
    if (!a.fixed.empty()) throw InputError("--fixed " + a.fixed + ": not used with --candidates (each candidate names its set)");
    const std::vector<std::string> candidates = split_top_level(a.candidates, ';');
    if (candidates.empty())
      throw InputError("--candidates \"" + a.candidates + "\": names no candidate (free sets separated by ';', e.g. \"K2,k_v; K2,k_w\")");
    for (const auto& c : candidates) {
      const std::string where = "--candidates \"" + c + "\"";
      const auto bar = c.find('|');
      if (bar != std::string::npos) {
        if (c.find('|', bar + 1) != std::string::npos) throw InputError(where + ": expected RANDOM | SHARED (one '|')");
        const auto rnd = param_indices(rs.table, split_top_level(c.substr(0, bar), ','), where, rs.model);
        if (rnd.empty()) throw InputError(where + ": at least one random-effect parameter before '|'");
        sets.emplace_back(rnd, param_indices(rs.table, split_top_level(c.substr(bar + 1), ','), where, rs.model));
        continue;
      }
      if (random.empty()) throw InputError(where + ": needs --random, or RANDOM | SHARED");
      const std::vector<int> all = param_indices(rs.table, split_top_level(c, ','), where, rs.model);
      std::vector<int> shared;
      for (int i : all)
        if (std::find(random.begin(), random.end(), i) == random.end()) shared.push_back(i);
      for (int i : random)
        if (std::find(all.begin(), all.end(), i) == all.end())
          throw InputError(where + ": must contain the random-effect parameter(s) " + a.random);
      sets.emplace_back(random, shared);
    }
  }
  // Every parameter random in some candidate: the covariate rules and --omega blocks may name it.
  std::vector<int> any_random;
  for (const auto& [rnd, sh] : sets)
    for (int i : rnd)
      if (std::find(any_random.begin(), any_random.end(), i) == any_random.end()) any_random.push_back(i);
  // The manifest first: covariate terms may name its columns. The rules are checked once over
  // every parameter random in some candidate; a candidate keeps the rules of its own random set.
  rs.cohort = data::read_cohort(a.cohort);
  const auto& pts = rs.cohort.patients;
  const auto names_of = [&rs](const std::vector<int>& idx) {
    std::vector<std::string> out;
    for (int i : idx) out.emplace_back(rs.table[i].name);
    return out;
  };
  std::deque<studies::PopulationCovariates> covariates;  // stable addresses: Spec::cov points here
  covariates.emplace_back(a.covariates, names_of(any_random), a.random, rs.cohort);
  const ScmSettings scm = parse_scm(a);  // --scm: every relation checked now, its exclusions in every model
  const studies::PopulationCovariates* scm_all =
      scm.candidates.empty() ? nullptr : &covariates.emplace_back(scm.full_text(), names_of(random), a.random, rs.cohort, "--scm");
  const auto covariates_of = [&](const std::vector<int>& rnd) -> const studies::PopulationCovariates* {
    if (rnd == any_random) return &covariates.front();
    const std::vector<std::string> names = names_of(rnd);
    std::string text;
    for (const auto& rule : split_top_level(a.covariates, ';')) {
      const auto colon = rule.find(':');
      const auto name = split_top_level(rule.substr(0, colon), ',');
      if (!name.empty() && std::find(names.begin(), names.end(), name.front()) != names.end())
        text += (text.empty() ? "" : "; ") + rule;
    }
    std::string label;
    for (const auto& n : names) label += (label.empty() ? "" : ",") + n;
    return &covariates.emplace_back(text, names, label, rs.cohort);
  };
  for (int i : any_random)
    if (!(rs.p0[i] >= rs.bounds[i].first && rs.p0[i] <= rs.bounds[i].second))
      throw InputError(std::string(rs.table[i].name) + "=" + shortest(rs.p0[i]) + ": start outside its bounds");
  std::vector<Spec> specs;
  for (const auto& [rnd, sh] : sets) {
    for (int i : sh)
      if (std::find(rnd.begin(), rnd.end(), i) != rnd.end())
        throw InputError("--fixed: " + std::string(rs.table[i].name) + " is already a random-effect parameter (--random)");
    Spec s{rnd, sh, covariates_of(rnd), "", parse_omega(a.omega, rs.table, rnd, any_random)};
    for (int i : rnd) s.name += (s.name.empty() ? "" : ",") + std::string(rs.table[i].name);
    const bool own = rnd != random;  // RANDOM | SHARED written: the label shows the split
    if (own) s.name += sh.empty() ? " |" : " | ";
    for (size_t k = 0; k < sh.size(); ++k) s.name += (own && k == 0 ? "" : ",") + std::string(rs.table[sh[k]].name);
    specs.push_back(std::move(s));
  }
  check_diagnostics_args(a, rs.cohort);

  // The resolved configuration (a fit.toml that reruns this fit).
  std::ostringstream cfg;
  cfg << "model = " << studies::toml_quoted(rs.model) << "\ncohort = " << studies::toml_quoted(a.cohort)
      << "\npopulation = true\nrandom = " << studies::toml_quoted(a.random) << "\nfixed = " << studies::toml_quoted(a.fixed)
      << "\ncovariates = " << studies::toml_quoted(a.covariates) << "\ncandidates = " << studies::toml_quoted(a.candidates)
      << "\nscm = " << studies::toml_quoted(a.scm)
      << "\nomega = " << studies::toml_quoted(a.omega.empty() ? "diagonal" : a.omega)
      << "\nlaplace_check = " << (a.laplace_check ? "true" : "false")
      << "\nsite = \"" << (a.site.empty() ? "manifest" : a.site) << "\"\nsigma = " << shortest(a.sigma)
      << "\nintegrator = \"" << to_string(rs.integrator) << "\"\nrtol = " << shortest(rs.co.rtol)
      << "\natol = " << shortest(rs.co.atol) << "\nuntil = " << (std::isfinite(a.until) ? shortest(a.until) : "inf")
      << "\nvpc = " << a.vpc << "\nvpc_strata = " << studies::toml_quoted(a.vpc_strata)
      << "\nvpc_bins = " << studies::toml_quoted(a.vpc_bins) << "\nbootstrap = " << a.bootstrap << "\nseed = " << a.seed
      << "\n[bounds]\n";
  for (const Spec& s : specs)
    for (int i : s.random) cfg << rs.table[i].name << " = [" << shortest(rs.bounds[i].first) << ", " << shortest(rs.bounds[i].second) << "]\n";
  cfg << "[params]\n";
  for (size_t i = 0; i < rs.table.size(); ++i) cfg << rs.table[i].name << " = " << shortest(rs.p0[i]) << "  # " << rs.table[i].unit << "\n";

  results::OutputSpec spec;
  spec.path = a.out;
  spec.group = std::string(results::schema::kPopulation);
  spec.force = a.force;
  spec.inputs = {a.cohort};
  if (!a.config.empty()) spec.inputs.push_back(a.config);
  for (const auto& p : pts) spec.inputs.push_back(p.inputs_path.string()), spec.inputs.push_back(p.measurements_path.string());
  spec.kind = results::OutputSpec::Kind::Incremental;  // OUT.part keeps the checkpoints a --resume continues from
  // What a checkpoint belongs to: the resolved settings and every input file's bytes.
  std::string hashed = cfg.str() + "\nmanifest " + fitting::content_hash(a.cohort);
  for (const auto& p : pts)
    hashed += "\n" + p.id + " " + fitting::content_hash(p.inputs_path) + " " + fitting::content_hash(p.measurements_path);
  const std::string settings_hash = fitting::text_hash(hashed);

  // The output (rank 0 only): a fresh OUT.part, or the one --resume continues.
  std::optional<results::Output> output;
  std::optional<SignalGuard> on_signal;  // after the lock: a signal leaves OUT.part and says how to resume
  std::optional<results::File> file;
  bool complete = false;  // --resume found OUT (or OUT.part) finished: nothing to fit on any rank
  if (lead) {
    output.emplace(spec);  // locks and checks --out before the (long) fit
    on_signal.emplace(resume_on_signal("cvsid fit --population", a.out, common.command_line));
    auto refuse_if_other = [&](const results::File& f) {
      if (results::population_progress_hash(f) == settings_hash) return;
      const std::string diff = config_differences(f.read_root_info().config, cfg.str());
      throw InputError(f.path() + ": --resume: " + (diff.empty() ? "the cohort's files changed" : "settings differ: " + diff) +
                       " since the file was written (rerun without --resume to start over)");
    };
    // A .part without a checkpoint (the run stopped before its first outer iteration, or while
    // creating the file) holds nothing to continue: --resume starts over rather than refusing.
    std::string unusable;
    if (a.resume && output->has_part()) {
      try {
        file.emplace(output->resume());
        if (results::population_progress_hash(*file).empty() && !file->exists(std::string(results::schema::kPopulation)))
          unusable = "it holds no checkpoint yet: the run stopped before its first outer iteration";
      } catch (const InputError& e) {
        unusable = e.what();
      }
      if (!unusable.empty()) {
        file.reset();
        std::fprintf(stderr, "cvsid fit --population: --resume: %s cannot be continued (%s): starting the fit anew\n",
                     output->temp().c_str(), unusable.c_str());
        file.emplace(output->create({CVSID_VERSION, common.command_line, cfg.str(), {}}));
      }
    }
    if (file) {
      if (unusable.empty()) refuse_if_other(*file);
      if (unusable.empty() && file->exists(std::string(results::schema::kPopulation))) {  // killed between writing and renaming
        output->commit(*file);
        std::fprintf(stderr, "cvsid fit --population: --resume: the fit in %s was finished -> %s\n",
                     output->temp().c_str(), a.out.c_str());
        complete = true;
      }
    } else if (a.resume && std::filesystem::exists(output->target())) {
      refuse_if_other(results::File::open(output->target(), results::Mode::ReadOnly));
      std::fprintf(stderr, "cvsid fit --population: --resume: %s is complete, nothing to do\n", a.out.c_str());
      complete = true;
    } else {
      if (a.resume) std::fprintf(stderr, "cvsid fit --population: --resume: no %s yet, starting the fit\n", output->temp().c_str());
      else if (output->has_part())
        std::fprintf(stderr, "cvsid fit --population: replacing %s of an earlier run (--resume would continue it)\n",
                     output->temp().c_str());
      file.emplace(output->create({CVSID_VERSION, common.command_line, cfg.str(), {}}));
    }
  }
#ifdef CVSID_HAVE_MPI
  if (mpi.size() > 1) {  // the other ranks learn whether there is anything to do
    std::vector<double> flag{complete ? 1.0 : 0.0};
    fitting::broadcast_from_lead(flag);
    complete = flag[0] != 0;
  }
#endif
  if (complete) return;

  const int threads = a.threads > 0 ? a.threads : common.threads;
  std::unique_ptr<fitting::PopulationComm> comm;
#ifdef CVSID_HAVE_MPI
  if (mpi.size() > 1) comm = fitting::make_mpi_population_comm();
#endif
  std::vector<fitting::PopulationResult> fits;
  // Candidate (or --scm model) c: its checkpoints are candidate c's in OUT.part.
  const auto fit_candidate = [&](const Spec& s, size_t c) -> const fitting::PopulationResult& {
    std::optional<fitting::PopulationCheckpoint> resume;
    std::function<void(const fitting::PopulationCheckpoint&)> save;
    if (lead) {
      std::fprintf(stderr, "cvsid fit --population: %zu patients, model %s, free %s (random %s), %d thread(s)%s\n",
                   pts.size(), rs.model.c_str(), s.name.c_str(), random_label(s, rs).c_str(), threads,
                   mpi.size() > 1 ? (" x " + std::to_string(mpi.size()) + " MPI ranks").c_str() : "");
      if (const auto t = results::read_population_checkpoint(*file, static_cast<std::int64_t>(c))) {
        resume = from_table(*t);
        std::fprintf(stderr, "cvsid fit --population: --resume: %s continues from outer iteration %d%s\n", s.name.c_str(),
                     resume->outer_iterations, resume->finished ? " (finished: outputs only)" : "");
      }
      save = [&file, &settings_hash, c, n = pts.size()](const fitting::PopulationCheckpoint& ck) {
        results::write_population_checkpoint(*file, settings_hash, static_cast<std::int64_t>(c), to_table(ck, n));
      };
    }
    fits.push_back(fit_spec(s, rs, a, threads, lead, comm.get(), resume ? &*resume : nullptr, save));
    if (lead)
      std::fprintf(stderr, "cvsid fit --population: %s: -2LL %.3f, AIC %.3f, %s\n", s.name.c_str(), fits.back().m2ll,
                   fits.back().aic, fits.back().message.c_str());
    return fits.back();
  };
  size_t best = 0;  // every rank holds the same results, so chooses the same
  std::optional<results::PopulationScmTable> scm_steps;
  if (scm_all) {  // --scm (cli/population_scm.hpp): the models as the search asks for them; the final one written
    const Spec base = specs.front();
    specs.clear();  // specs[k], fits[k], texts[k]: the k-th model the search fitted
    std::vector<std::string> texts;
    const auto r = run_scm_search(scm, [&](const std::string& text, std::size_t k) -> const fitting::PopulationResult& {
      auto& cov = covariates.emplace_back(text, names_of(random), a.random, rs.cohort);
      cov.exclude_missing_of(*scm_all);
      specs.push_back(base), specs.back().cov = &cov, texts.push_back(text);
      specs.back().name += " with covariates \"" + text + "\"";
      return fit_candidate(specs.back(), k);
    }, lead);
    scm_steps = scm_table(r, scm);
    best = static_cast<size_t>(std::find(texts.begin(), texts.end(), scm_steps->final_model) - texts.begin());
  } else {
    for (size_t c = 0; c < specs.size(); ++c) fit_candidate(specs[c], c);
    for (size_t c = 1; c < fits.size(); ++c)
      if (fits[c].aic < fits[best].aic || !std::isfinite(fits[best].aic)) best = c;
  }
  if (fits[best].n_patients_used == 0) {  // nothing to write: say why, and leave no .part to resume
    std::string why;
    for (size_t i = 0, shown = 0; i < pts.size() && shown < 3; ++i)
      if (!fits[best].patients[i].message.empty())
        why += (shown++ ? "; " : " (") + pts[i].id + ": " + fits[best].patients[i].message;
    if (lead) {
      file->close();
      std::filesystem::remove(output->temp());
    }
    throw InputError(a.cohort + ": no patient could be evaluated" + (why.empty() ? "" : why + ")") + "; nothing written");
  }
  // Diagnostics of the chosen fit (fitting/population_diagnostics.hpp), on every rank.
  const SpecJob job = make_job(specs[best], rs, a, threads, false, comm.get(), nullptr, nullptr);
  DiagnosticsRun drun{&job.patients, &job.opt, &fits[best], &rs.cohort, {}, {}, threads, comm.get(), lead,
                      lead ? &*file : nullptr, settings_hash};
  covariate_table(specs[best], rs, drun);
  const results::PopulationDiagnosticsTable diagnostics = run_population_diagnostics(a, drun);
  if (!lead) return;  // rank 0 writes
  results::PopulationTable t = to_table(fits[best], specs[best], rs, a);
  t.diagnostics = &diagnostics;
  if (scm_steps) t.scm = &*scm_steps;
  if (!a.candidates.empty()) {
    t.selection_mode = "population";
    t.chosen = specs[best].name;
    for (size_t c = 0; c < fits.size(); ++c) {
      t.candidate.push_back(specs[c].name);
      t.candidate_n_params.push_back(fits[c].n_params);
      t.candidate_n_obs.push_back(fits[c].n_obs);
      t.candidate_m2ll.push_back(fits[c].m2ll);
      t.candidate_aic.push_back(fits[c].aic);
      t.candidate_aicc.push_back(fits[c].aicc);
      t.candidate_bic.push_back(fits[c].bic);
      t.candidate_message.push_back(fits[c].message);
    }
    // Likelihood-ratio tests of every nested pair: the smaller's random set inside the larger's,
    // and its estimated parameters (random or shared) inside the larger's, fewer of them. A
    // random effect the larger adds is tested on its variance's boundary (0): the chi-square p
    // is then conservative (the true null distribution is a mixture with a point mass at 0).
    auto inside = [](const std::vector<int>& x, const std::vector<int>& y) {
      return std::all_of(x.begin(), x.end(), [&](int i) { return std::find(y.begin(), y.end(), i) != y.end(); });
    };
    for (size_t p = 0; p < specs.size(); ++p)
      for (size_t q = 0; q < specs.size(); ++q) {
        std::vector<int> ap = specs[p].random, aq = specs[q].random;
        ap.insert(ap.end(), specs[p].shared.begin(), specs[p].shared.end());
        aq.insert(aq.end(), specs[q].shared.begin(), specs[q].shared.end());
        if (p == q || fits[p].n_params >= fits[q].n_params || !inside(specs[p].random, specs[q].random) || !inside(ap, aq))
          continue;
        const int df = fits[q].n_params - fits[p].n_params;
        const double stat = fits[p].m2ll - fits[q].m2ll;
        t.lrt_smaller.push_back(specs[p].name);
        t.lrt_larger.push_back(specs[q].name);
        t.lrt_df.push_back(df);
        t.lrt_statistic.push_back(stat);
        t.lrt_p_value.push_back(fitting::chi2_survival(std::max(stat, 0.0), df));
      }
  }
  results::write_population(*file, t);
  output->commit(*file);
  std::fprintf(stderr, "cvsid fit --population: %lld of %zu patients used -> %s\n",
               static_cast<long long>(t.n_patients_used), pts.size(), a.out.c_str());
}

}  // namespace cvsid::cli
