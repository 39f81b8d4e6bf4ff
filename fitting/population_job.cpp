// The population fit job (fitting/population_job.hpp). With candidates each candidate free set
// (the random parameters plus shared ones) is fitted as a population; the one with the lowest
// AIC is written in full, every candidate in /population/selection. With scm the covariate
// models are fitted as the stepwise search asks for them (fitting/population_scm.hpp); the final
// one is written in full, every step in /population/scm.
#include "fitting/population_job.hpp"
#include "fitting/population_predict.hpp"

#include <algorithm>
#include <filesystem>
#include <memory>
#include <set>
#include <sstream>

#include "base/error.hpp"
#include "base/format.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/simulation_config.hpp"
#include "fitting/problem.hpp"
#include "results/population_diagnostics_io.hpp"
#include "results/population_io.hpp"
#include "results/schema.hpp"
#include "base/toml_reader.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kZ95 = 1.959963984540054;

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

bool contains(const std::vector<int>& v, int i) { return std::find(v.begin(), v.end(), i) != v.end(); }

// The omega grammar: "diagonal", "full" or "block:K2,k_w;T1,K1", as block numbers of the random
// parameters `random` (empty: diagonal). A block's parameters that are not random in this
// candidate are left out of it there; a name that is random in no candidate (`known`) is an error.
std::vector<int> parse_omega(const std::string& text, std::span<const ParamInfo> table, const std::vector<int>& random,
                             const std::vector<int>& known, const std::string& flag) {
  if (text == "diagonal" || text.empty()) return {};
  std::vector<int> block(random.size());
  if (text == "full") return block;  // one block: every pair correlated
  if (text.rfind("block:", 0) != 0)
    throw InputError(flag + " " + text + ": must be diagonal, full or block:A,B[;C,D] (random-effect parameters)");
  for (size_t j = 0; j < random.size(); ++j) block[j] = -1 - static_cast<int>(j);  // alone unless listed
  int b = 0;
  for (const auto& group : split_top_level(text.substr(6), ';')) {
    for (const auto& name : split_top_level(group, ',')) {
      const int idx = find_param(table, name);
      if (idx < 0 || !contains(known, idx)) throw InputError(flag + " " + text + ": " + name + " is not a random-effect parameter");
      const auto it = std::find(random.begin(), random.end(), idx);
      if (it != random.end()) block[it - random.begin()] = b;
    }
    ++b;
  }
  return block;
}

// The checkpoint in the file's terms and back (results/ knows no fitting types): the same
// fields, integer widths aside.
template <class From, class To>
void copy_checkpoint(const From& f, To& t) {
  t.outer_iterations = static_cast<decltype(t.outer_iterations)>(f.outer_iterations);
  t.beta = f.beta, t.phi = f.phi, t.omega = f.omega, t.sigma = f.sigma, t.eta = f.eta, t.omega_corr = f.omega_corr;
  t.step_newton.assign(f.step_newton.begin(), f.step_newton.end());
  t.m2ll_trace = f.m2ll_trace, t.outer_wall_s = f.outer_wall_s;
  t.step_halvings.assign(f.step_halvings.begin(), f.step_halvings.end());
  t.step_extrapolation = f.step_extrapolation, t.last_step = f.last_step;
  t.patient_simulations.assign(f.patient_simulations.begin(), f.patient_simulations.end());
  t.finished = f.finished, t.converged = f.converged, t.message = f.message;
}
results::PopulationCheckpointTable to_table(const PopulationCheckpoint& c, std::size_t n_patients) {
  results::PopulationCheckpointTable t;
  copy_checkpoint(c, t);
  t.n_patients = n_patients;
  return t;
}
PopulationCheckpoint from_table(const results::PopulationCheckpointTable& t) {
  PopulationCheckpoint c;
  copy_checkpoint(t, c);
  return c;
}

// What eta is plotted against: age and sex, then every other covariate term (its value).
void covariate_table(const PopulationCandidate& s, const data::Cohort& cohort, results::PopulationDiagnosticsTable& t) {
  t.covariate_names = {"age", "sex_female"};
  std::vector<std::pair<std::size_t, std::size_t>> extra;  // (random parameter, term) of each further column
  for (std::size_t j = 0; j < s.cov->n_random(); ++j)
    for (std::size_t k = 0; k < s.cov->terms(j).size(); ++k) {
      const std::string& label = s.cov->terms(j)[k].label;
      if (label != "age" && label != "sex" &&
          std::find(t.covariate_names.begin(), t.covariate_names.end(), label) == t.covariate_names.end())
        t.covariate_names.push_back(label), extra.emplace_back(j, k);
    }
  for (std::size_t i = 0; i < cohort.patients.size(); ++i) {
    const auto& p = cohort.patients[i];
    t.covariates.insert(t.covariates.end(), {p.age, p.sex == 'F' ? 1.0 : 0.0});
    for (const auto& [j, k] : extra) t.covariates.push_back(s.cov->value(i, j, k));
  }
}

void fill_vpc(const PopulationDiagnostics& d, results::PopulationDiagnosticsTable& t) {
  for (const auto& b : d.vpc) {
    t.vpc_stratum.push_back(b.stratum), t.vpc_kind.push_back(b.kind);
    t.vpc_stage.push_back(b.stage), t.vpc_n_obs.push_back(b.n_obs);
    t.vpc_time_lo.push_back(b.time_lo), t.vpc_time_hi.push_back(b.time_hi), t.vpc_time_median.push_back(b.time_median);
    t.vpc_inside90.push_back(b.inside90);
    for (int q = 0; q < 3; ++q) {
      t.vpc_observed.push_back(b.observed[q]);
      t.vpc_sim_low.push_back(b.sim_low[q]);
      t.vpc_sim_median.push_back(b.sim_median[q]);
      t.vpc_sim_high.push_back(b.sim_high[q]);
    }
    t.vpc_replicate.insert(t.vpc_replicate.end(), b.replicate.begin(), b.replicate.end());
  }
  t.vpc_coverage90 = d.vpc_coverage90;
}

