#include "fitting/fit.hpp"

#include "base/limits.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <ceres/ceres.h>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <utility>
#include <nlopt.hpp>
#include <optional>
#include <random>
#include <span>
#include <thread>

#include "base/error.hpp"
#include "base/format.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kChi2_95 = 3.841458820694124;  // chi-square(1) 95% quantile
constexpr double kZ95 = 1.959963984540054;

// Everything one patient's fit shares: the problem, the log-space map, the counters and the
// last evaluations. Trial points (Ceres asks for residuals only) are plain runs, or — with
// sens_trials — runs with sensitivities, so an accepted candidate's Jacobian is already there
// (FitOptions::trial_runs). Ceres asks for the same point more than once (a bounded problem's
// line search evaluates the candidate, which is then evaluated again; the Jacobian of an
// accepted step): a request at an identical theta is served from the last
// kKept evaluations when one holds what is asked, so no simulation is repeated.
struct Ctx {
  static constexpr size_t kKept = 4;
  const Problem& problem;
  std::vector<double> p;  // full parameter vector; free entries overwritten from theta
  const std::vector<int>& free;
  double sigma;
  bool sens_errcon;       // sensitivity error test of the runs made while iterating
  bool sens_trials;       // trial points run with sensitivities too
  double tol_scale = 1;   // the integrator tolerance factor of the current stage
  long sims = 0;
  std::string last_failure;
  struct Kept {
    std::vector<double> theta, r, jac;  // jac empty: residuals only
    bool errcon = false;
    double tol_scale = 1;
    Prediction pred;
  };
  std::vector<Kept> kept;  // most recent last

  std::vector<double> full(const double* theta) {
    std::vector<double> q = p;
    for (size_t i = 0; i < free.size(); ++i) q[free[i]] = std::exp(theta[i]);
    return q;
  }
  // Weighted residuals and (jac_log non-null, or sens_trials) their Jacobian in log space,
  // row-major n x P.
  bool eval(const double* theta, std::vector<double>& r, std::vector<double>* jac_log, Prediction* pred = nullptr) {
    const bool sens = jac_log || sens_trials;
    return run(theta, r, jac_log, pred, sens, sens && sens_errcon);
  }
  // Residuals only, from a run without sensitivities (the global search).
  bool eval_cost(const double* theta, std::vector<double>& r) { return run(theta, r, nullptr, nullptr, false, false); }
  // The optimum's run for the covariance, with the sensitivity error test as asked.
  bool eval_final(const double* theta, std::vector<double>& r, std::vector<double>& jac_log, Prediction& pred,
                  bool errcon) {
    tol_scale = 1;
    return run(theta, r, &jac_log, &pred, true, errcon);
  }

 private:
  bool run(const double* theta, std::vector<double>& r, std::vector<double>* jac_log, Prediction* pred,
           bool with_jacobian, bool errcon) {
    const size_t P = free.size();
    for (auto it = kept.rbegin(); it != kept.rend(); ++it)
      if (std::equal(theta, theta + P, it->theta.begin()) && it->tol_scale == tol_scale &&
          (!with_jacobian || (!it->jac.empty() && it->errcon == errcon))) {
        r = it->r;
        if (jac_log) *jac_log = it->jac;
        if (pred) *pred = it->pred;
        return true;
      }
    const std::vector<double> q = full(theta);
    ++sims;
    std::string msg;
    Kept k;
    if (!residuals(problem, q, free, sigma, k.r, with_jacobian ? &k.jac : nullptr, &msg, &k.pred,
                   RunSettings{errcon, tol_scale})) {
      last_failure = msg;
      return false;
    }
    for (size_t i = 0; i < k.jac.size() / std::max<size_t>(P, 1); ++i)
      for (size_t j = 0; j < P; ++j) k.jac[i * P + j] *= q[free[j]];  // d/dln p = p d/dp
    k.theta.assign(theta, theta + P);
    k.errcon = errcon;
    k.tol_scale = tol_scale;
    r = k.r;
    if (jac_log) *jac_log = k.jac;
    if (pred) *pred = k.pred;
    if (kept.size() == kKept) kept.erase(kept.begin());
    kept.push_back(std::move(k));
    return true;
  }
};

