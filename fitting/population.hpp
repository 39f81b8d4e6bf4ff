// Population (nonlinear mixed-effects) fits: log-normal random effects on chosen parameters,
// fixed effects shared by every patient, covariate models on the population means, estimated by
// maximum likelihood with the first-order conditional estimation with interaction (FOCE-I,
// Laplace with the Gauss-Newton Hessian) in the Lindstrom-Bates alternation (fitting/README.md,
// "Population fits").
//
// Model, patient i with n_i readings y_i (mmHg):
//   psi_i = X_i beta + eta_i      log of the R random-effect parameters; X_i (R x B) the patient's
//                                 covariate design (rows: one per random parameter), beta (B)
//   phi                           log of the F shared parameters (fixed effects, the same for all)
//   eta_i ~ N(0, Omega)           Omega = diag(omega_1^2 .. omega_R^2), or with correlations
//                                 within blocks of random effects (PopulationOptions::omega_block)
//   y_i = f_i(exp psi_i, exp phi) + eps_i,   eps_i ~ N(0, sigma^2 I)   (additive, mmHg)
//
// Algorithm (alternating until the objective and the parameters settle):
//   (a) conditional modes: for the current (beta, phi, Omega, sigma) each patient's
//       empirical-Bayes mode eta_i minimises  |r_i(psi_i, phi)|^2 / sigma^2 + eta_i' Omega^-1 eta_i,
//       by Levenberg-Marquardt on the model's Jacobian, warm-started from the mode of the
//       linearised model at the new population values (usually 1-3 runs per patient); patients
//       in parallel (fitting/cohort_runner.hpp's threads).
//   (b) population step on the model linearised at the modes,
//       f_i ~ f_i* + A_i (psi - psi_i*) + B_i (phi - phi*)   (A_i, B_i: Jacobian columns):
//       w_i = y_i - f_i* + A_i psi_i* + B_i phi* ~ N(M_i gamma, V_i), M_i = [A_i X_i, B_i],
//       gamma = (beta, phi), V_i = sigma^2 I + A_i Omega A_i'. Its exact -2 log-likelihood
//         -2LL = sum_i [ n_i ln 2pi + ln|V_i| + (w_i - M_i gamma)' V_i^-1 (w_i - M_i gamma) ]
//       equals the FOCE-I/Laplace objective
//         sum_i [ n_i ln(2 pi sigma^2) + RSS_i/sigma^2 + eta_i' Omega^-1 eta_i + ln|Omega|
//                 + ln|A_i'A_i/sigma^2 + Omega^-1| ]
//       at the modes; gamma is its generalised-least-squares solution for given variances, so
//       only Omega and ln sigma are searched (NLopt BOBYQA), without any simulation. Omega =
//       L L' with L lower triangular: the logs of L's diagonal (for a diagonal Omega the ln
//       omega_j) and L's entries below it within a block (zero elsewhere: a block-diagonal Omega
//       has a Cholesky factor of the same pattern), so every searched point is a valid Omega.
//   (c) safeguard: the modes are recomputed at the new values and the Laplace objective there
//       (above) is compared with the lowest accepted so far; while it is higher by more than one
//       unit (plus the modes' precision), the step is halved toward the accepted values (beta,
//       phi linearly, ln omega and ln sigma on the log scale), at most max_halvings times; if
//       none passes, the fit stops at the accepted values (not converged). The linearised step
//       can overshoot when the model is far from linear over the patients' spread; small rises
//       pass because the alternation's fixed point is not exactly the Laplace minimum.
//   (d) extrapolation: the alternation converges linearly, slowly where shrinkage is high, and
//       may oscillate. When successive population steps lie on one line (|cosine| > 0.95 in
//       standard errors), the new one lambda < 1 times the last, the step tried first is
//       1/(1 - lambda) times the plain one (within [0.2, 5]; Aitken's rule): longer when it
//       creeps, shorter when it oscillates. If (c) finds that it raises -2LL by more than it
//       allows, the plain step is tried instead.
//   (e) direct minimisation near the optimum: the alternation's fixed point is not exactly the
//       Laplace minimum (the linearised step leaves out how A_i moves with the population
//       values), so close to it the plain step may raise the Laplace -2LL. When a step that (c)
//       rejects is shorter than kNewtonSE standard errors (or the halvings ran out), and with
//       newton_check once the alternation has settled (its fixed point), the fit switches to Newton
//       steps on the Laplace -2LL itself: its gradient by central differences
//       (half a standard error each way, every difference a pass (a) from the warm start), the
//       Hessian of the linearised model (2 Cov(gamma)^-1 and the profiled Hessian of the
//       variance parameters), a backtracking line search (Armijo), and a convergence test on
//       the step in standard errors (below param_tolerance) and the predicted decrease (below
//       the objective's resolution). No halving happens there.
//   Stopped when the Laplace -2LL changes by less than ll_tolerance plus the modes' precision
//   (kModeTolerance per patient) and every parameter by less than param_tolerance of its
//   standard error. The reported values, modes and -2LL are those
//   of the last accepted outer iteration; the standard errors are computed at its modes.
// Uncertainty: Cov(gamma) = (sum_i M_i' V_i^-1 M_i)^-1 (GLS, at the ML variances); the
// variance parameters (L's entries, ln sigma) from the inverse of half the numerical Hessian of
// the profiled -2LL, the sds omega_j = sqrt(Omega_jj) and the correlations by the delta method.
//
// Processes (MPI ranks): with PopulationOptions::comm every process runs fit_population on the
// same patients and options; inside every pass (a) the patients are handed out on demand
// (PopulationComm::work: the cohort runner's sources, fitting/cohort_runner.hpp), each process
// builds the model of a patient the first time it gets it, and after the pass all processes
// receive every patient's mode, residuals and Jacobian (bit-exact), so they take the same steps
// and return the same result as one process, whatever the rank and thread counts: a mode
// depends only on the patient and the population values, not on who computed it.
//
// Any patient whose model fails at the start is excluded (status 2 with the reason, counted);
// one failing later keeps its last mode. The rest of the population is unaffected.
// Thread-safety: fit_population calls the patient models from `threads` worker threads, each
// patient from one thread at a time.
#pragma once
#include <cstddef>
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/vocabulary.hpp"
#include "fitting/problem.hpp"