// The fit's 95 % intervals in the bootstrap's parameter order: theta +- 1.96 se, the sds on the
// log scale (as /population writes them).
void asymptotic(const PopulationResult& r, bool sigma_known, std::vector<double>& lo, std::vector<double>& hi) {
  auto lin = [&](double v, double se) { lo.push_back(v - kZ95 * se), hi.push_back(v + kZ95 * se); };
  auto logs = [&](double v, double se) { lo.push_back(v * std::exp(-kZ95 * se / v)), hi.push_back(v * std::exp(kZ95 * se / v)); };
  for (std::size_t k = 0; k < r.beta.size(); ++k) lin(r.beta[k], r.beta_se[k]);
  for (std::size_t k = 0; k < r.phi.size(); ++k) lin(r.phi[k], r.phi_se[k]);
  for (std::size_t j = 0; j < r.omega.size(); ++j) logs(r.omega[j], r.omega_se[j]);
  if (!sigma_known) logs(r.sigma, r.sigma_se);
}

results::BootstrapReplicateRow row_of(const BootstrapReplicate& b) {
  return {b.index, b.sample, b.converged, b.message, b.estimate, b.m2ll};
}
BootstrapReplicate replicate_of(const results::BootstrapReplicateRow& r) {
  BootstrapReplicate b;
  b.index = static_cast<int>(r.index), b.sample = r.sample, b.converged = r.converged, b.message = r.message;
  b.estimate = r.estimate, b.m2ll = r.m2ll;
  return b;
}

// The chosen fit's patients and options, the run, and the lead's file (bootstrap checkpoints).
struct DiagnosticsRun {
  const std::vector<PopulationPatient>* patients = nullptr;
  const PopulationOptions* fit = nullptr;
  const PopulationResult* result = nullptr;
  const PopulationRun* run = nullptr;
  results::File* file = nullptr;  // lead: OUT.part
  std::string settings_hash;
};

void run_bootstrap(const PopulationSettings& a, const DiagnosticsRun& run, results::PopulationDiagnosticsTable& t) {
  const PopulationResult& r = *run.result;
  BootstrapOptions bo;
  bo.replicates = a.bootstrap;
  bo.seed = static_cast<std::uint64_t>(a.seed);
  bo.threads = run.run->threads;
  bo.comm = run.run->comm;
  const PopulationLog& log = run.run->log;
  if (run.run->lead && run.file) {
    for (const auto& row : results::read_bootstrap_replicates(*run.file)) bo.done.push_back(replicate_of(row));
    if (!bo.done.empty() && log) log("--resume: " + std::to_string(bo.done.size()) + " bootstrap replicate(s) already done");
    bo.on_replicate = [&](const BootstrapReplicate& b) {
      results::write_bootstrap_replicate(*run.file, run.settings_hash, row_of(b));
      if (log)
        log("bootstrap replicate " + std::to_string(b.index + 1) + "/" + std::to_string(a.bootstrap) + ": " +
            (b.converged ? "converged" : b.message));
    };
  }
  const auto reps = bootstrap_population(*run.patients, *run.fit, r, bo);
  const bool sigma_known = run.fit->sigma > 0;
  t.bootstrap_names = bootstrap_param_names(*run.fit);
  const auto s = summarise_bootstrap(reps, t.bootstrap_names.size());
  t.bootstrap_seed = a.seed, t.bootstrap_n_used = s.n_used;
  t.bootstrap_low = s.low, t.bootstrap_median = s.median, t.bootstrap_high = s.high;
  t.bootstrap_estimate_full = estimate_vector(r, sigma_known);
  asymptotic(r, sigma_known, t.asymptotic_low, t.asymptotic_high);
  for (const auto& b : reps) {
    t.bootstrap_index.push_back(b.index), t.bootstrap_converged.push_back(b.converged ? 1 : 0);
    t.bootstrap_m2ll.push_back(b.m2ll), t.bootstrap_message.push_back(b.message);
    t.bootstrap_estimate.insert(t.bootstrap_estimate.end(), b.estimate.begin(), b.estimate.end());
    std::vector<std::int64_t> sample = b.sample;  // over the patients used; written (S, N)
    sample.resize(run.patients->size(), -1);
    t.bootstrap_sample.insert(t.bootstrap_sample.end(), sample.begin(), sample.end());
  }
}