class Cost final : public ceres::CostFunction {
 public:
  Cost(Ctx& c, int n) : c_(c) {
    set_num_residuals(n);
    mutable_parameter_block_sizes()->push_back(static_cast<int>(c.free.size()));
  }
  bool Evaluate(double const* const* params, double* res, double** jacobians) const override {
    std::vector<double> r, J;
    const bool want_j = jacobians && jacobians[0];
    if (!c_.eval(params[0], r, want_j ? &J : nullptr)) return false;
    if (static_cast<int>(r.size()) != num_residuals()) return false;
    std::copy(r.begin(), r.end(), res);
    if (want_j) std::copy(J.begin(), J.end(), jacobians[0]);  // Ceres: row-major, like ours
    return true;
  }

 private:
  Ctx& c_;
};

struct Solve {
  std::vector<double> theta;
  ceres::Solver::Summary summary;
};

// One Ceres LM solve from theta (in place); `held` >= 0 keeps that coordinate fixed.
Solve solve(Ctx& c, std::vector<double> theta, int n, const std::vector<double>& lo, const std::vector<double>& hi,
            const FitOptions& opt, double ftol, int held = -1) {
  const int P = static_cast<int>(theta.size());
  for (int i = 0; i < P; ++i) theta[i] = std::clamp(theta[i], lo[i], hi[i]);
  ceres::Problem pb;
  pb.AddResidualBlock(new Cost(c, n), nullptr, theta.data());
  for (int i = 0; i < P; ++i) {
    pb.SetParameterLowerBound(theta.data(), i, lo[i]);
    pb.SetParameterUpperBound(theta.data(), i, hi[i]);
  }
  if (held >= 0) {
    if (P == 1) pb.SetParameterBlockConstant(theta.data());
    else pb.SetManifold(theta.data(), new ceres::SubsetManifold(P, {held}));
  }
  ceres::Solver::Options so;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = opt.max_iterations;
  so.function_tolerance = ftol;
  so.gradient_tolerance = opt.gradient_tolerance;
  so.parameter_tolerance = opt.parameter_tolerance;
  // A bounded problem gets a projected Armijo line search along every LM step (Ceres'
  // TrustRegionMinimizer::DoLineSearch, self-described as "not terribly effective", issue 187):
  // on a step the trust region will reject anyway it backtracks up to 20 times, a simulation
  // each. One trial (the full step, which the candidate evaluation then reuses) leaves the
  // trust region to do the shrinking; the steps are still projected onto the bounds (Plus).
  // Quadratic interpolation needs costs only, never a Jacobian at a trial point.
  so.max_num_line_search_step_size_iterations = 1;
  so.line_search_interpolation_type = ceres::QUADRATIC;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.num_threads = 1;
  Solve s;
  ceres::Solve(so, &pb, &s.summary);
  s.theta = theta;
  return s;
}

// True when the Gauss-Newton step from theta, at the current stage's tolerance, would lower
// the cost by less than ftol (relative, as Ceres' rule): theta is then that stage's optimum as
// far as LM can tell, without the trial step Ceres would take to find out. With the statistical
// ftol (a change below 5e-4 chi-square units) the step is also statistically nil: a predicted
// decrease of x chi-square units is a step of sqrt(2x) standard errors in the metric of the
// covariance, so no log parameter moves by more than 0.032 of its standard error. With a
// user-set ftol the step must also be below ptol (Ceres' parameter rule). The step is projected
// onto the bounds. One run with the Jacobian, which the covariance then reuses.
bool gauss_newton_converged(Ctx& c, const std::vector<double>& theta, const std::vector<double>& lo,
                            const std::vector<double>& hi, double ftol, double ptol, bool statistical) {
  std::vector<double> r, J;
  if (!c.eval(theta.data(), r, &J)) return false;
  const Eigen::Index n = static_cast<Eigen::Index>(r.size()), P = static_cast<Eigen::Index>(theta.size());
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Jm(J.data(), n, P);
  Eigen::Map<const Eigen::VectorXd> rv(r.data(), n);
  const Eigen::VectorXd step = Jm.colPivHouseholderQr().solve(-rv);
  Eigen::VectorXd d(P), th(P);
  for (Eigen::Index i = 0; i < P; ++i) {
    th(i) = theta[i];
    d(i) = std::clamp(theta[i] + step(i), lo[i], hi[i]) - theta[i];
  }
  if (!d.allFinite()) return false;
  const double cost = 0.5 * rv.squaredNorm(), predicted = cost - 0.5 * (rv + Jm * d).squaredNorm();
  return predicted <= ftol * cost && (statistical || d.norm() <= ptol * (th.norm() + ptol));
}

