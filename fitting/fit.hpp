// Per-patient weighted least squares (Ceres Levenberg-Marquardt) with uncertainty and
// identifiability (the cohort driver: fitting/cohort_runner.hpp).
//
// Method (fitting/README.md):
//   residuals   r = (model - data) / sigma for every measured SBP and DBP (fitting/problem.hpp);
//               sigma = the patient's sigma_mmHg, else FitOptions::sigma, else 1 mmHg with the
//               noise variance estimated from the residuals, s^2 = SSR / (n - P).
//   parameters  the free ones in log space, theta = ln p, within [ln lower, ln upper]
//               (default bounds [default/10, default*10]); the others fixed at their values.
//   Jacobian    dr/dtheta = p * (d model/dp) / sigma: from the lanes kernel's differences
//               (fitting/problem.hpp FitIntegrator::lanes, every run carries it), or from CVODES
//               forward sensitivities.
//               CVODES trial points (TrialRuns): plain runs (default), then one run with sensitivities
//               at each accepted point; or every run with sensitivities, so an accepted point's
//               Jacobian is already there. Sensitivity error test (SensErrcon): on (default) in
//               every sensitivity run; off in none; at_optimum only in the run at the optimum
//               whose Jacobian gives the covariance.
//   stages      each start iterates at coarse integrator tolerances (coarse_tol_scale), then is
//               polished at the given ones, where the covariance is taken.
//   stopping    statistical by default: cost changes below 5e-4 chi-square units, log-parameter
//               steps below 1e-4 (FitOptions).
//   multistart  N > 1: N Latin-hypercube starts in the log bounds (seeded by seed + patient
//               index, so results do not depend on thread count), each polished by Ceres; the
//               lowest cost is kept (the first of equal ones). The starts are independent (each
//               has its own evaluation cache) and run in parallel on spare threads (SpareThreads)
//               when there are any: the result is the same for any thread count. global: an
//               NLopt (GN_DIRECT_L) search on the cost first, its optimum polished by Ceres like
//               the other starts.
//   uncertainty C_theta = s^2 (J^T J)^-1 at the optimum (s^2 = 1 with a known sigma); natural
//               units by the delta method, Cov_ij = p_i p_j C_theta_ij; 95% interval
//               exp(theta +- 1.96 se_theta); correlation from C_theta.
//   identifiable  without profiles: the 95% interval lies inside the bounds (the quadratic
//               approximation of the profile crosses the threshold on both sides) and the
//               covariance exists. With profile: the profile likelihood
//               dchi2(p_i) = (SSR(p_i) - SSR_min) / s^2, the others re-optimised, crosses 3.84
//               on both sides within the bounds.
// Thread-safety: fit_patient is reentrant (no shared state but the SpareThreads it borrows from);
// run_cohort runs it in parallel.
#pragma once
#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "core/cvodes.hpp"
#include "core/vocabulary.hpp"
#include "fitting/problem.hpp"