// Goodness of fit and shrinkage always; the VPC and the bootstrap when asked for. On every rank.
results::PopulationDiagnosticsTable run_diagnostics(const PopulationSettings& a, const data::Cohort& cohort,
                                                    const DiagnosticsRun& run) {
  const PopulationResult& r = *run.result;
  DiagnosticsOptions o;
  o.vpc_replicates = a.vpc;
  o.seed = static_cast<std::uint64_t>(a.seed);
  o.binning = parse_vpc_bins(a.vpc_bins, o.time_bins);
  o.strata = strata_of(a.vpc_strata, cohort);
  o.strata_name = a.vpc_strata;
  o.psi_lo = run.fit->psi_lo, o.psi_hi = run.fit->psi_hi;
  o.threads = run.run->threads;
  o.comm = run.run->comm;
  if (run.run->lead && a.vpc > 0 && run.run->log) run.run->log("VPC, " + std::to_string(a.vpc) + " replicates");
  const PopulationDiagnostics d = diagnose_population(*run.patients, r, o);
  results::PopulationDiagnosticsTable t;
  t.cwres_method = "FOCE (Hooker 2007): V^-1/2 (observed - (IPRED - A eta)), V = A Omega A' + sigma^2 I, symmetric root";
  t.pred_sim = d.pred_sim, t.cwres = d.cwres, t.iwres = d.iwres, t.vpc_bin = d.vpc_bin;
  t.patient_message = d.message;
  t.eta_shrinkage_sd = d.eta_shrinkage_sd, t.eta_shrinkage_var = d.eta_shrinkage_var, t.omega_rse = d.omega_rse;
  t.theta_rse = d.theta_rse;
  t.eps_shrinkage = d.eps_shrinkage, t.sigma_rse = d.sigma_rse, t.condition_number = d.condition_number;
  t.simulations = d.simulations;
  t.vpc_replicates = a.vpc, t.vpc_seed = a.seed, t.vpc_binning = a.vpc_bins, t.vpc_strata = a.vpc_strata;
  if (a.vpc > 0) fill_vpc(d, t);
  if (a.bootstrap > 0) run_bootstrap(a, run, t);
  return t;
}

std::string random_label(const PopulationCandidate& s, std::span<const ParamInfo> table) {
  std::string out;
  for (int i : s.random) out += (out.empty() ? "" : ",") + std::string(table[i].name);
  return out;
}

// The fitted population's values, shared parameters and patients as /population writes them.
struct TableInput {
  const PopulationResult& r;
  const PopulationCandidate& s;
  std::span<const ParamInfo> table;
  const data::Cohort& cohort;
  const PopulationSettings& a;
  const std::string& model;
};

// The typical value of each patient's random parameters with its 95 % band from Cov(beta), and
// its readings' observed, IPRED and PRED values.
void patient_rows(const TableInput& in, const std::vector<std::vector<size_t>>& beta_of, results::PopulationTable& t) {
  const auto& pts = in.cohort.patients;
  const size_t R = in.s.random.size(), T = t.theta.size();
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& pr = in.r.patients[i];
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
      std::vector<double> x(T, 0.0);
      x[beta_of[j][0]] = 1;
      for (size_t k = 0; k < in.s.cov->terms(j).size(); ++k) x[beta_of[j][k + 1]] = in.s.cov->value(i, j, k);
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
}

results::PopulationTable to_table(const TableInput& in) {
  const PopulationResult& r = in.r;
  const PopulationCandidate& s = in.s;
  results::PopulationTable t;
  const size_t R = s.random.size();
  t.model = in.model;
  t.site = in.a.site.empty() ? "manifest" : in.a.site;
  t.method = "FOCE-I";
  t.message = r.message;
  t.converged = r.converged;
  t.sigma_known = in.a.sigma > 0;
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
    const std::string n = in.table[s.random[j]].name;
    beta_of[j].push_back(b);
    add_theta(n + ":intercept", "covariate", n, "intercept", r.beta[b], r.beta_se[b]), ++b;
    for (const auto& term : s.cov->terms(j)) {
      beta_of[j].push_back(b);
      add_theta(n + ":" + term.label, "covariate", n, term.formula.text(), r.beta[b], r.beta_se[b]), ++b;
    }
  }
  for (size_t k = 0; k < s.shared.size(); ++k) {
    const std::string n = in.table[s.shared[k]].name;
    add_theta(n, "shared", n, "log value", r.phi[k], r.phi_se[k]);
  }
  t.theta_cov = r.gamma_cov;
  for (size_t j = 0; j < R; ++j) {
    t.random_names.push_back(in.table[s.random[j]].name);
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
  t.omega_structure = s.omega_block.empty() ? "diagonal" : in.a.omega == "full" ? "full" : "block";
  t.omega_matrix = r.omega_cov;
  t.omega_correlation = r.omega_corr;
  t.omega_correlation_se = r.omega_corr_se;
  patient_rows(in, beta_of, t);
  return t;
}

// /population/selection: every candidate's fit, and likelihood-ratio tests of every nested pair:
// the smaller's random set inside the larger's, and its estimated parameters (random or shared)
// inside the larger's, fewer of them. A random effect the larger adds is tested on its
// variance's boundary (0): the chi-square p is then conservative (the true null distribution is
// a mixture with a point mass at 0).
void selection_table(const std::vector<PopulationCandidate>& specs, const std::vector<PopulationResult>& fits, size_t best,
                     results::PopulationTable& t) {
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
  auto inside = [](const std::vector<int>& x, const std::vector<int>& y) {
    return std::all_of(x.begin(), x.end(), [&](int i) { return contains(y, i); });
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
      t.lrt_p_value.push_back(chi2_survival(std::max(stat, 0.0), df));
    }
}

}  // namespace

VpcBinning parse_vpc_bins(const std::string& text, int& n, const std::string& setting) {
  if (text == "reading") return VpcBinning::reading;
  if (text.rfind("time:", 0) == 0) {
    try {
      std::size_t used = 0;
      n = std::stoi(text.substr(5), &used);
      if (used == text.size() - 5 && n >= 1) return VpcBinning::time;
    } catch (const std::exception&) {
    }
  }
  throw InputError(setting + " " + text + ": must be reading or time:N with N >= 1");
}

// A VPC stratum needs enough patients for its percentiles; a continuous column has a value per
// patient and belongs binned into a column of its own first.
constexpr std::size_t kMaxStrata = 20;