FitStatus status_of(ceres::TerminationType t) {
  if (t == ceres::CONVERGENCE) return FitStatus::Converged;
  if (t == ceres::NO_CONVERGENCE) return FitStatus::NotConverged;
  return FitStatus::Failed;
}

}  // namespace

void FitOptions::validate(int n_model_params) const {
  if (free.empty()) throw InputError("free: at least one free parameter is needed");
  for (size_t i = 0; i < free.size(); ++i) {
    if (free[i] < 0 || free[i] >= n_model_params) throw InputError("free: index " + std::to_string(free[i]) + " out of range");
    for (size_t j = 0; j < i; ++j)
      if (free[j] == free[i]) throw InputError("free: parameter listed twice (index " + std::to_string(free[i]) + ")");
  }
  if (!lower.empty() && lower.size() != free.size()) throw InputError("lower: must have one bound per free parameter");
  if (!upper.empty() && upper.size() != free.size()) throw InputError("upper: must have one bound per free parameter");
  for (size_t i = 0; i < lower.size() && i < upper.size(); ++i)
    if (const std::string why = bounds_violation(lower[i], upper[i]); !why.empty())
      throw InputError("bounds " + significant(lower[i]) + ":" + significant(upper[i]) + ": " + why);
  if (const std::string why = limits::fit_sigma_violation(sigma); !why.empty())
    throw InputError("sigma=" + significant(sigma) + ": " + why);
  if (multistart < 1) throw InputError("multistart=" + std::to_string(multistart) + ": must be >= 1");
  if (global_evals < 1) throw InputError("global_evals=" + std::to_string(global_evals) + ": must be >= 1");
  if (profile_points < 1) throw InputError("profile_points=" + std::to_string(profile_points) + ": must be >= 1");
  if (max_iterations < 1) throw InputError("max_iterations=" + std::to_string(max_iterations) + ": must be >= 1");
  struct Tolerance {
    const char* name;
    double v;
    bool zero_ok;  // 0: the statistical rule (function_tolerance only)
  };
  for (const Tolerance& t : {Tolerance{"function_tolerance", function_tolerance, true},
                             Tolerance{"gradient_tolerance", gradient_tolerance, false},
                             Tolerance{"parameter_tolerance", parameter_tolerance, false}})
    if (!(t.v > 0 && t.v < 1) && !(t.v == 0 && t.zero_ok))
      throw InputError(std::string(t.name) + "=" + significant(t.v) + ": must be within (0, 1)" +
                       (t.zero_ok ? " (or 0: the statistical rule)" : ""));
  if (!(coarse_tol_scale >= 0 && coarse_tol_scale <= 1e4))
    throw InputError("coarse_tol_scale=" + significant(coarse_tol_scale) + ": must be within [0, 1e4] (0 = automatic)");
  if (!(corr_threshold > 0 && corr_threshold < 1))
    throw InputError("corr_threshold=" + significant(corr_threshold) + ": must be within (0, 1)");
}

bool residuals(const Problem& problem, const std::vector<double>& p, const std::vector<int>& free, double sigma,
               std::vector<double>& r, std::vector<double>* jac, std::string* msg, Prediction* pred,
               bool sens_error_control) {
  return residuals(problem, p, free, sigma, r, jac, msg, pred, RunSettings{sens_error_control, 1.0});
}

