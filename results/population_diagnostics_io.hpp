// /population/diagnostics of docs/schema.md (cvsid fit --population): goodness of fit per
// reading (CWRES, IWRES, the model's PRED), shrinkage, relative standard errors, the
// covariance's condition number, the visual predictive check and the bootstrap, as plain tables
// (fitting/population_job.cpp fills them from fitting/population_diagnostics.hpp). Written by
// write_population inside /population when PopulationTable::diagnostics is set. The bootstrap's
// replicates are also checkpointed to /population_progress/bootstrap (`--resume`).
// Subgroup attribute `diagnostics_version` (kPopulationDiagnosticsVersion) versions the layout.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "results/h5file.hpp"

namespace cvsid::results {

inline constexpr std::int64_t kPopulationDiagnosticsVersion = 1;

struct PopulationDiagnosticsTable {
  std::string cwres_method;
  // readings (M, the order of /population/readings)
  std::vector<double> pred_sim, cwres, iwres;
  std::vector<std::int64_t> vpc_bin;
  // patients (N): why a patient has no diagnostics ("" if it has); covariates (N, C) by name
  std::vector<std::string> patient_message, covariate_names;
  std::vector<double> covariates;
  // precision and shrinkage
  std::vector<double> eta_shrinkage_sd, eta_shrinkage_var, omega_rse;  // (R)
  std::vector<double> theta_rse;                                      // (T)
  double eps_shrinkage = 0, sigma_rse = 0, condition_number = 0;
  std::int64_t simulations = 0;
  // VPC (V bins, K replicates); empty without --vpc
  std::int64_t vpc_replicates = 0, vpc_seed = 0;
  std::string vpc_binning, vpc_strata;
  double vpc_coverage90 = 0;
  std::vector<std::string> vpc_stratum, vpc_kind;                               // (V)
  std::vector<std::int64_t> vpc_stage, vpc_n_obs;                               // (V)
  std::vector<double> vpc_time_lo, vpc_time_hi, vpc_time_median, vpc_inside90;  // (V)
  std::vector<double> vpc_observed, vpc_sim_low, vpc_sim_median, vpc_sim_high;  // (V, 3): 5th/50th/95th percentile
  std::vector<double> vpc_replicate;                                            // (V, K, 3)
  // bootstrap (P parameters, S replicates); empty without --bootstrap
  std::int64_t bootstrap_seed = 0, bootstrap_n_used = 0;
  std::vector<std::string> bootstrap_names;                                       // (P)
  std::vector<double> bootstrap_low, bootstrap_median, bootstrap_high;            // (P)
  std::vector<double> bootstrap_estimate_full, asymptotic_low, asymptotic_high;  // (P) the fit's
  std::vector<std::int64_t> bootstrap_index, bootstrap_converged;                 // (S)
  std::vector<std::int64_t> bootstrap_sample;                                     // (S, N)
  std::vector<double> bootstrap_estimate, bootstrap_m2ll;                         // (S, P), (S)
  std::vector<std::string> bootstrap_message;                                     // (S)
};

// Writes group g (which must not exist): /population/diagnostics from write_population.
// std::invalid_argument when the table's shapes disagree.
void write_population_diagnostics(File& f, const std::string& g, const PopulationDiagnosticsTable& t);

// One bootstrap replicate as /population_progress/bootstrap/replicate_BBBBBB keeps it, its
// attribute `complete` written last and flushed (a group without it is ignored).
struct BootstrapReplicateRow {
  std::int64_t index = 0;
  std::vector<std::int64_t> sample;
  bool converged = false;
  std::string message;
  std::vector<double> estimate;
  double m2ll = 0;
};
// settings_hash as write_population_checkpoint (the group's attribute, set on first use).
void write_bootstrap_replicate(File& f, const std::string& settings_hash, const BootstrapReplicateRow& row);
// Every complete replicate in the file, by index.
std::vector<BootstrapReplicateRow> read_bootstrap_replicates(const File& f);

}  // namespace cvsid::results