// A numeric column's label is its value's shortest text (1 and 1.0 are one stratum), a text
// column's the cell; an empty cell is the stratum "missing".
std::vector<std::string> strata_of(const std::string& column, const data::Cohort& cohort, const std::string& setting) {
  std::vector<std::string> out;
  if (column.empty()) return out;
  const auto& extra = cohort.extra_columns;
  const auto it = std::find(extra.begin(), extra.end(), column);
  if (column == "sex" || column == "site" || column == "age") {
    for (const auto& p : cohort.patients)
      out.push_back(column == "sex" ? std::string(1, p.sex) : column == "site" ? p.site : shortest(p.age));
  } else if (it == extra.end()) {
    std::string known = "sex, site, age";
    for (const auto& c : extra) known += ", " + c;
    throw InputError(setting + " " + column + ": column '" + column + "' is not in the manifest " + cohort.source +
                     " (columns to stratify by: " + known + ")");
  } else {
    const std::size_t k = static_cast<std::size_t>(it - extra.begin());
    std::vector<double> value;
    try {
      value = data::numeric_column(cohort, column, "");
    } catch (const InputError&) {  // a text column: its cells are the labels
    }
    for (std::size_t i = 0; i < cohort.patients.size(); ++i) {
      const std::string& cell = cohort.patients[i].extra[k];
      out.push_back(cell.empty() ? "missing" : value.empty() ? cell : shortest(value[i]));
    }
  }
  const std::set<std::string> distinct(out.begin(), out.end());
  if (distinct.size() > kMaxStrata)
    throw InputError(setting + " " + column + ": " + std::to_string(distinct.size()) + " distinct values in " +
                     cohort.source + ": at most " + std::to_string(kMaxStrata) +
                     " strata (a stratum needs many patients; bin a continuous column into a column of its own)");
  return out;
}

std::string ScmSettings::full_text() const {
  std::vector<studies::CovariateRelation> all = base;
  all.insert(all.end(), candidates.begin(), candidates.end());
  return studies::covariate_text(all);
}

std::string ScmSettings::model_text(const std::vector<std::size_t>& included, bool with_base) const {
  std::vector<studies::CovariateRelation> m = with_base ? base : std::vector<studies::CovariateRelation>{};
  for (std::size_t k : included) m.push_back(candidates.at(k));
  return studies::covariate_text(m);
}

PopulationJob::PopulationJob(const PopulationSettings& settings, SettingNames names) : s_(settings), names_(names) {
  resolve(names);
  read_candidates(names);
  record_config();
}

// The model, its parameter table, start, individual bounds, integrator and tolerances.
void PopulationJob::resolve(SettingNames names) {
  auto opt = [names](const char* key) { return setting(names, key); };
  // Candidates written RANDOM | SHARED name their own random sets: random is then optional.
  const bool random_in_candidates = !s_.candidates.empty() && s_.candidates.find('|') != std::string::npos;
  const std::string required =
      names == SettingNames::flags ? ": required with --population (on the command line or in --config)" : ": required";
  if (s_.cohort.empty()) throw InputError(opt("cohort") + required);
  if (s_.random.empty() && !random_in_candidates) throw InputError(opt("random") + required);
  const bool controller = s_.model == ModelKind::Controller;
  if (!controller && s_.model != ModelKind::ClosedLoop)
    throw InputError(opt("model") + " " + std::string(to_string(s_.model)) + ": must be closed-loop or controller");
  model_ = std::string(to_string(s_.model));
  table_ = controller ? models::Controller::params() : models::ClosedLoop::params();
  const std::vector<double> base = models::set_defaults(table_, model_, s_.parameter_set);
  p0_ = base;
  apply_assignments(table_, s_.sets, p0_, model_);
  for (size_t i = 0; i < table_.size(); ++i) bounds_.push_back({base[i] / kPopBoundFactor, base[i] * kPopBoundFactor});
  for (const auto& [name, lh] : s_.bounds) {
    const std::string what = opt("bounds") + " " + name + "=" + shortest(lh.first) + ":" + shortest(lh.second);
    const int i = find_param(table_, name);
    if (i < 0) throw InputError(what + ": unknown parameter (known: " + param_names(table_) + ")");
    if (!(lh.first > 0 && lh.second > lh.first)) throw InputError(what + ": must be 0 < LOW < HIGH");
    bounds_[i] = lh;
  }
  if (!s_.site.empty() && !data::is_site(s_.site)) throw InputError(opt("site") + " " + s_.site + ": must be ao or sa");
  if (!(s_.until > 0)) throw InputError(opt("until") + ": must be > 0 s");
  if (!(s_.sigma >= 0)) throw InputError(opt("sigma") + " " + shortest(s_.sigma) + ": must be >= 0 mmHg (0 = estimated)");
  integrator_ = s_.integrator.value_or(controller ? Integrator::cvodes : Integrator::lanes);
  if (integrator_ != Integrator::lanes && integrator_ != Integrator::cvodes)
    throw InputError(opt("integrator") + " " + std::string(to_string(integrator_)) + ": must be lanes or cvodes");
  check_lanes_applies(integrator_, s_.model, opt("integrator"));
  const double def_tol = integrator_ == Integrator::lanes ? 1e-5 : 1e-6;
  co_.rtol = std::isnan(s_.rtol) ? def_tol : s_.rtol;
  co_.atol = std::isnan(s_.atol) ? def_tol : s_.atol;
  co_.validate();
}