bool residuals(const Problem& problem, const std::vector<double>& p, const std::vector<int>& free, double sigma,
               std::vector<double>& r, std::vector<double>* jac, std::string* msg, Prediction* pred,
               const RunSettings& run) {
  Prediction local;
  Prediction& pr = pred ? *pred : local;
  const SimOutcome o = problem.simulate(p, jac ? free : std::vector<int>{}, pr, run);
  if (!o.ok()) {
    if (msg) *msg = o.message;
    return false;
  }
  const Readings& d = problem.data();
  const size_t P = free.size();
  r.clear();
  if (jac) jac->clear();
  auto add = [&](double model, double data, const std::vector<double>& dm, size_t k) {
    if (!std::isfinite(data)) return;
    r.push_back((model - data) / sigma);
    if (jac)
      for (size_t q = 0; q < P; ++q) jac->push_back(dm[k * P + q] / sigma);
  };
  for (size_t k = 0; k < d.time_s.size(); ++k) {
    add(pr.sbp[k], d.sbp[k], pr.dsbp, k);
    add(pr.dbp[k], d.dbp[k], pr.ddbp, k);
  }
  for (double v : r)
    if (!std::isfinite(v)) {
      if (msg) *msg = "non-finite model reading";
      return false;
    }
  return true;
}

