// The /population group of docs/schema.md (cvsid fit --population): population parameters with
// standard errors and intervals, random-effect sds, residual error, likelihood and information
// criteria, per-patient empirical-Bayes estimates with shrinkage and status, the readings with
// their population and individual predictions, and the free-set selection table. Plain tables
// in (fitting/population_job.cpp fills them from fitting/population.hpp); written whole once
// the fit is done. Group attribute `population_version` (kPopulationVersion) versions the
// layout; not thread-safe (results::File).
#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "results/h5file.hpp"
#include "results/population_diagnostics_io.hpp"

namespace cvsid::results {

// 2: m2ll_trace holds the Laplace objective at each accepted outer iteration (1: the linearised
// step's), step_halvings and step_extrapolation added. 3: omega_matrix, omega_correlation (+ se),
// the attribute omega_structure and step_newton added. 4: the subgroup scm (stepwise covariate
// modelling) added; nothing else changed.
inline constexpr std::int64_t kPopulationVersion = 4;

// /population/scm (docs/schema.md): every model stepwise covariate modelling tested (S steps).
struct PopulationScmTable {
  std::string candidates, base, forward_model, final_model;  // covariate texts ("K2: age; k_w: age")
  double p_forward = 0, p_backward = 0;
  std::int64_t models_fitted = 0;
  std::vector<std::string> phase, relation, model, message;   // (S)
  std::vector<std::int64_t> step, df, accepted, usable;       // (S)
  std::vector<double> m2ll_reference, m2ll, delta, p_value;   // (S)
};

struct PopulationTable {
  // attributes
  std::string model, site, method, message;
  bool converged = false, sigma_known = false;
  std::int64_t outer_iterations = 0, n_params = 0, n_obs = 0, n_patients_used = 0, simulations = 0;
  double m2ll = 0, aic = 0, aicc = 0, bic = 0, wall_s = 0;
  // population parameters (T = B + F): covariate coefficients of the log means, then the shared
  // parameters' logs
  std::vector<std::string> theta_names, theta_kind, theta_param, theta_term;  // (T)
  std::vector<double> theta, theta_se, theta_ci95_low, theta_ci95_high;       // (T) log units
  std::vector<double> theta_cov;                                              // (T, T)
  std::vector<std::string> random_names;                                      // (R)
  std::vector<double> omega, omega_se, omega_ci95_low, omega_ci95_high, shrinkage;  // (R)
  std::string omega_structure = "diagonal";                                   // "diagonal" | "full" | "block"
  std::vector<double> omega_matrix, omega_correlation, omega_correlation_se;  // (R, R) row-major
  double sigma = 0, sigma_se = 0, sigma_ci95_low = 0, sigma_ci95_high = 0;    // mmHg
  std::vector<double> m2ll_trace, outer_wall_s;                               // (iterations)
  std::vector<std::int64_t> step_halvings;                                    // (iterations)
  std::vector<double> step_extrapolation;                                     // (iterations)
  std::vector<std::int64_t> step_newton;                                      // (iterations) 1: Newton step
  // patients (N)
  std::vector<std::string> patient_id, sex, patient_message;
  std::vector<double> age, rmse_mmHg;
  std::vector<std::int64_t> status, n_readings, patient_simulations;
  std::vector<double> eta, eta_se, individual, population, population_ci95_low, population_ci95_high;  // (N, R)
  // readings (M): patient index, kind (SBP/DBP), time, observed, individual and population predictions
  std::vector<std::int64_t> reading_patient;
  std::vector<std::string> reading_kind;
  std::vector<double> reading_time_s, observed, ipred, pred;
  // free-set selection (C candidates; L likelihood-ratio tests), empty without --candidates
  std::string selection_mode;  // "population" | "per-patient"
  std::vector<std::string> candidate;                                       // (C)
  std::vector<std::int64_t> candidate_n_params, candidate_n_obs;            // (C)
  std::vector<double> candidate_m2ll, candidate_aic, candidate_aicc, candidate_bic;  // (C)
  std::vector<std::string> candidate_message;                               // (C)
  std::string chosen;
  std::vector<std::string> lrt_smaller, lrt_larger;                         // (L)
  std::vector<std::int64_t> lrt_df;
  std::vector<double> lrt_statistic, lrt_p_value;
  // /population/scm; null: none written (no --scm)
  const PopulationScmTable* scm = nullptr;
  // /population/diagnostics (results/population_diagnostics_io.hpp); null: none written
  const PopulationDiagnosticsTable* diagnostics = nullptr;
};

// Writes /population (replacing nothing: the group must not exist) and flushes.
// std::invalid_argument when the table's shapes disagree.
void write_population(File& f, const PopulationTable& t);

// /population_progress (docs/schema.md): after every accepted outer iteration of each
// candidate, the state `cvsid fit --population --resume` continues from, in OUT.part and then
// in the finished file as the iteration history. A group `candidate_C/iteration_K` per
// checkpoint, its attribute `complete` written last and flushed (a commit marker: a group a
// killed run left without it is ignored).
struct PopulationCheckpointTable {
  std::int64_t outer_iterations = 0;
  std::vector<double> beta, phi, omega;  // (B), (F), (R)
  std::vector<double> omega_corr;        // (R, R) or empty (diagonal Omega)
  double sigma = 0;
  std::vector<double> eta;               // (N, R)
  std::size_t n_patients = 0;
  std::vector<double> m2ll_trace, outer_wall_s;
  std::vector<std::int64_t> step_halvings;
  std::vector<double> step_extrapolation, last_step;
  std::vector<std::int64_t> patient_simulations;  // (N) simulations so far; empty if the file has none
  std::vector<std::int64_t> step_newton;  // (iterations); older files: none (all 0)
  bool finished = false, converged = false;
  std::string message;
};
inline const std::string kPopulationProgress = "/population_progress";
// Writes candidate c's checkpoint; the group's attribute settings_hash is set on first use and
// must match afterwards (std::invalid_argument otherwise).
void write_population_checkpoint(File& f, const std::string& settings_hash, std::int64_t candidate,
                                 const PopulationCheckpointTable& t);
// The settings hash of the file's progress, empty if it has none.
std::string population_progress_hash(const File& f);
// Candidate c's last complete checkpoint, nullopt if none.
std::optional<PopulationCheckpointTable> read_population_checkpoint(const File& f, std::int64_t candidate);

}  // namespace cvsid::results