// The candidates (each the random parameters plus shared ones, or RANDOM | SHARED), the
// manifest, the covariate terms of each candidate's random set, and the diagnostics settings.
void PopulationJob::read_candidates(SettingNames names) {
  auto opt = [names](const char* key) { return setting(names, key); };
  const std::string random_flag = opt("random") + " " + s_.random, fixed_flag = opt("fixed") + " " + s_.fixed;
  const std::vector<int> random = param_indices(table_, split_top_level(s_.random, ','), random_flag, model_);
  std::vector<std::pair<std::vector<int>, std::vector<int>>> sets;  // (random, shared) per candidate
  if (s_.candidates.empty()) {
    if (random.empty()) throw InputError(opt("random") + " \"" + s_.random + "\": names no parameter (e.g. " + opt("random") + " K2)");
    sets.emplace_back(random, param_indices(table_, split_top_level(s_.fixed, ','), fixed_flag, model_));
  } else {
    if (!s_.fixed.empty()) throw InputError(fixed_flag + ": not used with " + opt("candidates") + " (each candidate names its set)");
    const std::vector<std::string> candidates = split_top_level(s_.candidates, ';');
    if (candidates.empty())
      throw InputError(opt("candidates") + " \"" + s_.candidates +
                       "\": names no candidate (free sets separated by ';', e.g. \"K2,k_v; K2,k_w\")");
    for (const auto& c : candidates) {
      const std::string where = opt("candidates") + " \"" + c + "\"";
      const auto bar = c.find('|');
      if (bar != std::string::npos) {
        if (c.find('|', bar + 1) != std::string::npos) throw InputError(where + ": expected RANDOM | SHARED (one '|')");
        const auto rnd = param_indices(table_, split_top_level(c.substr(0, bar), ','), where, model_);
        if (rnd.empty()) throw InputError(where + ": at least one random-effect parameter before '|'");
        sets.emplace_back(rnd, param_indices(table_, split_top_level(c.substr(bar + 1), ','), where, model_));
        continue;
      }
      if (random.empty()) throw InputError(where + ": needs " + opt("random") + ", or RANDOM | SHARED");
      const std::vector<int> all = param_indices(table_, split_top_level(c, ','), where, model_);
      std::vector<int> shared;
      for (int i : all)
        if (!contains(random, i)) shared.push_back(i);
      for (int i : random)
        if (!contains(all, i)) throw InputError(where + ": must contain the random-effect parameter(s) " + s_.random);
      sets.emplace_back(random, shared);
    }
  }
  // Every parameter random in some candidate: the covariate rules and omega blocks may name it.
  std::vector<int> any_random;
  for (const auto& [rnd, sh] : sets)
    for (int i : rnd)
      if (!contains(any_random, i)) any_random.push_back(i);
  // The manifest first: covariate terms may name its columns. The rules are checked once over
  // every parameter random in some candidate; a candidate keeps the rules of its own random set.
  cohort_ = data::read_cohort(s_.cohort);
  const auto names_of = [this](const std::vector<int>& idx) {
    std::vector<std::string> out;
    for (int i : idx) out.emplace_back(table_[i].name);
    return out;
  };
  covariates_.emplace_back(s_.covariates, names_of(any_random), s_.random, cohort_);
  read_scm(names, names_of(random));
  const auto covariates_of = [&](const std::vector<int>& rnd) -> const studies::PopulationCovariates* {
    if (rnd == any_random) return &covariates_.front();
    const std::vector<std::string> names = names_of(rnd);
    std::string text;
    for (const auto& rule : split_top_level(s_.covariates, ';')) {
      const auto colon = rule.find(':');
      const auto name = split_top_level(rule.substr(0, colon), ',');
      if (!name.empty() && std::find(names.begin(), names.end(), name.front()) != names.end())
        text += (text.empty() ? "" : "; ") + rule;
    }
    std::string label;
    for (const auto& n : names) label += (label.empty() ? "" : ",") + n;
    return &covariates_.emplace_back(text, names, label, cohort_);
  };
  for (int i : any_random)
    if (!(p0_[i] >= bounds_[i].first && p0_[i] <= bounds_[i].second))
      throw InputError(std::string(table_[i].name) + "=" + shortest(p0_[i]) + ": start outside its bounds");
  for (const auto& [rnd, sh] : sets) {
    for (int i : sh)
      if (contains(rnd, i))
        throw InputError(opt("fixed") + ": " + std::string(table_[i].name) + " is already a random-effect parameter (" +
                         opt("random") + ")");
    PopulationCandidate s{rnd, sh, covariates_of(rnd), "", parse_omega(s_.omega, table_, rnd, any_random, opt("omega"))};
    for (int i : rnd) {
      if (!s.name.empty()) s.name += ',';
      s.name += table_[i].name;
    }
    const bool own = rnd != random;  // RANDOM | SHARED written: the label shows the split
    if (own) s.name += sh.empty() ? " |" : " | ";
    for (size_t k = 0; k < sh.size(); ++k) s.name += (own && k == 0 ? "" : ",") + std::string(table_[sh[k]].name);
    candidates_.push_back(std::move(s));
  }
  // The diagnostics' settings, refused before the (long) fit.
  int n = 0;
  parse_vpc_bins(s_.vpc_bins, n, opt("vpc_bins"));
  strata_of(s_.vpc_strata, cohort_, opt("vpc_strata"));
  if (s_.vpc == 1)
    throw InputError(opt("vpc") + " 1: a VPC needs at least 2 replicates (its bands are spreads over replicates)");
  if (!s_.vpc_strata.empty() && s_.vpc == 0) throw InputError(opt("vpc_strata") + " " + s_.vpc_strata + ": needs " + opt("vpc") + " N");
  check_predict_settings(s_, false, names_);
  if (s_.bootstrap > 0 && cohort_.patients.size() < 2)
    throw InputError(opt("bootstrap") + " " + std::to_string(s_.bootstrap) + ": cannot start, " + cohort_.source +
                     " has 1 patient (case resampling needs at least 2: every replicate would be the fit's own data)");
}

