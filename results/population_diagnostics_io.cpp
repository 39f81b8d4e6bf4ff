#include "results/population_diagnostics_io.hpp"

#include <cstdio>
#include <stdexcept>

#include "results/population_io.hpp"

namespace cvsid::results {

namespace {
void need(std::size_t got, std::size_t want, const char* what) {
  if (got != want)
    throw std::invalid_argument(std::string("write_population_diagnostics: ") + what + " has " + std::to_string(got) +
                                " values, expected " + std::to_string(want));
}
const std::string kBootstrapProgress = kPopulationProgress + "/bootstrap";

void write_vpc(File& f, const std::string& g, const PopulationDiagnosticsTable& t) {
  const std::size_t V = t.vpc_stratum.size(), K = static_cast<std::size_t>(t.vpc_replicates);
  for (const auto* v : {&t.vpc_time_lo, &t.vpc_time_hi, &t.vpc_time_median, &t.vpc_inside90}) need(v->size(), V, "vpc bins");
  for (const auto* v : {&t.vpc_observed, &t.vpc_sim_low, &t.vpc_sim_median, &t.vpc_sim_high}) need(v->size(), V * 3, "vpc percentiles");
  need(t.vpc_kind.size(), V, "vpc_kind");
  need(t.vpc_stage.size(), V, "vpc_stage");
  need(t.vpc_n_obs.size(), V, "vpc_n_obs");
  need(t.vpc_replicate.size(), V * K * 3, "vpc_replicate");
  const std::string v = g + "/vpc";
  f.create_group(v);
  f.write_attr_int(v, "replicates", t.vpc_replicates);
  f.write_attr_int(v, "seed", t.vpc_seed);
  f.write_attr_string(v, "binning", t.vpc_binning);
  f.write_attr_string(v, "strata", t.vpc_strata);
  f.write_attr_double(v, "coverage90", t.vpc_coverage90);
  f.write_doubles(v + "/percentiles", {5, 50, 95});
  f.write_strings(v + "/stratum", t.vpc_stratum);
  f.write_strings(v + "/kind", t.vpc_kind);
  f.write_ints(v + "/stage", t.vpc_stage);
  f.write_ints(v + "/n_obs", t.vpc_n_obs);
  f.write_doubles(v + "/time_s_low", t.vpc_time_lo);
  f.write_doubles(v + "/time_s_high", t.vpc_time_hi);
  f.write_doubles(v + "/time_s_median", t.vpc_time_median);
  f.write_doubles(v + "/inside90", t.vpc_inside90);
  f.write_doubles(v + "/observed", t.vpc_observed, {V, 3});
  f.write_doubles(v + "/simulated_low", t.vpc_sim_low, {V, 3});
  f.write_doubles(v + "/simulated_median", t.vpc_sim_median, {V, 3});
  f.write_doubles(v + "/simulated_high", t.vpc_sim_high, {V, 3});
  f.write_doubles(v + "/replicate", t.vpc_replicate, {V, K, 3});
}

void write_bootstrap(File& f, const std::string& g, const PopulationDiagnosticsTable& t, std::size_t N) {
  const std::size_t P = t.bootstrap_names.size(), S = t.bootstrap_index.size();
  for (const auto* v : {&t.bootstrap_low, &t.bootstrap_median, &t.bootstrap_high, &t.bootstrap_estimate_full,
                        &t.asymptotic_low, &t.asymptotic_high})
    need(v->size(), P, "bootstrap intervals");
  need(t.bootstrap_converged.size(), S, "bootstrap_converged");
  need(t.bootstrap_m2ll.size(), S, "bootstrap_m2ll");
  need(t.bootstrap_message.size(), S, "bootstrap_message");
  need(t.bootstrap_estimate.size(), S * P, "bootstrap_estimate");
  need(t.bootstrap_sample.size(), S * N, "bootstrap_sample");
  const std::string b = g + "/bootstrap";
  f.create_group(b);
  f.write_attr_int(b, "replicates", static_cast<std::int64_t>(S));
  f.write_attr_int(b, "seed", t.bootstrap_seed);
  f.write_attr_int(b, "n_used", t.bootstrap_n_used);
  f.write_strings(b + "/param_names", t.bootstrap_names);
  f.write_doubles(b + "/estimate", t.bootstrap_estimate_full);
  f.write_doubles(b + "/asymptotic_ci95_low", t.asymptotic_low);
  f.write_doubles(b + "/asymptotic_ci95_high", t.asymptotic_high);
  f.write_doubles(b + "/percentile_ci95_low", t.bootstrap_low);
  f.write_doubles(b + "/median", t.bootstrap_median);
  f.write_doubles(b + "/percentile_ci95_high", t.bootstrap_high);
  f.write_ints(b + "/replicate_index", t.bootstrap_index);
  f.write_ints(b + "/replicate_converged", t.bootstrap_converged);
  f.write_doubles(b + "/replicate_m2ll", t.bootstrap_m2ll);
  f.write_strings(b + "/replicate_message", t.bootstrap_message);
  f.write_doubles(b + "/replicate_estimate", t.bootstrap_estimate, {S, P});
  f.write_ints(b + "/replicate_sample", t.bootstrap_sample, {S, N});
}
}  // namespace

void write_population_diagnostics(File& f, const std::string& g, const PopulationDiagnosticsTable& t) {
  const std::size_t M = t.cwres.size(), N = t.patient_message.size(), C = t.covariate_names.size();
  const std::size_t R = t.eta_shrinkage_sd.size();
  for (const auto* v : {&t.pred_sim, &t.iwres}) need(v->size(), M, "readings");
  need(t.vpc_bin.size(), M, "vpc_bin");
  need(t.covariates.size(), N * C, "covariates");
  need(t.eta_shrinkage_var.size(), R, "eta_shrinkage_var");
  need(t.omega_rse.size(), R, "omega_rse");
  if (f.exists(g)) throw std::invalid_argument("write_population_diagnostics: " + g + " exists");
  f.create_group(g);
  f.write_attr_int(g, "diagnostics_version", kPopulationDiagnosticsVersion);
  f.write_attr_string(g, "cwres_method", t.cwres_method);
  f.write_attr_double(g, "eps_shrinkage", t.eps_shrinkage);
  f.write_attr_double(g, "sigma_rse", t.sigma_rse);
  f.write_attr_double(g, "condition_number", t.condition_number);
  f.write_attr_int(g, "n_simulations", t.simulations);
  f.write_doubles(g + "/pred_sim", t.pred_sim);
  f.write_doubles(g + "/cwres", t.cwres);
  f.write_doubles(g + "/iwres", t.iwres);
  f.write_ints(g + "/vpc_bin", t.vpc_bin);
  f.write_strings(g + "/patient_message", t.patient_message);
  f.write_strings(g + "/covariate_names", t.covariate_names);
  f.write_doubles(g + "/covariates", t.covariates, {N, C});
  f.write_doubles(g + "/eta_shrinkage_sd", t.eta_shrinkage_sd);
  f.write_doubles(g + "/eta_shrinkage_var", t.eta_shrinkage_var);
  f.write_doubles(g + "/omega_rse", t.omega_rse);
  f.write_doubles(g + "/theta_rse", t.theta_rse);
  if (t.vpc_replicates > 0) write_vpc(f, g, t);
  if (!t.bootstrap_names.empty()) write_bootstrap(f, g, t, N);
}

void write_bootstrap_replicate(File& f, const std::string& settings_hash, const BootstrapReplicateRow& row) {
  if (!f.exists(kPopulationProgress)) {
    f.create_group(kPopulationProgress);
    f.write_attr_string(kPopulationProgress, "settings_hash", settings_hash);
  } else if (f.read_attr_string(kPopulationProgress, "settings_hash") != settings_hash) {
    // The caller compares the settings before it resumes (population_progress_hash): a programming error.
    throw std::invalid_argument("write_bootstrap_replicate: the file's progress is of other settings");
  }
  char name[32];
  std::snprintf(name, sizeof name, "/replicate_%06lld", static_cast<long long>(row.index));
  std::string g = kBootstrapProgress + name;
  while (f.exists(g)) g += "+";  // a group a killed run left without its marker
  f.create_group(g);
  f.write_ints(g + "/sample", row.sample);
  f.write_doubles(g + "/estimate", row.estimate);
  f.write_attr_int(g, "index", row.index);
  f.write_attr_int(g, "converged", row.converged ? 1 : 0);
  f.write_attr_string(g, "message", row.message);
  f.write_attr_double(g, "m2ll", row.m2ll);
  f.write_attr_int(g, "complete", 1);  // last: the commit marker
  f.flush();
}

std::vector<BootstrapReplicateRow> read_bootstrap_replicates(const File& f) {
  std::vector<BootstrapReplicateRow> out;
  if (!f.exists(kBootstrapProgress)) return out;
  for (const std::string& name : f.list(kBootstrapProgress)) {
    const std::string g = kBootstrapProgress + "/" + name;
    bool complete = false;
    try {
      complete = f.read_attr_int(g, "complete") == 1;
    } catch (const std::exception&) {  // no marker: cut off by a crash
    }
    if (!complete) continue;
    BootstrapReplicateRow r;
    r.index = f.read_attr_int(g, "index");
    r.sample = f.read_ints(g + "/sample").data;
    r.estimate = f.read_doubles(g + "/estimate").data;
    r.converged = f.read_attr_int(g, "converged") == 1;
    r.message = f.read_attr_string(g, "message");
    r.m2ll = f.read_attr_double(g, "m2ll");
    if (!out.empty() && out.back().index == r.index) out.back() = std::move(r);  // a rewrite ("+") wins
    else out.push_back(std::move(r));
  }
  return out;
}

}  // namespace cvsid::results