namespace {

// What every step of one patient's fit shares once the first run has fixed it: the log box and
// the given start, the weights, the residual count and the resolved stopping rule.
struct Setup {
  size_t P = 0;
  std::vector<double> lo, hi, theta0;  // ln bounds; ln start, clamped into them
  double sigma = 1;                    // mmHg, the residuals' weight
  bool known_sigma = false;            // false: s^2 is estimated from the residuals
  double coarse = 1;                   // integrator tolerance factor of the coarse stage
  int n = 0;                           // residuals
  double ftol = 0;                     // Ceres' function tolerance (the statistical rule resolved)
};

// The result's shape before anything is fitted (every vector sized, NaN / 0): a fit that fails
// at any later step still returns a row a writer can store as is.
FitResult empty_result(const Problem& problem, const FitOptions& opt) {
  const size_t P = opt.free.size();
  FitResult res;
  res.data = problem.data();
  res.estimate.assign(P, kNaN);
  res.std_error = res.ci95_low = res.ci95_high = res.estimate;
  res.covariance.assign(P * P, kNaN);
  res.correlation = res.covariance;
  res.identifiable.assign(P, 0);
  if (opt.profile) {
    res.profile_value.assign(P, std::vector<double>(2 * opt.profile_points + 1, kNaN));
    res.profile_chi2 = res.profile_value;
  }
  return res;
}

// The log box [ln lower, ln upper] of every free parameter and the given start inside it: the
// fit works on theta = ln p, so bounds and start must be positive (InputError otherwise).
Setup log_box(std::span<const ParamInfo> table, const std::vector<double>& p0, double sigma_mmHg,
              const FitOptions& opt, bool derivatives_free) {
  Setup s;
  s.P = opt.free.size();
  s.known_sigma = std::isfinite(sigma_mmHg) || opt.sigma > 0;
  s.sigma = std::isfinite(sigma_mmHg) ? sigma_mmHg : (opt.sigma > 0 ? opt.sigma : 1.0);
  s.lo.resize(s.P), s.hi.resize(s.P), s.theta0.resize(s.P);
  for (size_t i = 0; i < s.P; ++i) {
    const double def = table[opt.free[i]].value;
    s.lo[i] = std::log(opt.lower.empty() ? def / kDefaultBoundFactor : opt.lower[i]);
    s.hi[i] = std::log(opt.upper.empty() ? def * kDefaultBoundFactor : opt.upper[i]);
    if (!(p0[opt.free[i]] > 0)) throw InputError(std::string(table[opt.free[i]].name) + ": start must be > 0 (log-space fit)");
    s.theta0[i] = std::clamp(std::log(p0[opt.free[i]]), s.lo[i], s.hi[i]);
  }
  s.coarse = opt.coarse_tol_scale > 0 ? opt.coarse_tol_scale : (derivatives_free ? 100.0 : 1.0);
  return s;
}

// One run at the given start before any solver: it fixes the residual count (Ceres needs it up
// front) and the statistical stopping rule (which scales with the start's cost), and catches a
// start that cannot be simulated before any start is tried. With a single start it is Ceres'
// first evaluation too (it asks for the Jacobian, which is kept). False: S says why.
bool first_run(Ctx& c, const FitOptions& opt, Setup& s, FitSummary& S) {
  std::vector<double> r, J0;
  if (!(opt.multistart <= 1 ? c.eval(s.theta0.data(), r, &J0) : c.eval_cost(s.theta0.data(), r))) {
    S.termination = "FAILURE";
    S.message = "simulation at the start failed: " + c.last_failure;
    return false;
  }
  s.n = static_cast<int>(r.size());
  S.n_residuals = s.n;
  if (s.n < static_cast<int>(s.P)) {
    S.termination = "FAILURE";
    S.message = "fewer readings (" + std::to_string(s.n) + ") than free parameters";
    return false;
  }
  // Statistical stopping (FitOptions::function_tolerance = 0): |d cost| < 5e-4 s^2, one
  // chi-square unit of 2 cost being s^2 — the noise variance, 1 with a known sigma, else
  // about 2 cost / (n - P) — as a fraction of the cost (Ceres' rule is relative). The start's
  // cost is larger than the optimum's, so the rule is stricter than it needs to be.
  s.ftol = opt.function_tolerance;
  if (!(s.ftol > 0)) {
    double cost0 = 0;
    for (double v : r) cost0 += 0.5 * v * v;
    s.ftol = s.known_sigma ? 5e-4 / std::max(cost0, 1e-300) : 1e-3 / std::max(1, s.n - static_cast<int>(s.P));
    s.ftol = std::clamp(s.ftol, 1e-12, 1e-2);
  }
  return true;
}

// The starts of the local solves: the given point, or N Latin-hypercube points in the log box
// (one stratum per start in every coordinate, so N starts cover each parameter's range evenly).
// The stream is seeded by the patient's index: a patient's starts do not depend on which thread
// or rank fits it.
std::vector<std::vector<double>> multistart_points(const Setup& s, const FitOptions& opt, unsigned long patient_index) {
  if (opt.multistart <= 1) return {s.theta0};
  std::mt19937_64 rng(opt.seed + patient_index);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::vector<std::vector<double>> starts(opt.multistart, std::vector<double>(s.P));
  for (size_t i = 0; i < s.P; ++i) {
    std::vector<int> perm(opt.multistart);
    for (int k = 0; k < opt.multistart; ++k) perm[k] = k;
    std::shuffle(perm.begin(), perm.end(), rng);
    for (int k = 0; k < opt.multistart; ++k)
      starts[k][i] = s.lo[i] + (perm[k] + U(rng)) / opt.multistart * (s.hi[i] - s.lo[i]);
  }
  return starts;
}

// NLopt DIRECT-L on the cost over the log box, from the given start: a derivative-free search
// that finds the basin a local solve from a poor start would miss. Its optimum becomes one more
// start (polished like the others), so the local stage decides the estimate.
std::vector<double> global_search(Ctx& c, const Setup& s, const FitOptions& opt) {
  nlopt::opt g(nlopt::GN_DIRECT_L, static_cast<unsigned>(s.P));
  g.set_lower_bounds(s.lo);
  g.set_upper_bounds(s.hi);
  g.set_maxeval(opt.global_evals);
  auto f = [](const std::vector<double>& th, std::vector<double>&, void* data) -> double {
    auto& cc = *static_cast<Ctx*>(data);
    std::vector<double> rr;
    if (!cc.eval_cost(th.data(), rr)) return std::numeric_limits<double>::max();
    double sum = 0;
    for (double v : rr) sum += v * v;
    return 0.5 * sum;
  };
  g.set_min_objective(f, &c);
  std::vector<double> th = s.theta0;
  double fmin = 0;
  try {
    g.optimize(th, fmin);
  } catch (const std::exception&) {  // NLopt reports maxeval / roundoff by exception: keep th
  }
  return th;
}

// One start's local solve and its record.
struct LocalSolve {
  Solve solve;
  StartRecord record;
  bool usable = false;
};

// The local solve of one start in two stages: LM at coarse integrator tolerances (cheap runs
// while far from the optimum), then the polish at the given tolerances, where the covariance is
// taken. The polish begins with one Gauss-Newton test at the coarse optimum; when it shows no
// step worth taking that run is the polish, else LM continues at the given tolerances.
LocalSolve local_solve(Ctx& c, const std::vector<double>& start, const Setup& s, const FitOptions& opt) {
  LocalSolve out;
  c.tol_scale = s.coarse;
  out.solve = solve(c, start, s.n, s.lo, s.hi, opt, s.ftol);
  int iters = std::max(0, static_cast<int>(out.solve.summary.iterations.size()) - 1);
  if (s.coarse != 1 && out.solve.summary.IsSolutionUsable()) {
    c.tol_scale = 1;
    if (!gauss_newton_converged(c, out.solve.theta, s.lo, s.hi, s.ftol, opt.parameter_tolerance,
                                !(opt.function_tolerance > 0))) {
      Solve f = solve(c, out.solve.theta, s.n, s.lo, s.hi, opt, s.ftol);
      iters += std::max(0, static_cast<int>(f.summary.iterations.size()) - 1);
      out.solve = std::move(f);
    }
  }
  out.usable = out.solve.summary.IsSolutionUsable();
  StartRecord& rec = out.record;
  for (size_t i = 0; i < s.P; ++i) {
    rec.start.push_back(std::exp(std::clamp(start[i], s.lo[i], s.hi[i])));
    rec.end.push_back(std::exp(out.solve.theta[i]));
  }
  rec.cost = out.solve.summary.final_cost;
  rec.iterations = iters;
  rec.status = out.usable ? status_of(out.solve.summary.termination_type) : FitStatus::Failed;
  return out;
}

// Readings, Jacobian and cost at the optimum (one run with the Jacobian, at the given
// tolerances and with the sensitivity error test asked for the optimum; served from the kept
// evaluations when the polish ended there), and from them the covariance in log space by the
// SVD of J (rank-revealing: a ridge shows as a tiny singular value; rank deficient:
// pseudo-inverse, no standard errors), the natural-unit estimates, intervals, correlations and
// the interval-based identifiable flags. Returns the SSR (NaN: the run failed, S says why).
double covariance(Ctx& c, const std::vector<double>& theta, const Setup& s, const FitOptions& opt,
                  std::span<const ParamInfo> table, FitResult& res) {
  FitSummary& S = res.summary;
  const size_t P = s.P;
  const int n = s.n;
  std::vector<double> r, J;
  Prediction pr;
  if (!c.eval_final(theta.data(), r, J, pr, opt.sens_errcon != SensErrcon::off)) {
    S.status = FitStatus::Failed;
    S.message = "simulation at the optimum failed: " + c.last_failure;
    return kNaN;
  }
  res.sbp_model = pr.sbp;
  res.dbp_model = pr.dbp;
  double ssr = 0;
  for (double v : r) ssr += v * v;
  S.cost = 0.5 * ssr;
  S.rmse_mmHg = std::sqrt(ssr / n) * s.sigma;
  S.noise_var = s.known_sigma ? 1.0 : (n > static_cast<int>(P) ? ssr / (n - static_cast<int>(P)) : kNaN);

  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Jm(J.data(), n, P);
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(Jm, Eigen::ComputeThinV);
  const Eigen::VectorXd sv = svd.singularValues();
  const double tol = std::sqrt(std::numeric_limits<double>::epsilon()) * sv(0);
  Eigen::VectorXd inv2 = Eigen::VectorXd::Zero(P);
  bool full_rank = sv(0) > 0;
  for (size_t i = 0; i < P; ++i) {
    if (sv(i) > tol) inv2(i) = 1.0 / (sv(i) * sv(i));
    else full_rank = false;
  }
  const Eigen::MatrixXd Clog = S.noise_var * svd.matrixV() * inv2.asDiagonal() * svd.matrixV().transpose();
  for (size_t i = 0; i < P; ++i) {
    const double pi = std::exp(theta[i]);
    res.estimate[i] = pi;
    for (size_t j = 0; j < P; ++j) {
      res.covariance[i * P + j] = pi * std::exp(theta[j]) * Clog(i, j);
      res.correlation[i * P + j] = Clog(i, j) / std::sqrt(Clog(i, i) * Clog(j, j));
    }
    const double se = std::sqrt(Clog(i, i));
    if (full_rank && std::isfinite(se)) {
      res.std_error[i] = pi * se;
      res.ci95_low[i] = std::exp(theta[i] - kZ95 * se);
      res.ci95_high[i] = std::exp(theta[i] + kZ95 * se);
      res.identifiable[i] = (theta[i] - kZ95 * se > s.lo[i] && theta[i] + kZ95 * se < s.hi[i]) ? 1 : 0;
    }
  }
  std::string pairs;
  for (size_t i = 0; i < P; ++i)
    for (size_t j = i + 1; j < P; ++j)
      if (std::abs(res.correlation[i * P + j]) > opt.corr_threshold)
        pairs += std::string(pairs.empty() ? "" : ", ") + table[opt.free[i]].name + "-" + table[opt.free[j]].name +
                 " (corr " + significant(res.correlation[i * P + j], 4) + ")";
  if (!pairs.empty()) S.message += "; not separately identifiable: " + pairs;
  if (!full_rank) S.message += "; Jacobian rank deficient: no standard errors";
  return ssr;
}

// Profile likelihoods: for each parameter, points at log distances D/2^(K-1) ... D from the
// optimum towards each bound (D the distance to the bound), the others re-optimised, each
// warm-started from the last; dchi2 = (SSR - SSR_min) / s^2. The quadratic approximation behind
// the interval flag fails on curved or one-sided likelihoods; the profile is the reference
// (identifiable: it crosses the 95% threshold on both sides within the bounds).
void profiles(Ctx& c, const std::vector<double>& theta, double ssr, const Setup& s, const FitOptions& opt,
              FitResult& res) {
  FitSummary& S = res.summary;
  const int K = opt.profile_points;
  bool better = false;
  for (size_t i = 0; i < s.P; ++i) {
    res.profile_value[i][K] = res.estimate[i];
    res.profile_chi2[i][K] = 0.0;
    int crossed = 0;
    for (int side : {-1, 1}) {
      const double D = side > 0 ? s.hi[i] - theta[i] : theta[i] - s.lo[i];
      std::vector<double> th = theta;
      for (int j = 1; j <= K && D > 0; ++j) {
        th[i] = std::clamp(theta[i] + side * D * std::ldexp(1.0, j - K), s.lo[i], s.hi[i]);
        c.tol_scale = 1;
        Solve p = solve(c, th, s.n, s.lo, s.hi, opt, s.ftol, static_cast<int>(i));
        S.iterations += std::max(0, static_cast<int>(p.summary.iterations.size()) - 1);
        if (!p.summary.IsSolutionUsable()) break;
        th = p.theta;  // warm start of the next point
        const double chi2 = (2 * p.summary.final_cost - ssr) / S.noise_var;
        res.profile_value[i][K + side * j] = std::exp(th[i]);
        res.profile_chi2[i][K + side * j] = chi2;
        if (chi2 < -1e-6 * (1 + ssr / S.noise_var)) better = true;
        if (chi2 > kChi2_95) {
          ++crossed;
          break;
        }
      }
    }
    res.identifiable[i] = crossed == 2 ? 1 : 0;
  }
  if (better) S.message += "; a profile found a lower cost than the optimum (local minimum)";
}

// Runs job(k) for k = 0 .. n-1, each exactly once, on the calling thread and as many spare
// threads as are free (at most n - 1). Each job writes only its own slot, so the outcome does
// not depend on the thread count or on the order the jobs finish in; an exception of a job is
// rethrown after all have ended (the lowest k's, as a sequential loop would see it first).
template <class Job>
void for_each_start(size_t n, SpareThreads* spare, Job&& job) {
  const int helpers = spare && n > 1 ? spare->take(static_cast<int>(n - 1)) : 0;
  std::vector<std::exception_ptr> errors(n);
  std::atomic<size_t> next{0};
  auto loop = [&] {
    for (size_t k; (k = next.fetch_add(1)) < n;) {
      try {
        job(k);
      } catch (...) {
        errors[k] = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  for (int h = 0; h < helpers; ++h) pool.emplace_back(loop);
  loop();
  for (auto& t : pool) t.join();
  if (helpers > 0) spare->give(helpers);
  for (const auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace

// The steps in order; each returns early with a status-2 summary when it cannot go on.
FitResult fit_patient(const Problem& problem, std::vector<double> p0, double sigma_mmHg, const FitOptions& opt,
                      unsigned long patient_index, SpareThreads* spare) {
  const auto t_start = std::chrono::steady_clock::now();
  const auto table = problem.params();
  opt.validate(static_cast<int>(table.size()));
  FitResult res = empty_result(problem, opt);
  FitSummary& S = res.summary;
  const bool free_jac = problem.derivatives_free();
  Setup s = log_box(table, p0, sigma_mmHg, opt, free_jac);
  Ctx c{problem, p0, opt.free, s.sigma, opt.sens_errcon == SensErrcon::on,
        free_jac || opt.trial_runs == TrialRuns::with_sensitivities, s.coarse, 0, {}, {}};
  std::vector<Ctx> per_start;  // the starts' contexts (below)
  auto finish = [&] {
    S.simulations = c.sims;
    for (const Ctx& x : per_start) S.simulations += x.sims;
    S.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    return res;
  };
  if (!first_run(c, opt, s, S)) return finish();

  std::vector<std::vector<double>> starts = multistart_points(s, opt, patient_index);
  if (opt.global) starts.push_back(global_search(c, s, opt));

  // Every start solves on its own copy of the context as the first run and the global search
  // left it (their kept evaluations included: a single start begins with the first run's), so
  // no start depends on another and they may run in any order, in parallel. The optimum's
  // covariance and profiles continue on the best start's context.
  for (size_t k = 0; k < starts.size(); ++k) {
    per_start.push_back(c);
    per_start.back().sims = 0;
    per_start.back().last_failure.clear();
  }
  std::vector<LocalSolve> solved(starts.size());
  for_each_start(starts.size(), spare, [&](size_t k) { solved[k] = local_solve(per_start[k], starts[k], s, opt); });
  std::optional<size_t> best;
  for (size_t k = 0; k < starts.size(); ++k) {
    S.iterations += solved[k].record.iterations;
    res.starts.push_back(solved[k].record);
    if (solved[k].usable && (!best || solved[k].solve.summary.final_cost < solved[*best].solve.summary.final_cost))
      best = k;
  }
  if (!best) {
    std::string why = c.last_failure;  // the latest failure, as one sequential pass would see it
    for (size_t k = starts.size(); k-- > 0;)
      if (!per_start[k].last_failure.empty()) {
        why = per_start[k].last_failure;
        break;
      }
    S.termination = "FAILURE";
    S.message = "no start gave a usable solution" + (why.empty() ? "" : ": " + why);
    return finish();
  }
  const Solve& b = solved[*best].solve;
  Ctx& bc = per_start[*best];
  S.termination = ceres::TerminationTypeToString(b.summary.termination_type);
  S.status = status_of(b.summary.termination_type);
  S.usable = true;
  S.message = b.summary.message;
  S.cost = b.summary.final_cost;

  const double ssr = covariance(bc, b.theta, s, opt, table, res);
  if (std::isnan(ssr)) return finish();
  if (opt.profile) profiles(bc, b.theta, ssr, s, opt, res);
  return finish();
}

}  // namespace cvsid::fitting