namespace cvsid::fitting {

// Whether the forward sensitivities take part in CVODES' local error test (CVodeSetSensErrCon).
enum class SensErrcon { on, off, at_optimum };
// What a trial point (Ceres asks for residuals only) is simulated with.
enum class TrialRuns { plain, with_sensitivities };

// Default bounds of a free parameter: [default / kDefaultBoundFactor, default * kDefaultBoundFactor].
inline constexpr double kDefaultBoundFactor = 10;

// The rule of a free parameter's bounds (--bounds NAME=LOW:HIGH, fit.toml [bounds], FitOptions):
// "" when they hold, else the rule. The fit searches log(p), so both are positive.
inline std::string bounds_violation(double low, double high) {
  if (low > 0 && high > low && high < INFINITY) return "";
  return "must be 0 < LOW < HIGH, both finite (the fit searches log(p) between them)";
}

struct FitOptions {
  std::vector<int> free;           // indices into the model's parameter table (>= 1)
  std::vector<double> lower, upper;  // natural units per free parameter; empty = default/10, *10
  double sigma = 0.0;              // mmHg; > 0: known noise sd when the patient has none
  int multistart = 1;              // >= 1 Latin-hypercube starts (1 = start at the given values)
  bool global = false;             // NLopt global search stage before the polish
  int global_evals = 200;          // cost evaluations of the global stage
  bool profile = false;            // profile likelihoods
  int profile_points = 8;          // points per side (geometric towards the bound)
  int max_iterations = 50;         // Ceres iterations per start
  // Ceres' stopping rules. function_tolerance 0 (default): statistical — stop once an
  // iteration changes the cost by less than 5e-4 chi-square units (a change no test could
  // see); > 0: Ceres' relative rule as given. parameter_tolerance: the log-parameter step,
  // relative; 1e-4 is far below any standard error a fit reports (>= 1e-2 in log units).
  double function_tolerance = 0, gradient_tolerance = 1e-10, parameter_tolerance = 1e-4;
  // Iterate first with the integrator's tolerances multiplied by this (> 1: coarse), then
  // polish and take the covariance at the given tolerances. 0 (default): 100 for problems whose
  // derivatives come free with a run (the lanes kernel, accurate at rtol 1e-4), 1 otherwise
  // (CVODES sensitivities are poor at coarse tolerances).
  double coarse_tol_scale = 0;
  unsigned long seed = 20240601;   // multistart stream: seed + patient index
  double corr_threshold = 0.95;    // pairs with |corr| above it are reported
  SensErrcon sens_errcon = SensErrcon::on;      // see the header comment
  TrialRuns trial_runs = TrialRuns::plain;       // see the header comment
  // Throws InputError naming the field, its value and the rule.
  void validate(int n_model_params) const;
};

// Like Ceres' Summary.
struct FitSummary {
  FitStatus status = FitStatus::Failed;
  std::string termination;   // Ceres termination type (CONVERGENCE, NO_CONVERGENCE, ...)
  std::string message;       // one line: termination message, correlated pairs, failures
  bool usable = false;       // Ceres IsSolutionUsable() of the best start
  int iterations = 0;        // Ceres iterations, all starts and profiles
  long simulations = 0;      // model simulations (with or without sensitivities)
  double wall_s = 0;         // s
  double cost = 0;           // 0.5 * sum r^2 (Ceres' convention), r weighted by sigma
  double rmse_mmHg = 0;      // root-mean-square of (model - data), mmHg
  double noise_var = 1;      // s^2 used for the covariance (1 when sigma is known)
  int n_residuals = 0;
};

// One start of the multistart (or the global-search start): where it began and ended, natural
// units (P); cost and status as FitSummary (Failed: the solve gave no usable solution).
struct StartRecord {
  std::vector<double> start, end;
  double cost = 0;
  int iterations = 0;
  FitStatus status = FitStatus::Failed;
};

struct FitResult {
  FitSummary summary;
  std::vector<StartRecord> starts;  // every start in start order (Latin-hypercube ones, then global)
  std::vector<double> estimate, std_error, ci95_low, ci95_high;  // (P) natural units; NaN if unknown
  std::vector<double> covariance, correlation;                   // (P, P) row-major
  std::vector<int> identifiable;                                 // (P) 1 / 0
  // Profiles (when asked): per parameter 2*profile_points+1 values (natural units) and dchi2,
  // ascending in value; NaN where not computed (beyond the crossing or failed).
  std::vector<std::vector<double>> profile_value, profile_chi2;
  Readings data;                        // the fitted readings
  std::vector<double> sbp_model, dbp_model;  // model at the optimum (mmHg)
};

// Threads a patient's starts may borrow: the cohort runner's workers that have no patient left
// to fit (the tail of a cohort, or a cohort smaller than the thread count). One count shared by
// the patients of a run; a fit takes what is free without waiting and gives it back when its
// starts are done, so busy threads never exceed the runner's.
class SpareThreads {
 public:
  void give(int n) { free_.fetch_add(n); }
  // Up to `want` threads, 0 when none is free; the caller gives them back.
  int take(int want) {
    int have = free_.load();
    while (have > 0 && want > 0)
      if (free_.compare_exchange_weak(have, have - std::min(have, want))) return std::min(have, want);
    return 0;
  }
  int free() const { return free_.load(); }

 private:
  std::atomic<int> free_{0};
};

// Fits one problem starting at p0 (full parameter vector; fixed ones keep their values).
// sigma_mmHg: the patient's noise sd, NaN if unknown. spare: threads the starts may run on
// besides the calling one (none: one after the other; the result is the same). Never throws for
// numerical failures (FitStatus::Failed + message); throws InputError for bad options.
FitResult fit_patient(const Problem& problem, std::vector<double> p0, double sigma_mmHg, const FitOptions& opt,
                      unsigned long patient_index = 0, SpareThreads* spare = nullptr);

// Builds the residual vector (and optionally the Jacobian d r / d p_free in natural units,
// row-major n x P) at p — the same assembly fit_patient uses; exposed for gradient tests.
// pred (optional) receives the model values; run as for Problem::simulate.
// Returns false (message in *msg) when the simulation fails.
bool residuals(const Problem& problem, const std::vector<double>& p, const std::vector<int>& free, double sigma,
               std::vector<double>& r, std::vector<double>* jac, std::string* msg, Prediction* pred = nullptr,
               const RunSettings& run = {});
bool residuals(const Problem& problem, const std::vector<double>& p, const std::vector<int>& free, double sigma,
               std::vector<double>& r, std::vector<double>* jac, std::string* msg, Prediction* pred,
               bool sens_error_control);

}  // namespace cvsid::fitting
