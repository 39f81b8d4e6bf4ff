#include "cli/population_diagnostics.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

#include "core/error.hpp"
#include "core/format.hpp"
#include "fitting/population_diagnostics.hpp"

namespace cvsid::cli {

namespace {

constexpr double kZ95 = 1.959963984540054;

// --vpc-bins reading | time:N
fitting::VpcBinning parse_bins(const std::string& text, int& n) {
  if (text == "reading") return fitting::VpcBinning::reading;
  if (text.rfind("time:", 0) == 0) {
    try {
      std::size_t used = 0;
      n = std::stoi(text.substr(5), &used);
      if (used == text.size() - 5 && n >= 1) return fitting::VpcBinning::time;
    } catch (const std::exception&) {
    }
  }
  throw InputError("--vpc-bins " + text + ": must be reading or time:N with N >= 1");
}

// A VPC stratum needs enough patients for its percentiles; a continuous column has a value per
// patient and belongs binned into a column of its own first.
constexpr std::size_t kMaxStrata = 20;

// One stratum label per patient from a manifest column: sex, site, age or any extra column. A
// numeric column's label is its value's shortest text (1 and 1.0 are one stratum), a text
// column's the cell; an empty cell is the stratum "missing".
std::vector<std::string> strata_of(const std::string& column, const data::Cohort& cohort) {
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
    throw InputError("--vpc-strata " + column + ": column '" + column + "' is not in the manifest " + cohort.source +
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
    throw InputError("--vpc-strata " + column + ": " + std::to_string(distinct.size()) + " distinct values in " +
                     cohort.source + ": at most " + std::to_string(kMaxStrata) +
                     " strata (a stratum needs many patients; bin a continuous column into a column of its own)");
  return out;
}

void fill_vpc(const fitting::PopulationDiagnostics& d, results::PopulationDiagnosticsTable& t) {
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
void asymptotic(const fitting::PopulationResult& r, bool sigma_known, std::vector<double>& lo, std::vector<double>& hi) {
  auto lin = [&](double v, double se) { lo.push_back(v - kZ95 * se), hi.push_back(v + kZ95 * se); };
  auto logs = [&](double v, double se) { lo.push_back(v * std::exp(-kZ95 * se / v)), hi.push_back(v * std::exp(kZ95 * se / v)); };
  for (std::size_t k = 0; k < r.beta.size(); ++k) lin(r.beta[k], r.beta_se[k]);
  for (std::size_t k = 0; k < r.phi.size(); ++k) lin(r.phi[k], r.phi_se[k]);
  for (std::size_t j = 0; j < r.omega.size(); ++j) logs(r.omega[j], r.omega_se[j]);
  if (!sigma_known) logs(r.sigma, r.sigma_se);
}

results::BootstrapReplicateRow row_of(const fitting::BootstrapReplicate& b) {
  return {b.index, b.sample, b.converged, b.message, b.estimate, b.m2ll};
}
fitting::BootstrapReplicate replicate_of(const results::BootstrapReplicateRow& r) {
  fitting::BootstrapReplicate b;
  b.index = static_cast<int>(r.index), b.sample = r.sample, b.converged = r.converged, b.message = r.message;
  b.estimate = r.estimate, b.m2ll = r.m2ll;
  return b;
}

void run_bootstrap(const FitArgs& a, const DiagnosticsRun& run, results::PopulationDiagnosticsTable& t) {
  const fitting::PopulationResult& r = *run.result;
  fitting::BootstrapOptions bo;
  bo.replicates = a.bootstrap;
  bo.seed = static_cast<std::uint64_t>(a.seed);
  bo.threads = run.threads;
  bo.comm = run.comm;
  if (run.lead && run.file) {
    for (const auto& row : results::read_bootstrap_replicates(*run.file)) bo.done.push_back(replicate_of(row));
    if (!bo.done.empty())
      std::fprintf(stderr, "cvsid fit --population: --resume: %zu bootstrap replicate(s) already done\n", bo.done.size());
    bo.on_replicate = [&](const fitting::BootstrapReplicate& b) {
      results::write_bootstrap_replicate(*run.file, run.settings_hash, row_of(b));
      std::fprintf(stderr, "cvsid fit --population: bootstrap replicate %d/%d: %s\n", b.index + 1, a.bootstrap,
                   b.converged ? "converged" : b.message.c_str());
    };
  }
  const auto reps = fitting::bootstrap_population(*run.patients, *run.fit, r, bo);
  const bool sigma_known = run.fit->sigma > 0;
  t.bootstrap_names = fitting::bootstrap_param_names(*run.fit);
  const auto s = fitting::summarise_bootstrap(reps, t.bootstrap_names.size());
  t.bootstrap_seed = a.seed, t.bootstrap_n_used = s.n_used;
  t.bootstrap_low = s.low, t.bootstrap_median = s.median, t.bootstrap_high = s.high;
  t.bootstrap_estimate_full = fitting::estimate_vector(r, sigma_known);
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

}  // namespace

void check_diagnostics_args(const FitArgs& a, const data::Cohort& cohort) {
  int n = 0;
  parse_bins(a.vpc_bins, n);
  strata_of(a.vpc_strata, cohort);
  if (a.vpc == 1) throw InputError("--vpc 1: a VPC needs at least 2 replicates (its bands are spreads over replicates)");
  if (!a.vpc_strata.empty() && a.vpc == 0) throw InputError("--vpc-strata " + a.vpc_strata + ": needs --vpc N");
  if (a.bootstrap > 0 && cohort.patients.size() < 2)
    throw InputError("--bootstrap " + std::to_string(a.bootstrap) + ": cannot start, " + cohort.source +
                     " has 1 patient (case resampling needs at least 2: every replicate would be the fit's own data)");
}

results::PopulationDiagnosticsTable run_population_diagnostics(const FitArgs& a, const DiagnosticsRun& run) {
  const fitting::PopulationResult& r = *run.result;
  fitting::DiagnosticsOptions o;
  o.vpc_replicates = a.vpc;
  o.seed = static_cast<std::uint64_t>(a.seed);
  o.binning = parse_bins(a.vpc_bins, o.time_bins);
  o.strata = strata_of(a.vpc_strata, *run.cohort);
  o.strata_name = a.vpc_strata;
  o.psi_lo = run.fit->psi_lo, o.psi_hi = run.fit->psi_hi;
  o.threads = run.threads;
  o.comm = run.comm;
  if (run.lead && a.vpc > 0) std::fprintf(stderr, "cvsid fit --population: VPC, %d replicates\n", a.vpc);
  const fitting::PopulationDiagnostics d = fitting::diagnose_population(*run.patients, r, o);
  results::PopulationDiagnosticsTable t;
  t.cwres_method = "FOCE (Hooker 2007): V^-1/2 (observed - (IPRED - A eta)), V = A Omega A' + sigma^2 I, symmetric root";
  t.pred_sim = d.pred_sim, t.cwres = d.cwres, t.iwres = d.iwres, t.vpc_bin = d.vpc_bin;
  t.patient_message = d.message;
  t.covariate_names = run.covariate_names, t.covariates = run.covariates;
  t.eta_shrinkage_sd = d.eta_shrinkage_sd, t.eta_shrinkage_var = d.eta_shrinkage_var, t.omega_rse = d.omega_rse;
  t.theta_rse = d.theta_rse;
  t.eps_shrinkage = d.eps_shrinkage, t.sigma_rse = d.sigma_rse, t.condition_number = d.condition_number;
  t.simulations = d.simulations;
  t.vpc_replicates = a.vpc, t.vpc_seed = a.seed, t.vpc_binning = a.vpc_bins, t.vpc_strata = a.vpc_strata;
  if (a.vpc > 0) fill_vpc(d, t);
  if (a.bootstrap > 0) run_bootstrap(a, run, t);
  return t;
}

}  // namespace cvsid::cli