namespace cvsid::fitting {

class WorkSource;  // fitting/cohort_runner.hpp

// One patient as the population fit sees it. eval: at the log parameters (the R random ones,
// then the F shared ones) the residuals r = model - data (mmHg, measured readings only) and
// their Jacobian d r / d log p, row-major n x (R + F). False (reason in msg) when the model fails.
class PatientModel {
 public:
  virtual ~PatientModel() = default;
  virtual bool eval(const std::vector<double>& log_p, std::vector<double>& r, std::vector<double>& jac,
                    std::string& msg) const = 0;
  // What each residual is ("SBP"/"DBP"), its time (s) and the measured value (mmHg), in
  // residual order; empty if unknown.
  virtual void describe(std::vector<std::string>& kind, std::vector<double>& time_s, std::vector<double>& data) const {
    kind.clear();
    time_s.clear();
    data.clear();
  }
};

// Spreads the patients of a population fit over processes (fitting/cohort_mpi.hpp has the MPI
// one); see the header comment.
class PopulationComm {
 public:
  virtual ~PopulationComm() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  // On entry records[i] holds patient i's record for the patients this process evaluated in
  // the pass and is empty for the others; on return every process holds every record.
  virtual void share(std::vector<std::vector<char>>& records) = 0;
  // The patients `pending` (the same list on every process) handed out on demand over the
  // processes for one pass (a): rank 0 serves the list, the others ask it. Collective: every
  // process runs the pass on its source, then calls share().
  virtual std::unique_ptr<WorkSource> work(std::vector<std::size_t> pending) = 0;
  // Rank 0's bytes to every process.
  virtual void broadcast(std::vector<char>& bytes) = 0;
};

// Where an interrupted population fit continues (`cvsid fit --population --resume`): the values
// accepted by its last outer iteration, every patient's mode there and the history so far.
struct PopulationCheckpoint {
  int outer_iterations = 0;
  std::vector<double> beta, phi, omega;  // (B), (F), (R): omega the sds
  std::vector<double> omega_corr;        // (R x R) correlations of the random effects; empty: diagonal
  double sigma = 0;                      // mmHg
  std::vector<double> eta;               // (N x R) row-major; NaN for excluded patients
  std::vector<double> m2ll_trace, outer_wall_s;
  std::vector<int> step_halvings;
  std::vector<double> step_extrapolation;
  std::vector<int> step_newton;          // 1 where the iteration was a Newton step on the Laplace -2LL (e)
  std::vector<double> last_step;         // the last population step in standard errors (extrapolation)
  std::vector<long> patient_simulations;  // (N) each patient's simulations so far; empty: count from 0
  bool finished = false;                 // the fit had ended (converged or not): only its outputs remain
  bool converged = false;
  std::string message;                   // the ended fit's notes (limits, a stalled step)
};

struct PopulationOptions {
  std::vector<std::string> random_names;  // (R) >= 1, for messages and outputs
  std::vector<std::string> shared_names;  // (F) >= 0
  std::vector<std::string> beta_names;    // (B) e.g. "K2:intercept", "K2:age"
  std::vector<double> beta0;              // (B) start of beta (log units)
  std::vector<double> phi0;               // (F) start of phi (log of the shared values)
  std::vector<double> omega0;             // (R) start of the random-effect sds (log units); > 0
  // (R) or empty: random effects with the same block number are correlated (their block of
  // Omega estimated in full, the correlations starting at 0); empty or all numbers different:
  // Omega diagonal.
  std::vector<int> omega_block;
  double sigma = 0;                       // > 0: known residual sd (mmHg); 0: estimated
  double sigma0 = 5;                      // start of the estimated residual sd (mmHg)
  // Individual log parameters are kept within psi_lo..psi_hi (R each; the model's range).
  std::vector<double> psi_lo, psi_hi;
  int max_outer = 40;                     // outer iterations (a)+(b)
  int max_inner = 20;                     // LM iterations per patient and outer iteration
  double ll_tolerance = 0.01;             // |change of -2LL| to stop
  double param_tolerance = 1e-2;          // |change| / standard error of every parameter to stop
  int max_halvings = 5;                   // step (c); 0: every population step is taken whole
  bool extrapolate = true;                // step (d)
  int max_newton = 8;                     // Newton steps of (e); 0: the alternation only (halvings until they run out)
  // (e) also once the alternation has settled, to move from its fixed point to the Laplace
  // minimum where they differ (2 passes (a) per population parameter at least).
  bool newton_check = false;
  int threads = 1;                        // worker threads of this process
  PopulationComm* comm = nullptr;         // null: one process
  // Continue from this checkpoint instead of beta0/phi0/omega0/sigma0 and the zero modes (with
  // comm: rank 0's, the others pass null). The modes are recomputed from its etas (usually at
  // once: they were converged there), so the result equals the uninterrupted fit's to the
  // modes' precision.
  const PopulationCheckpoint* resume = nullptr;
  // Called after every accepted outer iteration, and once at the end (finished), with the state
  // to continue from. On every process.
  std::function<void(const PopulationCheckpoint&)> on_checkpoint;
  // Called after every outer iteration (e.g. a progress line): iteration (1-based), the Laplace
  // -2LL at the accepted values, the largest parameter change in standard errors, the
  // extrapolation factor of step (d) (1: none), the halvings step (c) took, the iteration's wall
  // time (s). On every process.
  std::function<void(int, double, double, double, int, double)> on_iteration;
  // One process only (comm null): once set, the fit stops after the current outer iteration and
  // its checkpoint, unfinished (PopulationResult::interrupted); `resume` from that checkpoint
  // continues it.
  const std::atomic<bool>* stop = nullptr;
  // Throws InputError naming the field, its value and the rule.
  void validate() const;
};

// One patient's input: its model and its design X_i (R x B, row-major).
struct PopulationPatient {
  std::function<std::unique_ptr<PatientModel>()> make;  // may throw: the patient is excluded
  std::vector<double> design;
};

struct PopulationPatientResult {
  FitStatus status = FitStatus::Failed;   // Converged (mode found), NotConverged (LM limit), Failed (excluded)
  std::string message;                    // why, for excluded or unconverged patients
  std::vector<double> eta, psi;           // (R) mode and individual log values; NaN if excluded
  std::vector<double> eta_se;             // (R) conditional sd of eta: diag (A'A/sigma^2 + Omega^-1)^-1
  std::vector<double> residual;           // (n) r = individual prediction - data, mmHg
  std::vector<double> residual_pop;       // (n) population prediction (eta = 0, linearised) - data
  std::vector<std::string> reading_kind;  // (n) PatientModel::describe
  std::vector<double> reading_time_s;     // (n)
  std::vector<double> reading_data;       // (n) mmHg
  double rss = 0, rmse_mmHg = 0;
  int n = 0;
  long simulations = 0;
};

struct PopulationResult {
  bool interrupted = false;  // PopulationOptions::stop ended it: only outer_iterations and message are set
  bool converged = false;
  int outer_iterations = 0;
  std::string message;
  std::vector<double> beta, beta_se;                   // (B)
  std::vector<double> phi, phi_se;                     // (F) log shared values
  std::vector<double> omega, omega_se;                 // (R) random-effect sds (log units) and their se
  std::vector<double> omega_cov;                       // (R, R) Omega, row-major
  std::vector<double> omega_corr, omega_corr_se;       // (R, R) correlations; se NaN where not estimated
  double sigma = 0, sigma_se = 0;                      // residual sd (mmHg); se 0 when known
  std::vector<double> gamma_cov;                       // (B+F, B+F) covariance of (beta, phi)
  double m2ll = 0, aic = 0, aicc = 0, bic = 0;         // at the estimate
  int n_params = 0, n_obs = 0, n_patients_used = 0;
  std::vector<double> shrinkage;                       // (R) 1 - sd(eta_hat) / omega
  double m2ll_linearised = 0;                          // linearised -2LL (step b) at the final modes and values
  std::vector<double> m2ll_trace;                      // Laplace -2LL after each outer iteration
  std::vector<int> step_halvings;                      // halvings of each outer iteration's step (c)
  std::vector<double> step_extrapolation;              // factor of each outer iteration's step (d), 1: none
  std::vector<int> step_newton;                        // 1 where the iteration was a Newton step (e), 0: (b)-(d)
  std::vector<double> outer_wall_s;                    // wall time of each outer iteration, s
  std::vector<PopulationPatientResult> patients;       // (N) in input order
  long simulations = 0;
  double wall_s = 0;
};

// A Problem (fitting/problem.hpp) as a PatientModel: log_p are the values of the model
// parameters `params` (random ones first, then shared), the others are those of p (the full
// vector); residuals and Jacobian as fitting/fit.hpp residuals() with sigma 1 (mmHg).
std::unique_ptr<PatientModel> make_problem_model(std::unique_ptr<Problem> problem, std::vector<double> p,
                                                 std::vector<int> params);

// P(X > x) for X ~ chi-square with df >= 1 degrees of freedom (closed forms for integer df): the
// p-value of a likelihood-ratio test of nested models.
double chi2_survival(double x, int df);

// Fits the population. Throws InputError for bad options; patient failures are statuses.
PopulationResult fit_population(const std::vector<PopulationPatient>& patients, const PopulationOptions& opt);

}  // namespace cvsid::fitting