// scm: every relation checked now against the manifest; its exclusions apply to every model.
void PopulationJob::read_scm(SettingNames names, const std::vector<std::string>& random) {
  if (s_.scm.empty()) return;
  auto opt = [names](const char* key) { return setting(names, key); };
  const std::string where = opt("scm") + " " + s_.scm;
  if (!s_.candidates.empty())
    throw InputError(where + ": not used with " + opt("candidates") + " (the search varies the covariates of one free set)");
  scm_.base = studies::covariate_relations(s_.covariates, opt("covariates"));
  scm_.candidates = studies::covariate_relations(s_.scm, opt("scm"));
  for (const auto& r : scm_.candidates)
    if (std::find(scm_.base.begin(), scm_.base.end(), r) != scm_.base.end())
      throw InputError(where + ": " + r.label() + " is already in " + opt("covariates") + " (the base model): nothing to test");
  scm_.options.validate();
  scm_all_ = &covariates_.emplace_back(scm_.full_text(), random, s_.random, cohort_, opt("scm"));
}

// The resolved configuration (a fit.toml that reruns this fit) and the hash of it with every
// input file's bytes.
void PopulationJob::record_config() {
  const PopulationSettings& a = s_;
  std::ostringstream cfg;
  cfg << "model = " << studies::toml_quoted(model_) << "\ncohort = " << studies::toml_quoted(a.cohort)
      << "\npopulation = true\nrandom = " << studies::toml_quoted(a.random) << "\nfixed = " << studies::toml_quoted(a.fixed)
      << "\ncovariates = " << studies::toml_quoted(a.covariates) << "\ncandidates = " << studies::toml_quoted(a.candidates)
      << "\nscm = " << studies::toml_quoted(a.scm)
      << "\nomega = " << studies::toml_quoted(a.omega.empty() ? "diagonal" : a.omega)
      << "\nlaplace_check = " << (a.laplace_check ? "true" : "false")
      << (a.predict_from.empty() ? "" : "\npredict_from = " + studies::toml_quoted(a.predict_from))
      << "\nsite = \"" << (a.site.empty() ? "manifest" : a.site) << "\"\nsigma = " << shortest(a.sigma)
      << "\nintegrator = \"" << to_string(integrator_) << "\"\nrtol = " << shortest(co_.rtol)
      << "\natol = " << shortest(co_.atol) << "\nuntil = " << (std::isfinite(a.until) ? shortest(a.until) : "inf")
      << "\nvpc = " << a.vpc << "\nvpc_strata = " << studies::toml_quoted(a.vpc_strata)
      << "\nvpc_bins = " << studies::toml_quoted(a.vpc_bins) << "\nbootstrap = " << a.bootstrap << "\nseed = " << a.seed
      << "\n[bounds]\n";
  for (const PopulationCandidate& s : candidates_)
    for (int i : s.random) cfg << table_[i].name << " = [" << shortest(bounds_[i].first) << ", " << shortest(bounds_[i].second) << "]\n";
  cfg << "[params]\n";
  for (size_t i = 0; i < table_.size(); ++i) cfg << table_[i].name << " = " << shortest(p0_[i]) << "  # " << table_[i].unit << "\n";
  config_ = cfg.str();
  std::string hashed = config_ + "\nmanifest " + content_hash(a.cohort);
  for (const auto& p : cohort_.patients)
    hashed += "\n" + p.id + " " + content_hash(p.inputs_path) + " " + content_hash(p.measurements_path);
  settings_hash_ = text_hash(hashed);
}

results::OutputSpec PopulationJob::output_spec(const std::string& out, bool force, const std::string& config_file) const {
  results::OutputSpec spec;
  spec.path = out;
  spec.group = std::string(results::schema::kPopulation);
  spec.force = force;
  spec.inputs = {s_.cohort};
  if (!config_file.empty()) spec.inputs.push_back(config_file);
  for (const auto& p : cohort_.patients) spec.inputs.push_back(p.inputs_path.string()), spec.inputs.push_back(p.measurements_path.string());
  spec.kind = results::OutputSpec::Kind::Incremental;  // OUT.part keeps the checkpoints a --resume continues from
  return spec;
}

std::optional<results::File> PopulationJob::open(results::Output& output, bool resume, const std::string& engine_version,
                                                 const std::string& command_line, const PopulationLog& log) const {
  auto say = [&log](const std::string& s) {
    if (log) log(s);
  };
  check_predict_settings(s_, resume, names_);
  const std::string flag = setting(names_, "resume");  // --resume or resume
  const results::RootInfo root{engine_version, command_line, config_, {}};
  auto refuse_if_other = [&](const results::File& f) {
    if (results::population_progress_hash(f) == settings_hash_) return;
    const std::string diff = config_differences(f.read_root_info().config, config_);
    throw InputError(f.path() + ": " + flag + ": " + (diff.empty() ? "the cohort's files changed" : "settings differ: " + diff) +
                     " since the file was written (rerun without " + flag + " to start over)");
  };
  if (!resume) {
    if (output.has_part()) say("replacing " + output.temp() + " of an earlier run (" + flag + " would continue it)");
    return output.create(root);
  }
  if (!output.has_part()) {
    if (std::filesystem::exists(output.target())) {
      refuse_if_other(results::File::open(output.target(), results::Mode::ReadOnly));
      say(flag + ": " + output.target() + " is complete, nothing to do");
      return std::nullopt;
    }
    say(flag + ": no " + output.temp() + " yet, starting the fit");
    return output.create(root);
  }
  // A .part without a checkpoint (the run stopped before its first outer iteration, or while
  // creating the file) holds nothing to continue: --resume starts over rather than refusing.
  std::optional<results::File> file;
  std::string unusable;
  try {
    file.emplace(output.resume());
    if (results::population_progress_hash(*file).empty() && !file->exists(std::string(results::schema::kPopulation)))
      unusable = "it holds no checkpoint yet: the run stopped before its first outer iteration";
  } catch (const InputError& e) {
    unusable = e.what();
  }
  if (!unusable.empty()) {
    file.reset();
    say(flag + ": " + output.temp() + " cannot be continued (" + unusable + "): starting the fit anew");
    return output.create(root);
  }
  refuse_if_other(*file);
  if (file->exists(std::string(results::schema::kPopulation))) {  // killed between writing and renaming
    output.commit(*file);
    say(flag + ": the fit in " + output.temp() + " was finished -> " + output.target());
    return std::nullopt;
  }
  return file;
}

PopulationOptions PopulationJob::options(const PopulationCandidate& s, const PopulationRun& run) const {
  PopulationOptions o;
  for (size_t j = 0; j < s.random.size(); ++j) {
    const std::string n = table_[s.random[j]].name;
    o.random_names.push_back(n);
    o.beta_names.push_back(n + ":intercept");
    o.beta0.push_back(std::log(p0_[s.random[j]]));
    for (const auto& t : s.cov->terms(j)) o.beta_names.push_back(n + ":" + t.label), o.beta0.push_back(0.0);
    o.omega0.push_back(0.5);
    o.psi_lo.push_back(std::log(bounds_[s.random[j]].first));
    o.psi_hi.push_back(std::log(bounds_[s.random[j]].second));
  }
  for (int k : s.shared) o.shared_names.push_back(table_[k].name), o.phi0.push_back(std::log(p0_[k]));
  o.omega_block = s.omega_block;
  o.newton_check = s_.laplace_check;
  o.sigma = s_.sigma;
  o.threads = run.threads;
  o.comm = run.comm;
  return o;
}

std::vector<PopulationPatient> PopulationJob::patients(const PopulationCandidate& s) const {
  const auto& pts = cohort_.patients;
  std::vector<int> idx = s.random;
  idx.insert(idx.end(), s.shared.begin(), s.shared.end());
  const std::size_t B = s.cov->n_coefficients();
  std::vector<PopulationPatient> out;
  for (size_t i = 0; i < pts.size(); ++i) {
    // X_i: row j holds 1 and the terms of random parameter j in its block of beta.
    std::vector<double> X = s.cov->design(i);
    if (X.size() != s.random.size() * B) throw LibraryError("population design of " + pts[i].id + " has the wrong size");
    auto make = [this, i, idx, missing = s.cov->missing(i)]() -> std::unique_ptr<PatientModel> {
      if (!missing.empty()) throw InputError(missing);  // excluded with this reason (no covariate value)
      const data::Patient& p = cohort_.patients[i];
      std::unique_ptr<Problem> pb;
      if (s_.model == ModelKind::Controller) {
        pb = make_controller_problem(p, co_, s_.until);
      } else {
        const data::PatientData d = data::load_patient(p, cohort_.source);
        pb = make_closed_loop_problem(d, s_.site.empty() ? p.site : s_.site, co_, s_.until, integrator_);
      }
      return make_problem_model(std::move(pb), p0_, idx);
    };
    out.push_back({make, std::move(X)});
  }
  return out;
}

namespace {

// run.stop ended a model's fit within the stepwise search: unwinds run_scm.
struct ScmStopped {};

// What a covariate model's population fit tells the search.
ScmFit scm_fit_of(const PopulationResult& r) {
  ScmFit f;
  f.ok = r.n_patients_used > 0 && std::isfinite(r.m2ll);
  f.m2ll = r.m2ll, f.n_params = r.n_params, f.n_obs = r.n_obs, f.converged = r.converged;
  f.message = f.ok ? r.message : "no patient could be evaluated" + (r.message.empty() ? "" : ": " + r.message);
  return f;
}

results::PopulationScmTable scm_table(const ScmResult& r, const ScmSettings& s) {
  results::PopulationScmTable t;
  std::vector<std::size_t> all(s.candidates.size());
  for (std::size_t k = 0; k < all.size(); ++k) all[k] = k;
  t.candidates = s.model_text(all, false);
  t.base = studies::covariate_text(s.base);
  t.forward_model = s.model_text(r.forward_model);
  t.final_model = s.model_text(r.final_model);
  t.p_forward = s.options.p_forward, t.p_backward = s.options.p_backward;
  t.models_fitted = r.models_fitted;
  for (const auto& st : r.steps) {
    t.phase.emplace_back(to_string(st.phase));
    t.step.push_back(st.step);
    t.relation.push_back(st.relation < 0 ? "" : s.candidates[static_cast<std::size_t>(st.relation)].label());
    t.model.push_back(s.model_text(st.model));
    t.m2ll_reference.push_back(st.m2ll_reference), t.m2ll.push_back(st.m2ll), t.delta.push_back(st.delta);
    t.df.push_back(st.df), t.p_value.push_back(st.p_value);
    t.accepted.push_back(st.accepted ? 1 : 0), t.usable.push_back(st.usable ? 1 : 0);
    t.message.push_back(st.message);
  }
  return t;
}

}  // namespace

bool PopulationJob::fit_candidate(const PopulationCandidate& s, std::size_t c, const PopulationRun& run, results::File* file,
                                  std::vector<PopulationResult>& fits) const {
  const auto& pts = cohort_.patients;
  const bool lead = run.lead;
  auto say = [&](const std::string& line) {
    if (lead && run.log) run.log(line);
  };
  PopulationOptions o = options(s, run);
  std::optional<PopulationCheckpoint> resume;
  if (lead) {
    say(std::to_string(pts.size()) + " patients, model " + model_ + ", free " + s.name + " (random " +
        random_label(s, table_) + "), " + std::to_string(run.threads) + " thread(s)" +
        (run.ranks > 1 ? " x " + std::to_string(run.ranks) + " MPI ranks" : ""));
    if (const auto t = results::read_population_checkpoint(*file, static_cast<std::int64_t>(c))) {
      resume = from_table(*t);
      say(setting(names_, "resume") + ": " + s.name + " continues from outer iteration " + std::to_string(resume->outer_iterations) +
          (resume->finished ? " (finished: outputs only)" : ""));
    }
    o.on_checkpoint = [file, this, c, n = pts.size()](const PopulationCheckpoint& ck) {
      results::write_population_checkpoint(*file, settings_hash_, static_cast<std::int64_t>(c), to_table(ck, n));
    };
    if (run.log)
      o.on_iteration = [&run](int it, double m2ll, double change, double factor, int halvings, double wall) {
        std::string how;
        if (factor != 1) how += ", step x" + significant(factor, 3);
        if (halvings > 0) how += ", step halved " + std::to_string(halvings) + "x";
        char line[200];
        std::snprintf(line, sizeof line, "iteration %d: -2LL %.4f, largest change %.3g SE%s, %.1f s", it, m2ll, change,
                      how.c_str(), wall);
        run.log(line);
      };
  }
  if (!s_.predict_from.empty())  // the file's values, not refitted: a finished checkpoint with every eta 0
    resume = predict_checkpoint(s_.predict_from, o, *s.cov, pts.size(), setting(names_, "predict_from"));
  o.resume = resume ? &*resume : nullptr;
  o.stop = run.stop;
  fits.push_back(fit_population(patients(s), o));
  if (fits.back().interrupted) return false;
  if (lead) {
    char line[64];
    std::snprintf(line, sizeof line, ": -2LL %.3f, AIC %.3f, ", fits.back().m2ll, fits.back().aic);
    say(s.name + line + fits.back().message);
  }
  return true;
}

bool PopulationJob::run(const PopulationRun& run, results::Output* output, results::File* file) const {
  const auto& pts = cohort_.patients;
  const bool lead = run.lead;
  auto say = [&](const std::string& s) {
    if (lead && run.log) run.log(s);
  };
  std::vector<PopulationResult> fits;
  // With scm, models[k], fits[k] and texts[k] are the k-th model the search fitted.
  std::deque<studies::PopulationCovariates> scm_cov;  // stable addresses: models point here
  std::deque<PopulationCandidate> models;
  std::vector<std::string> texts;
  std::optional<results::PopulationScmTable> scm_steps;
  size_t best = 0;  // every rank holds the same results, so chooses the same
  if (scm_all_) {
    std::vector<std::string> random;  // scm goes with one candidate: the random parameters
    for (int i : candidates_.front().random) random.emplace_back(table_[i].name);
    const auto one = [&](const std::vector<std::size_t>& included) {
      const std::string text = scm_.model_text(included);
      auto& cov = scm_cov.emplace_back(text, random, s_.random, cohort_);
      cov.exclude_missing_of(*scm_all_);
      models.push_back(candidates_.front());
      models.back().cov = &cov, models.back().name += " with covariates \"" + text + "\"";
      texts.push_back(text);
      if (!fit_candidate(models.back(), models.size() - 1, run, file, fits)) throw ScmStopped{};
      return scm_fit_of(fits.back());
    };
    ScmResult r;
    try {
      r = run_scm(scm_.candidates.size(), one, scm_.options);
    } catch (const ScmStopped&) {
      return false;
    }
    if (lead && run.log)
      for (const auto& st : r.steps)
        if (st.accepted) {
          char line[160];
          std::snprintf(line, sizeof line, " step %d: %s %s (delta -2LL %.3f, df %d, p %.3g)", st.step,
                        st.phase == ScmPhase::forward ? "added" : "removed",
                        scm_.candidates[static_cast<std::size_t>(st.relation)].label().c_str(), st.delta, st.df, st.p_value);
          run.log(setting(names_, "scm") + " " + to_string(st.phase) + line);
        }
    scm_steps = scm_table(r, scm_);
    best = static_cast<size_t>(std::find(texts.begin(), texts.end(), scm_steps->final_model) - texts.begin());
  } else {
    for (size_t c = 0; c < candidates_.size(); ++c)
      if (!fit_candidate(candidates_[c], c, run, file, fits)) return false;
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
    throw InputError(s_.cohort + ": no patient could be evaluated" + (why.empty() ? "" : why + ")") + "; nothing written");
  }
  // Diagnostics of the chosen fit (fitting/population_diagnostics.hpp), on every rank.
  const PopulationCandidate& chosen = scm_steps ? models[best] : candidates_[best];
  const std::vector<PopulationPatient> chosen_patients = patients(chosen);
  const PopulationOptions chosen_options = options(chosen, run);
  const DiagnosticsRun drun{&chosen_patients, &chosen_options, &fits[best], &run, lead ? file : nullptr, settings_hash_};
  results::PopulationDiagnosticsTable diagnostics = run_diagnostics(s_, cohort_, drun);
  covariate_table(chosen, cohort_, diagnostics);
  if (!lead) return true;  // the lead writes
  results::PopulationTable t = to_table(TableInput{fits[best], chosen, table_, cohort_, s_, model_});
  t.diagnostics = &diagnostics;
  if (scm_steps) t.scm = &*scm_steps;
  if (!s_.candidates.empty()) selection_table(candidates_, fits, best, t);
  results::write_population(*file, t);
  output->commit(*file);
  say(std::to_string(t.n_patients_used) + " of " + std::to_string(pts.size()) + " patients used -> " + output->target());
  return true;
}

}  // namespace cvsid::fitting
