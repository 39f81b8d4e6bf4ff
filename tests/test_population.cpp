// Population (mixed-effects) fits, fitting/population.hpp:
//   - a linear random-intercept model with a shared slope, balanced design: the fit equals the
//     closed-form maximum-likelihood estimates (derived in the test: between/within sums of
//     squares) and their -2LL; the intercept's standard error is sqrt((sigma^2 + n tau^2)/(N n));
//   - a nonlinear model: the Laplace objective at the final modes equals the linearised -2LL of
//     the last population step (the FOCE-I identity at the modes);
//   - option validation names the field;
//   - recovery on a small synthetic population simulated with the engine (model D, two cuff
//     readings per patient, ln K2 = theta0 + theta_age (age - 40) + theta_sex female + eta,
//     omega 0.3, noise sd 5 mmHg): theta_age and theta_sex within their 95 % intervals, omega
//     within the band stated there.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "core/models/closed_loop.hpp"
#include "fitting/fit.hpp"
#include "fitting/population.hpp"
#include "base/format.hpp"
#include "results/h5file.hpp"
#include "results/population_io.hpp"
#include "test_util.hpp"

using namespace cvsid;
using namespace cvsid::fitting;

namespace {

// y_j = psi + c t_j: psi the random intercept, c shared (not exponentiated: the fit is generic
// in what the model does with its "log" parameters).
class LinearModel final : public PatientModel {
 public:
  LinearModel(std::vector<double> t, std::vector<double> y) : t_(std::move(t)), y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    for (size_t j = 0; j < t_.size(); ++j) {
      r.push_back(p[0] + p[1] * t_[j] - y_[j]);
      jac.push_back(1.0);
      jac.push_back(t_[j]);
    }
    return true;
  }

 private:
  std::vector<double> t_, y_;
};

PopulationOptions linear_options() {
  PopulationOptions o;
  o.random_names = {"a"};
  o.shared_names = {"c"};
  o.beta_names = {"a:intercept"};
  o.beta0 = {0.0};
  o.phi0 = {0.0};
  o.omega0 = {1.0};
  o.sigma0 = 1.0;
  o.psi_lo = {-100};
  o.psi_hi = {100};
  o.param_tolerance = 1e-4;
  o.ll_tolerance = 1e-8;
  return o;
}

}  // namespace

TEST(Population, LinearRandomInterceptEqualsClosedFormML) {
  const int N = 30, n = 4;
  const std::vector<double> t = {-1.5, -0.5, 0.5, 1.5};  // centred: c is orthogonal to the intercepts
  std::mt19937_64 rng(7);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<std::vector<double>> y(N);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < N; ++i) {
    const double b = 2.0 + 0.8 * z(rng);
    for (int j = 0; j < n; ++j) y[i].push_back(b + 0.7 * t[j] + 0.5 * z(rng));
    pts.push_back({[t, yi = y[i]] { return std::make_unique<LinearModel>(t, yi); }, {1.0}});
  }
  // Closed form (balanced one-way random effects with a within-group covariate, ML):
  // c = sum t_j y_ij / (N sum t_j^2); mu = grand mean; sigma^2 = SSW / (N (n - 1)) with SSW the
  // within sum of squares after c; n tau^2 + sigma^2 = SSB / N, SSB = n sum (ybar_i - mu)^2.
  double stt = 0, sty = 0, mu = 0;
  for (double v : t) stt += v * v;
  std::vector<double> ybar(N, 0.0);
  for (int i = 0; i < N; ++i) {
    for (int j = 0; j < n; ++j) sty += t[j] * y[i][j], ybar[i] += y[i][j] / n;
    mu += ybar[i] / N;
  }
  const double c = sty / (N * stt);
  double ssw = 0, ssb = 0;
  for (int i = 0; i < N; ++i) {
    for (int j = 0; j < n; ++j) ssw += std::pow(y[i][j] - ybar[i] - c * t[j], 2);
    ssb += n * std::pow(ybar[i] - mu, 2);
  }
  const double s2 = ssw / (N * (n - 1)), tau2 = (ssb / N - s2) / n;
  ASSERT_GT(tau2, 0);
  const double m2ll = N * (n - 1) * std::log(s2) + N * std::log(s2 + n * tau2) + N * n * std::log(2 * M_PI) + N * n;

  const PopulationResult r = fit_population(pts, linear_options());
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_NEAR(r.beta[0], mu, 1e-6);
  EXPECT_NEAR(r.phi[0], c, 1e-6);
  EXPECT_NEAR(r.sigma, std::sqrt(s2), 1e-5);
  EXPECT_NEAR(r.omega[0], std::sqrt(tau2), 1e-5);
  EXPECT_NEAR(r.m2ll, m2ll, 1e-6);
  EXPECT_NEAR(r.beta_se[0], std::sqrt((s2 + n * tau2) / (N * n)), 1e-6);
  EXPECT_NEAR(r.phi_se[0], std::sqrt(s2 / (N * stt)), 1e-6);
  EXPECT_EQ(r.n_params, 4);
  EXPECT_EQ(r.n_obs, N * n);
  EXPECT_NEAR(r.aic, m2ll + 8, 1e-6);
  EXPECT_NEAR(r.bic, m2ll + 4 * std::log(N * n), 1e-6);
  // The modes are the BLUPs: tau^2 / (tau^2 + sigma^2 / n) (ybar_i - c tbar - mu), tbar = 0.
  for (int i = 0; i < N; ++i) EXPECT_NEAR(r.patients[i].eta[0], tau2 / (tau2 + s2 / n) * (ybar[i] - mu), 1e-6);
}

namespace {
// y_j = exp(psi) t_j / (1 + exp(psi) t_j) + c: saturating, nonlinear in psi.
class SaturatingModel final : public PatientModel {
 public:
  explicit SaturatingModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    const double k = std::exp(p[0]);
    for (size_t j = 0; j < y_.size(); ++j) {
      const double t = 0.5 * (j + 1), f = k * t / (1 + k * t);
      r.push_back(f + p[1] - y_[j]);
      jac.push_back(f * (1 - f));  // d f / d ln k
      jac.push_back(1.0);
    }
    return true;
  }

 private:
  std::vector<double> y_;
};

// 40 patients of SaturatingModel: ln k ~ N(0.3, 0.4^2), c = 0.2, noise sd 0.02, 5 readings each.
std::vector<PopulationPatient> saturating_population() {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 40; ++i) {
    const double k = std::exp(0.3 + 0.4 * z(rng));
    std::vector<double> y;
    for (int j = 0; j < 5; ++j) y.push_back(k * 0.5 * (j + 1) / (1 + k * 0.5 * (j + 1)) + 0.2 + 0.02 * z(rng));
    pts.push_back({[y] { return std::make_unique<SaturatingModel>(y); }, {1.0}});
  }
  return pts;
}

PopulationOptions saturating_options() {
  PopulationOptions o = linear_options();
  o.omega0 = {0.2};
  o.sigma0 = 0.05;
  o.ll_tolerance = 1e-6;
  return o;
}
}  // namespace

TEST(Population, LaplaceAtTheModesEqualsTheLinearisedObjective) {
  const std::vector<PopulationPatient> pts = saturating_population();
  PopulationOptions o = saturating_options();
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  // At converged modes the nonlinear Laplace objective and the linear-Gaussian -2LL of the
  // model linearised there agree to the stopping rule's precision.
  EXPECT_NEAR(r.m2ll, r.m2ll_linearised, 1e-3);
  EXPECT_EQ(r.m2ll, r.m2ll_trace.back());  // the trace ends at the reported values
  for (size_t k = 1; k < r.m2ll_trace.size(); ++k) EXPECT_LE(r.m2ll_trace[k], r.m2ll_trace[k - 1] + 1e-6 + 1.0) << k;  // the rise step (c) lets pass
  EXPECT_NEAR(r.beta[0], 0.3, 3 * r.beta_se[0]);
  EXPECT_NEAR(r.phi[0], 0.2, 3 * r.phi_se[0]);
}

namespace {
// y_j = exp(psi) t_j + exp(c): the shared shift exp(c) makes the population step's Gauss-Newton
// update of c overshoot from below (from c0 = c* - 3 it proposes c0 + e^3 - 1 = c* + 16).
class ShiftModel final : public PatientModel {
 public:
  explicit ShiftModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    const double k = std::exp(p[0]), s = std::exp(p[1]);
    for (size_t j = 0; j < y_.size(); ++j) {
      const double t = 1.0 + j;
      r.push_back(k * t + s - y_[j]);
      jac.push_back(k * t);
      jac.push_back(s);
    }
    return true;
  }

 private:
  std::vector<double> y_;
};
}  // namespace

TEST(Population, OvershootingStepIsHalvedUntilTheLaplaceObjectiveFalls) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> z(0.0, 1.0);
  const double c_true = std::log(2.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 30; ++i) {
    const double k = std::exp(0.3 * z(rng));
    std::vector<double> y;
    for (int j = 0; j < 4; ++j) y.push_back(k * (1.0 + j) + 2.0 + 0.05 * z(rng));
    pts.push_back({[y] { return std::make_unique<ShiftModel>(y); }, {1.0}});
  }
  PopulationOptions o = linear_options();
  o.phi0 = {c_true - 3};
  o.omega0 = {0.3};
  o.sigma0 = 0.5;
  o.max_outer = 30;
  o.param_tolerance = 1e-3;
  o.ll_tolerance = 1e-6;
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_GE(r.step_halvings.at(0), 3);  // e^3 - 1 = 19 is cut to below 19/8 before -2LL falls
  // Non-increasing up to the accepted slack: ll_tolerance + 5e-4 per patient (the modes' precision).
  for (size_t k = 1; k < r.m2ll_trace.size(); ++k) EXPECT_LE(r.m2ll_trace[k], r.m2ll_trace[k - 1] + 1e-6 + 30 * 5e-4) << k;
  EXPECT_NEAR(r.phi[0], c_true, 3 * r.phi_se[0]);
  EXPECT_NEAR(r.sigma, 0.05, 0.02);
  // The same fit taking every step whole: the first step throws c far above its value, and the
  // fit is not back within the same number of iterations.
  o.max_halvings = 0;
  o.max_outer = r.outer_iterations;
  const PopulationResult u = fit_population(pts, o);
  ASSERT_FALSE(u.m2ll_trace.empty());
  EXPECT_GT(u.m2ll_trace.front(), r.m2ll_trace.front() + 100) << "the whole first step did not overshoot";
  EXPECT_GT(u.m2ll, r.m2ll + 1);
}

// A fit continued from the checkpoint of its second outer iteration ends where the
// uninterrupted fit ends: the checkpoint's modes were converged, so the modes recomputed from
// them are the same, and so is every later step.
TEST(Population, FitResumedFromACheckpointEndsAsTheUninterruptedFit) {
  const std::vector<PopulationPatient> pts = saturating_population();
  PopulationOptions o = saturating_options();
  std::vector<PopulationCheckpoint> cks;
  o.on_checkpoint = [&](const PopulationCheckpoint& c) { cks.push_back(c); };
  const PopulationResult full = fit_population(pts, o);
  ASSERT_TRUE(full.converged) << full.message;
  ASSERT_GE(cks.size(), 3u);  // iterations 1, 2, ... and the end
  EXPECT_TRUE(cks.back().finished);
  EXPECT_FALSE(cks[1].finished);
  EXPECT_EQ(cks[1].outer_iterations, 2);
  ASSERT_GT(full.outer_iterations, 2);

  const PopulationCheckpoint at2 = cks[1];
  o.resume = &at2;
  cks.clear();
  const PopulationResult resumed = fit_population(pts, o);
  ASSERT_TRUE(resumed.converged) << resumed.message;
  EXPECT_EQ(resumed.outer_iterations, full.outer_iterations);
  ASSERT_EQ(resumed.m2ll_trace.size(), full.m2ll_trace.size());
  EXPECT_EQ(resumed.m2ll_trace[0], full.m2ll_trace[0]);  // the history carried over
  EXPECT_NEAR(resumed.m2ll, full.m2ll, 1e-6);
  EXPECT_NEAR(resumed.beta[0], full.beta[0], 1e-6 * full.beta_se[0]);
  EXPECT_NEAR(resumed.phi[0], full.phi[0], 1e-6 * full.phi_se[0]);
  EXPECT_NEAR(resumed.omega[0], full.omega[0], 1e-6 * full.omega_se[0]);
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_NEAR(resumed.patients[i].eta[0], full.patients[i].eta[0], 1e-6) << i;

  // Resumed from the end: no outer iteration, the outputs of the finished fit.
  const PopulationCheckpoint end = cks.back();
  o.resume = &end;
  const PopulationResult again = fit_population(pts, o);
  EXPECT_TRUE(again.converged);
  EXPECT_EQ(again.outer_iterations, full.outer_iterations);
  EXPECT_NEAR(again.m2ll, full.m2ll, 1e-6);
  EXPECT_EQ(again.message, resumed.message);

  // A checkpoint of another model is refused, naming what differs.
  PopulationCheckpoint other = at2;
  other.beta.push_back(0.0);
  o.resume = &other;
  EXPECT_NE(test_util::error_of([&] { fit_population(pts, o); })
                .find("resume: the checkpoint holds 2 coefficients, 1 shared and 1 random parameters for 40 patients; the fit "
                      "has 1, 1, 1 and 40"),
            std::string::npos);
}

// PopulationOptions::stop (SIGINT from Python): set during outer iteration 2, the fit ends after
// it with its checkpoint unfinished; resumed from that checkpoint it ends as the uninterrupted fit.
TEST(Population, StoppedFitResumesAsTheUninterruptedFit) {
  const std::vector<PopulationPatient> pts = saturating_population();
  PopulationOptions o = saturating_options();
  const PopulationResult full = fit_population(pts, o);
  ASSERT_TRUE(full.converged) << full.message;
  ASSERT_GT(full.outer_iterations, 2);
  std::atomic<bool> stop{false};
  std::vector<PopulationCheckpoint> cks;
  o.stop = &stop;
  o.on_iteration = [&](int it, double, double, double, int, double) { stop = it >= 2; };
  o.on_checkpoint = [&](const PopulationCheckpoint& c) { cks.push_back(c); };
  const PopulationResult part = fit_population(pts, o);
  EXPECT_TRUE(part.interrupted);
  EXPECT_EQ(part.outer_iterations, 2);
  ASSERT_EQ(cks.size(), 2u);
  EXPECT_FALSE(cks.back().finished);
  const PopulationCheckpoint at2 = cks.back();
  stop = false;
  o.on_iteration = nullptr;
  o.resume = &at2;
  const PopulationResult resumed = fit_population(pts, o);
  EXPECT_FALSE(resumed.interrupted);
  ASSERT_TRUE(resumed.converged) << resumed.message;
  EXPECT_EQ(resumed.outer_iterations, full.outer_iterations);
  EXPECT_NEAR(resumed.m2ll, full.m2ll, 1e-6);
  EXPECT_NEAR(resumed.beta[0], full.beta[0], 1e-6 * full.beta_se[0]);
  EXPECT_NEAR(resumed.omega[0], full.omega[0], 1e-6 * full.omega_se[0]);
}

// A shared parameter the readings do not depend on (its Jacobian column is zero) stays at its
// start with no standard error, and the message says so; the rest of the fit is unaffected.
TEST(Population, SharedParameterWithoutInformationIsHeldAndFlagged) {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 20; ++i) {
    std::vector<double> y;
    const double b = 1 + 0.5 * z(rng);
    for (int j = 0; j < 3; ++j) y.push_back(b + 0.2 * z(rng));
    pts.push_back({[y] { return std::make_unique<LinearModel>(std::vector<double>{0, 0, 0}, y); }, {1.0}});
  }
  PopulationOptions o = linear_options();
  o.phi0 = {0.7};
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.phi[0], 0.7);
  EXPECT_TRUE(std::isnan(r.phi_se[0]));
  EXPECT_TRUE(std::isfinite(r.beta_se[0]));
  EXPECT_NE(r.message.find("c: no information in the readings (held at its start, no standard error)"), std::string::npos)
      << r.message;
}

// Extrapolation (step d): on a saturating model with four noisy readings per patient the plain
// alternation oscillates (successive steps antiparallel, each about 0.99 times the last: after
// 200 iterations it still moves by 0.1 standard errors); Aitken's rule damps the oscillation
// and the fit converges to 1e-3 standard errors in a few tens of iterations, inside the band
// the plain iteration swings in.
namespace {
// 60 patients of SaturatingModel with four noisy readings each: ln k ~ N(0.3, 0.5^2), c = 0.2,
// noise sd 0.1.
std::vector<PopulationPatient> oscillating_population() {
  std::mt19937_64 rng(21);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 60; ++i) {
    const double k = std::exp(0.3 + 0.5 * z(rng));
    std::vector<double> y;
    for (int j = 0; j < 4; ++j) y.push_back(k * 0.5 * (j + 1) / (1 + k * 0.5 * (j + 1)) + 0.2 + 0.1 * z(rng));
    pts.push_back({[y] { return std::make_unique<SaturatingModel>(y); }, {1.0}});
  }
  return pts;
}
}  // namespace

TEST(Population, ExtrapolatedStepsConvergeWhereThePlainAlternationOscillates) {
  const std::vector<PopulationPatient> pts = oscillating_population();
  PopulationOptions o = saturating_options();
  o.param_tolerance = 1e-3;
  o.max_outer = 40;
  o.max_newton = 0;  // both compare the alternation's fixed point, without step (e)
  const PopulationResult fast = fit_population(pts, o);
  ASSERT_TRUE(fast.converged) << fast.message;
  EXPECT_TRUE(std::any_of(fast.step_extrapolation.begin(), fast.step_extrapolation.end(), [](double f) { return f < 0.6; }));
  o.extrapolate = false;
  o.max_outer = 200;
  std::vector<double> beta;
  o.on_iteration = [&](int, double, double, double, int, double) {};
  const PopulationResult slow = fit_population(pts, o);
  EXPECT_FALSE(slow.converged) << "the plain alternation converged: the test no longer shows the oscillation";
  EXPECT_GT(slow.outer_iterations, 4 * fast.outer_iterations);
  EXPECT_NEAR(fast.beta[0], slow.beta[0], 0.3 * slow.beta_se[0]);
  EXPECT_NEAR(fast.phi[0], slow.phi[0], 0.3 * slow.phi_se[0]);
  EXPECT_NEAR(fast.m2ll, slow.m2ll, 0.5);  // the plain iteration's -2LL swings by +-0.25
}

namespace {
// y_j = E (1 - exp(-k t_j)), E = exp(psi_0), k = exp(psi_1): both random, readings from the rise
// to the plateau, so each patient's data inform both.
class RiseModel final : public PatientModel {
 public:
  explicit RiseModel(std::vector<double> y) : y_(std::move(y)) {}
  static constexpr double kT[] = {0.25, 0.5, 1, 2, 4, 8};
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    const double E = std::exp(p[0]), k = std::exp(p[1]);
    for (size_t j = 0; j < y_.size(); ++j) {
      const double e = std::exp(-k * kT[j]);
      r.push_back(E * (1 - e) - y_[j]);
      jac.push_back(E * (1 - e));        // d / d ln E
      jac.push_back(E * e * k * kT[j]);  // d / d ln k
    }
    return true;
  }

 private:
  std::vector<double> y_;
};

// N patients of RiseModel: (ln E, ln k) ~ N((0, 0), Omega), sds 0.3 and correlation 0.5, noise sd 0.02.
std::vector<PopulationPatient> correlated_population(int N, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < N; ++i) {
    const double z1 = z(rng), z2 = z(rng);
    const double E = std::exp(0.3 * z1), k = std::exp(0.3 * (0.5 * z1 + std::sqrt(0.75) * z2));
    std::vector<double> y;
    for (double t : RiseModel::kT) y.push_back(E * (1 - std::exp(-k * t)) + 0.02 * z(rng));
    pts.push_back({[y] { return std::make_unique<RiseModel>(y); }, {1, 0, 0, 1}});
  }
  return pts;
}

PopulationOptions correlated_options() {
  PopulationOptions o;
  o.random_names = {"E", "k"};
  o.beta_names = {"E:intercept", "k:intercept"};
  o.beta0 = {0.2, -0.2};
  o.omega0 = {0.5, 0.5};
  o.sigma0 = 0.05;
  o.psi_lo = {-5, -5};
  o.psi_hi = {5, 5};
  o.param_tolerance = 1e-3;
  o.ll_tolerance = 1e-6;
  return o;
}
}  // namespace

// Two random effects with sds 0.3 and correlation 0.5 (the truth of the simulation): with a full
// Omega both sds and the correlation are recovered within their 95 % intervals, the sds within
// 25 %; the diagonal fit of the same data is rejected by the likelihood-ratio test (df 1) and
// reports no correlation.
TEST(Population, CorrelatedRandomEffectsAreRecoveredWithAFullOmega) {
  const auto pts = correlated_population(200, 20261222);
  PopulationOptions o = correlated_options();
  o.omega_block = {0, 0};
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  ASSERT_EQ(r.omega_corr.size(), 4u);
  for (int j = 0; j < 2; ++j) {
    EXPECT_NEAR(r.omega[j], 0.3, 1.96 * r.omega_se[j]) << j;
    EXPECT_NEAR(r.omega[j], 0.3, 0.25 * 0.3) << j;
    EXPECT_NEAR(r.omega_cov[j * 3], r.omega[j] * r.omega[j], 1e-12) << j;
  }
  EXPECT_NEAR(r.omega_corr[1], 0.5, 1.96 * r.omega_corr_se[1]);
  EXPECT_GT(r.omega_corr_se[1], 0.01);
  EXPECT_EQ(r.omega_corr[1], r.omega_corr[2]);
  EXPECT_NEAR(r.omega_cov[1], r.omega_corr[1] * r.omega[0] * r.omega[1], 1e-12);
  EXPECT_EQ(r.n_params, 6);  // 2 intercepts, 2 sds, 1 correlation, sigma
  EXPECT_NEAR(r.sigma, 0.02, 0.003);
  std::printf("omega %.3f (se %.3f), %.3f (se %.3f), correlation %.3f (se %.3f), sigma %.4f\n", r.omega[0],
              r.omega_se[0], r.omega[1], r.omega_se[1], r.omega_corr[1], r.omega_corr_se[1], r.sigma);

  o.omega_block.clear();
  const PopulationResult d = fit_population(pts, o);
  ASSERT_TRUE(d.converged) << d.message;
  EXPECT_EQ(d.n_params, 5);
  EXPECT_EQ(d.omega_corr[1], 0.0);
  EXPECT_TRUE(std::isnan(d.omega_corr_se[1]));
  EXPECT_LT(chi2_survival(d.m2ll - r.m2ll, 1), 0.05) << d.m2ll << " vs " << r.m2ll;
}

// The objective with Omega as a full matrix reduces to the diagonal one where the correlation is
// 0 (Omega = diag(sd^2) either way): the finished diagonal fit, given as the checkpoint a
// full-Omega fit resumes from (outputs only), gives the same Laplace and linearised -2LL as the
// diagonal fit resumed from it; with a correlation of 0.5 (the patients' A columns overlap) both change.
TEST(Population, FullOmegaObjectiveAtZeroCorrelationIsTheDiagonalOne) {
  const auto pts = correlated_population(40, 20261223);
  PopulationOptions o = correlated_options();
  PopulationCheckpoint end;
  o.on_checkpoint = [&](const PopulationCheckpoint& c) { end = c; };
  fit_population(pts, o);
  ASSERT_TRUE(end.finished);
  o.on_checkpoint = nullptr;
  o.resume = &end;
  const PopulationResult diag = fit_population(pts, o);
  o.omega_block = {0, 0};
  const PopulationResult full = fit_population(pts, o);
  EXPECT_NEAR(full.m2ll, diag.m2ll, 1e-9 * std::abs(diag.m2ll));
  EXPECT_NEAR(full.m2ll_linearised, diag.m2ll_linearised, 1e-9 * std::abs(diag.m2ll_linearised));
  EXPECT_EQ(full.n_params, diag.n_params + 1);  // the correlation
  end.omega_corr = {1, 0.5, 0.5, 1};
  const PopulationResult corr = fit_population(pts, o);
  EXPECT_GT(std::abs(corr.m2ll_linearised - diag.m2ll_linearised), 1e-3);
  EXPECT_GT(std::abs(corr.m2ll - diag.m2ll), 1e-3);
}

// newton_check (--laplace-check): on the saturating population of the extrapolation test the
// alternation settles at a fixed point 1.6 -2LL units above the Laplace minimum (measured); the
// Newton steps from there end converged at a lower -2LL, the FOCE-I identity holding there.
TEST(Population, LaplaceCheckMovesTheFixedPointToTheLaplaceMinimum) {
  const std::vector<PopulationPatient> pts = oscillating_population();
  PopulationOptions o = saturating_options();
  o.param_tolerance = 1e-3;
  o.max_outer = 40;
  const PopulationResult plain = fit_population(pts, o);
  ASSERT_TRUE(plain.converged) << plain.message;
  EXPECT_TRUE(std::none_of(plain.step_newton.begin(), plain.step_newton.end(), [](int v) { return v == 1; }));
  o.newton_check = true;
  const PopulationResult checked = fit_population(pts, o);
  ASSERT_TRUE(checked.converged) << checked.message;
  EXPECT_EQ(checked.step_newton.back(), 1);
  EXPECT_LT(checked.m2ll, plain.m2ll - 1);
  EXPECT_NEAR(checked.m2ll, checked.m2ll_linearised, 1e-3);
}

TEST(Population, OptionsAreValidatedNamingTheField) {
  PopulationOptions o = linear_options();
  o.omega0 = {0.0};
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("omega0=0: must be within (0, 10)"), std::string::npos);
  o = linear_options();
  o.sigma = -1;
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("sigma=-1: must be >= 0"), std::string::npos);
  o = linear_options();
  o.random_names.clear();
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("random: at least one"), std::string::npos);
  o = linear_options();
  o.max_halvings = -1;
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("max_halvings=-1: must be >= 0"), std::string::npos);
  o = linear_options();
  o.omega_block = {0, 0};
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("omega_block: 2 block numbers for 1 random-effect parameters"),
            std::string::npos);
  o = linear_options();
  o.max_newton = -1;
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("max_newton=-1: must be >= 0"), std::string::npos);
  o = linear_options();
  o.beta0 = {0.0, 1.0};
  EXPECT_NE(test_util::error_of([&] { o.validate(); }).find("beta0: one start value per population parameter (1)"),
            std::string::npos);
}

TEST(Population, FailingPatientIsExcludedWithItsReason) {
  class Failing final : public PatientModel {
   public:
    bool eval(const std::vector<double>&, std::vector<double>&, std::vector<double>&, std::string& msg) const override {
      msg = "integrator failure at t = 3 s";
      return false;
    }
  };
  std::mt19937_64 rng(3);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 20; ++i) {
    std::vector<double> y;
    const double b = 1 + z(rng);
    for (int j = 0; j < 3; ++j) y.push_back(b + 0.3 * z(rng));
    pts.push_back({[y] { return std::make_unique<LinearModel>(std::vector<double>{-1, 0, 1}, y); }, {1.0}});
  }
  pts.push_back({[] { return std::make_unique<Failing>(); }, {1.0}});
  pts.push_back({[]() -> std::unique_ptr<PatientModel> { throw InputError("P9.csv: no such file"); }, {1.0}});
  const PopulationResult r = fit_population(pts, linear_options());
  EXPECT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.n_patients_used, 20);
  EXPECT_EQ(r.patients[20].status, FitStatus::Failed);
  EXPECT_NE(r.patients[20].message.find("excluded: model failed at the conditional mode's start: integrator failure"),
            std::string::npos)
      << r.patients[20].message;
  EXPECT_NE(r.patients[21].message.find("excluded: P9.csv: no such file"), std::string::npos);
  EXPECT_NE(r.message.find("2 patient(s) excluded"), std::string::npos);
}

namespace {

// A UCI-like exercise test shortened for CI: rest to 20 s (cuff reading at 15 s), then HR and
// workload ramp linearly to the peak at 60 s (cuff reading at 60 s); HR from the patient's
// resting HR to 85 % of 220 - age.
struct SynthPatient {
  InputSignals in;
  Readings r;
  double age = 0, female = 0, ln_k2 = 0;
};

InputSignals protocol(double hr_rest, double hr_peak) {
  InputSignals s;
  const std::vector<double> t = {0, 20, 60};
  s.channels = {PiecewiseLinear{t, {hr_rest, hr_rest, hr_peak}}, PiecewiseLinear{t, {0, 0, 1}}};
  return s;
}

CvodesOptions kernel_tol() {
  CvodesOptions o;
  o.rtol = o.atol = 1e-5;
  return o;
}

// Readings of model D at the truth plus N(0, 5^2) noise: the engine's own reading definition
// (fitting/problem.hpp), so the data are what the fitted model would read.
std::vector<SynthPatient> synthetic_population(int N, double theta0, double theta_age, double theta_sex, double omega,
                                               double noise, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<SynthPatient> out;
  const auto table = models::ClosedLoop::params();
  for (int i = 0; i < N; ++i) {
    SynthPatient s;
    s.age = 25 + 50 * (i + U(rng)) / N;  // ages spread evenly over 25-75
    s.female = i % 2;
    s.ln_k2 = theta0 + theta_age * (s.age - 40) + theta_sex * s.female + omega * z(rng);
    s.in = protocol(60 + 20 * U(rng), 0.85 * (220 - s.age));
    Readings r{{15.0, 60.0}, {100, 100}, {70, 70}};
    auto pb = make_closed_loop_problem(s.in, 0.0, r, "ao", kernel_tol(), FitIntegrator::lanes);
    std::vector<double> p;
    for (const auto& q : table) p.push_back(q.value);
    p[models::ClosedLoop::K2] = std::exp(s.ln_k2);
    Prediction pred;
    const auto o = pb->simulate(p, {}, pred);
    EXPECT_TRUE(o.ok()) << o.message;
    for (int k = 0; k < 2; ++k) r.sbp[k] = pred.sbp[k] + noise * z(rng), r.dbp[k] = pred.dbp[k] + noise * z(rng);
    s.r = r;
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace

TEST(Population, SyntheticModelDPopulationRecoversAgeAndSexEffects) {
  const double theta0 = std::log(0.48), theta_age = -0.02, theta_sex = -0.3, omega = 0.3;
  const auto pop = synthetic_population(24, theta0, theta_age, theta_sex, omega, 5.0, 20261217);
  const auto table = models::ClosedLoop::params();
  std::vector<double> p;
  for (const auto& q : table) p.push_back(q.value);
  std::vector<PopulationPatient> pts;
  for (const auto& s : pop)
    pts.push_back({[&s, p] {
                     return make_problem_model(make_closed_loop_problem(s.in, 0.0, s.r, "ao", kernel_tol(), FitIntegrator::lanes),
                                               p, {models::ClosedLoop::K2});
                   },
                   {1.0, s.age - 40, s.female}});
  PopulationOptions o;
  o.random_names = {"K2"};
  o.beta_names = {"K2:intercept", "K2:age", "K2:sex"};
  o.beta0 = {std::log(0.48), 0, 0};
  o.omega0 = {0.5};
  o.psi_lo = {std::log(0.48 / 100)};
  o.psi_hi = {std::log(0.48 * 100)};
  o.threads = 2;
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.n_patients_used, 24);
  EXPECT_NEAR(r.beta[1], theta_age, 1.96 * r.beta_se[1]);
  EXPECT_NEAR(r.beta[2], theta_sex, 1.96 * r.beta_se[2]);
  EXPECT_NEAR(r.sigma, 5.0, 1.96 * r.sigma_se);
  EXPECT_NEAR(r.omega[0], omega, 1.96 * r.omega_se[0]);
  std::printf("theta_age %.4f (se %.4f), theta_sex %.3f (se %.3f), omega %.3f (se %.3f), sigma %.2f (se %.2f), "
              "shrinkage %.2f\n",
              r.beta[1], r.beta_se[1], r.beta[2], r.beta_se[2], r.omega[0], r.omega_se[0], r.sigma, r.sigma_se,
              r.shrinkage[0]);
}

TEST(Population, ChiSquareSurvivalAtTabulatedQuantiles) {
  // 95 % and 99 % quantiles of chi-square with 1-4 degrees of freedom (NIST/SEMATECH table).
  EXPECT_NEAR(chi2_survival(3.841458820694124, 1), 0.05, 1e-12);
  EXPECT_NEAR(chi2_survival(5.991464547107979, 2), 0.05, 1e-12);
  EXPECT_NEAR(chi2_survival(7.814727903251178, 3), 0.05, 1e-12);
  EXPECT_NEAR(chi2_survival(9.487729036781154, 4), 0.05, 1e-12);
  EXPECT_NEAR(chi2_survival(6.634896601021214, 1), 0.01, 1e-12);
  EXPECT_NEAR(chi2_survival(11.34486673014437, 3), 0.01, 1e-12);
  EXPECT_EQ(chi2_survival(0.0, 2), 1.0);
}

TEST(PopulationCli, BadSettingsAreRefusedNamingTheFlag) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_cli";
  const std::string cohort = std::string(" --cohort '") + CVSID_SOURCE_DIR + "/data/sets/synthetic/patients.csv'";
  const std::string out = " --out '" + (dir / "p.h5").string() + "'";
  struct Case {
    std::string args, message;
  } cases[] = {
      {"--random K9", "cvsid: error: --random K9: unknown parameter K9 for model closed-loop (known: "},
      {"--random K2 --covariates 'T1: age'", "cvsid: error: --covariates T1: age: T1 is not a random-effect parameter (--random K2)"},
      {"--random K2 --covariates 'K2 age'", "cvsid: error: --covariates K2 age: \"K2 age\": expected PARAM: term, term"},
      {"--random K2 --covariates 'K2: agee'", "cvsid: error: --covariates K2: \"agee\""},
      {"--random K2 --candidates 'k_w,k_v'", "must contain the random-effect parameter(s) K2"},
      {"--random K2 --fixed K2", "cvsid: error: --fixed: K2 is already a random-effect parameter (--random)"},
      {"--random K2 --free K2", "cvsid: error: --free K2: not used with --population (use --random and --fixed)"},
      {"--random K2 --sigma -1", "cvsid: error: --sigma: -1: must be within (0, 450] mmHg"},
      {"--random K2 --omega bogus", "cvsid: error: --omega bogus: must be diagonal, full or block:A,B[;C,D]"},
      {"--random K2 --omega 'block:K2,T1'", "cvsid: error: --omega block:K2,T1: T1 is not a random-effect parameter"},
      {"--candidates 'K2 | k_w | k_v'", "cvsid: error: --candidates \"K2 | k_w | k_v\": expected RANDOM | SHARED (one '|')"},
      {"--candidates ' | k_w'", "cvsid: error: --candidates \"| k_w\": at least one random-effect parameter before '|'"},
      {"--candidates 'K2 | k_w; K2,k_w'", "cvsid: error: --candidates \"K2,k_w\": needs --random, or RANDOM | SHARED"},
  };
  for (const auto& c : cases) {
    const auto r = test_util::run_cvsid("fit --population" + cohort + out + " " + c.args, dir);
    EXPECT_EQ(r.status, 2) << c.args << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << ": " << r.err;
  }
  const auto r = test_util::run_cvsid("fit" + cohort + out + " --random K2 --candidates 'K2; K2,k_w'", dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--candidates: needs --population"), std::string::npos) << r.err;
  // The same settings from a fit.toml (keys: the flag names): read, then refused alike.
  std::ofstream(dir / "pop.toml") << "population = true\nrandom = [\"K9\"]\ncovariates = \"K2: age, sex\"\n";
  const auto t = test_util::run_cvsid("fit --config '" + (dir / "pop.toml").string() + "'" + cohort + out, dir);
  EXPECT_EQ(t.status, 2);
  EXPECT_NE(t.err.find("cvsid: error: --random K9: unknown parameter K9"), std::string::npos) << t.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "p.h5"));
}

TEST(PopulationCli, CandidatesWriteTheSelectionTableAndTheChosenFit) {
  // The bundled synthetic cohort (6 patients), beat readings of the first 20 s: three candidates,
  // K2 random alone, with k_w shared, and K2 and k_w both random and correlated (--omega full);
  // each nested in the next, so three likelihood-ratio tests.
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_cli2";
  std::filesystem::remove_all(dir);
  const std::string out = (dir / "p.h5").string();
  const auto r = test_util::run_cvsid(std::string("--threads 2 fit --population --cohort '") + CVSID_SOURCE_DIR +
                                          "/data/sets/synthetic/patients.csv' --until 20 --random K2 --covariates 'K2: age' "
                                          "--candidates 'K2; K2,k_w; K2,k_w |' --omega full --out '" + out + "'",
                                      dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto f = results::File::open(out, results::Mode::ReadOnly);
  EXPECT_EQ(f.read_attr_int("/population", "population_version"), 4);  // docs/schema.md
  EXPECT_EQ(f.read_attr_int("/population", "n_patients"), 6);
  const std::vector<std::string> names{"K2", "K2,k_w", "K2,k_w |"};
  EXPECT_EQ(f.read_strings("/population/selection/candidate"), names);
  const auto m2ll = f.read_doubles("/population/selection/m2ll").data;
  const auto k = f.read_ints("/population/selection/n_params").data;
  // K2's intercept and age term, omega, sigma; + k_w shared; or + k_w's intercept, omega and
  // the correlation
  EXPECT_EQ(k, (std::vector<std::int64_t>{4, 5, 7}));
  const auto aic = f.read_doubles("/population/selection/aic").data;
  for (size_t c = 0; c < 3; ++c) EXPECT_NEAR(aic[c], m2ll[c] + 2 * k[c], 1e-9);
  EXPECT_EQ(f.read_strings("/population/selection/lrt_smaller"), (std::vector<std::string>{"K2", "K2", "K2,k_w"}));
  EXPECT_EQ(f.read_strings("/population/selection/lrt_larger"), (std::vector<std::string>{"K2,k_w", "K2,k_w |", "K2,k_w |"}));
  EXPECT_EQ(f.read_ints("/population/selection/lrt_df").data, (std::vector<std::int64_t>{1, 3, 2}));
  const double stat = f.read_doubles("/population/selection/lrt_statistic").data.at(0);
  EXPECT_NEAR(stat, m2ll[0] - m2ll[1], 1e-9);
  EXPECT_NEAR(f.read_doubles("/population/selection/lrt_p_value").data.at(0), chi2_survival(std::max(stat, 0.0), 1), 1e-12);
  const size_t best = std::min_element(aic.begin(), aic.end()) - aic.begin();
  EXPECT_EQ(f.read_attr_string("/population/selection", "chosen"), names[best]);
  EXPECT_NEAR(f.read_attr_double("/population", "aic"), aic[best], 1e-9);
  const size_t R = best == 2 ? 2 : 1;
  EXPECT_EQ(f.shape("/population/patients/individual"), (std::vector<std::size_t>{6, R}));
  EXPECT_EQ(f.shape("/population/omega_correlation"), (std::vector<std::size_t>{R, R}));
  // readings: observed = the measured values, ipred - observed = the residuals (rmse per patient)
  const auto idx = f.read_ints("/population/readings/patient_index").data;
  const auto obs = f.read_doubles("/population/readings/observed").data;
  const auto ipred = f.read_doubles("/population/readings/ipred").data;
  const auto rmse = f.read_doubles("/population/patients/rmse_mmHg").data;
  std::vector<double> ss(6, 0.0), n(6, 0.0);
  for (size_t m = 0; m < idx.size(); ++m) ss[idx[m]] += std::pow(ipred[m] - obs[m], 2), n[idx[m]] += 1;
  for (size_t i = 0; i < 6; ++i) EXPECT_NEAR(rmse[i], std::sqrt(ss[i] / n[i]), 1e-9);
}

#ifdef CVSID_MPIEXEC
// `mpirun -np 2`: each rank evaluates every other patient's modes and both take the same
// population steps, so rank 0 writes the file of a single process (every dataset and attribute
// but the wall times, bit for bit).
TEST(PopulationCli, TwoMpiRanksGiveTheSingleProcessFile) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_mpi";
  std::filesystem::remove_all(dir);
  const std::string one = (dir / "one.h5").string(), two = (dir / "two.h5").string();
  const std::string args = std::string("fit --population --cohort '") + CVSID_SOURCE_DIR +
                           "/data/sets/synthetic/patients.csv' --until 20 --random K2 --covariates 'K2: age' --fixed Emin_lv --out ";
  const auto r1 = test_util::run_cvsid("--threads 2 " + args + "'" + one + "'", dir);
  ASSERT_EQ(r1.status, 0) << r1.err;
  const auto r2 = test_util::run_cvsid("--threads 1 " + args + "'" + two + "'", dir,
                                       std::string("'") + CVSID_MPIEXEC + "' --allow-run-as-root --oversubscribe -np 2");
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_NE(r2.err.find("1 thread(s) x 2 MPI ranks"), std::string::npos) << r2.err;
  const auto a = results::File::open(one, results::Mode::ReadOnly), b = results::File::open(two, results::Mode::ReadOnly);
  const std::set<std::string> strings{"theta_names", "theta_kind", "theta_param", "theta_term", "random_names",
                                      "patient_id", "sex", "message", "kind"},
      ints{"step_halvings", "step_newton", "status", "n_readings", "n_simulations", "patient_index"};
  size_t compared = 0;
  for (const std::string g : {"/population", "/population/patients", "/population/readings"}) {
    const auto names = a.list(g);
    ASSERT_EQ(names, b.list(g)) << g;
    for (const auto& n : names) {
      const std::string p = g + "/" + n;
      if (n == "patients" || n == "readings" || n == "diagnostics" || n == "outer_wall_s") continue;  // diagnostics: test_population_diagnostics
      ++compared;
      if (strings.count(n))
        EXPECT_EQ(a.read_strings(p), b.read_strings(p)) << p;
      else if (ints.count(n))
        EXPECT_EQ(a.read_ints(p).data, b.read_ints(p).data) << p;
      else {  // bit for bit (NaN, e.g. the se of a coefficient without information, included)
        const auto x = a.read_doubles(p).data, y = b.read_doubles(p).data;
        ASSERT_EQ(x.size(), y.size()) << p;
        EXPECT_EQ(std::memcmp(x.data(), y.data(), x.size() * sizeof(double)), 0) << p;
      }
    }
  }
  EXPECT_GE(compared, 35u);
  for (const char* at : {"m2ll", "aic", "bic"})
    EXPECT_EQ(a.read_attr_double("/population", at), b.read_attr_double("/population", at)) << at;
  for (const char* at : {"outer_iterations", "n_simulations", "n_patients_used", "converged"})
    EXPECT_EQ(a.read_attr_int("/population", at), b.read_attr_int("/population", at)) << at;
  EXPECT_EQ(a.read_attr_string("/population", "message"), b.read_attr_string("/population", "message"));
}
#endif

// OUT.part holds a checkpoint after every outer iteration (/population_progress): `--resume`
// continues from the last one and ends with the uninterrupted fit's estimates; on a finished
// OUT it does nothing; on an OUT.part whose fit was finished (killed before the rename) it
// renames; with other settings it refuses, naming the difference. The interrupted state is built
// from the uninterrupted file's first checkpoint (the iteration a killed run would have left).
TEST(PopulationCli, ResumeContinuesFromTheLastCheckpoint) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_resume";
  std::filesystem::remove_all(dir);
  const std::string out = (dir / "p.h5").string(), part = out + ".part";
  const std::string args = std::string("--threads 2 fit --population --cohort '") + CVSID_SOURCE_DIR +
                           "/data/sets/synthetic/patients.csv' --until 20 --random K2 --covariates 'K2: age' --fixed Emin_lv --out '" +
                           out + "'";
  const auto r1 = test_util::run_cvsid(args, dir);
  ASSERT_EQ(r1.status, 0) << r1.err;
  const auto full = results::File::open(out, results::Mode::ReadOnly);
  const auto iters = full.read_attr_int("/population", "outer_iterations");
  ASSERT_GE(iters, 2) << "the test needs a fit of two or more outer iterations";
  const std::vector<std::string> groups = full.list("/population_progress/candidate_0");
  ASSERT_EQ(groups.size(), static_cast<size_t>(iters));  // iterations 1 .. iters-1, then the end
  EXPECT_EQ(full.read_ints("/population/step_newton").data, std::vector<std::int64_t>(iters, 0));
  EXPECT_EQ(groups.back(), "iteration_" + std::string(iters < 10 ? "000" : "00") + std::to_string(iters) + "_end");

  // The .part a run killed after its first outer iteration leaves.
  {
    auto p = results::File::create(part, full.read_root_info());
    const std::string g = "/population_progress/candidate_0/" + groups[0];
    results::PopulationCheckpointTable t;
    t.outer_iterations = 1;
    t.beta = full.read_doubles(g + "/beta").data;
    t.phi = full.read_doubles(g + "/phi").data;
    t.omega = full.read_doubles(g + "/omega").data;
    t.sigma = full.read_attr_double(g, "sigma");
    t.eta = full.read_doubles(g + "/eta").data;
    t.n_patients = 6;
    t.m2ll_trace = full.read_doubles(g + "/m2ll_trace").data;
    t.outer_wall_s = full.read_doubles(g + "/outer_wall_s").data;
    t.step_halvings = full.read_ints(g + "/step_halvings").data;
    t.step_extrapolation = full.read_doubles(g + "/step_extrapolation").data;
    t.last_step = full.read_doubles(g + "/last_step").data;
    results::write_population_checkpoint(p, full.read_attr_string("/population_progress", "settings_hash"), 0, t);
  }
  const std::string expect_m2ll = significant(full.read_attr_double("/population", "m2ll"), 8);
  const std::vector<double> theta = full.read_doubles("/population/theta").data;
  std::filesystem::rename(out, dir / "full.h5");
  const auto r2 = test_util::run_cvsid(args + " --resume", dir);
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_NE(r2.err.find("--resume: K2,Emin_lv continues from outer iteration 1"), std::string::npos) << r2.err;
  EXPECT_NE(r2.err.find("iteration 2:"), std::string::npos) << r2.err;
  EXPECT_EQ(r2.err.find("iteration 1:"), std::string::npos) << r2.err;
  {
    const auto f = results::File::open(out, results::Mode::ReadOnly);
    EXPECT_EQ(f.read_attr_int("/population", "outer_iterations"), iters);
    const std::vector<double> th = f.read_doubles("/population/theta").data;
    const std::vector<double> se = f.read_doubles("/population/theta_se").data;
    ASSERT_EQ(th.size(), theta.size());
    for (size_t k = 0; k < th.size(); ++k) EXPECT_NEAR(th[k], theta[k], 1e-6 * se[k]) << k;
    EXPECT_EQ(significant(f.read_attr_double("/population", "m2ll"), 8), expect_m2ll);
  }
  EXPECT_FALSE(std::filesystem::exists(part));

  const auto r3 = test_util::run_cvsid(args + " --resume", dir);
  EXPECT_EQ(r3.status, 0) << r3.err;
  EXPECT_NE(r3.err.find("is complete, nothing to do"), std::string::npos) << r3.err;

  std::filesystem::rename(out, part);  // as if killed between writing and renaming
  const auto r4 = test_util::run_cvsid(args + " --resume", dir);
  EXPECT_EQ(r4.status, 0) << r4.err;
  EXPECT_NE(r4.err.find("was finished"), std::string::npos) << r4.err;
  EXPECT_TRUE(std::filesystem::exists(out));

  std::filesystem::rename(out, part);
  const auto r5 = test_util::run_cvsid(args + " --resume --rtol 1e-6", dir);
  EXPECT_EQ(r5.status, 2) << r5.err;
  EXPECT_NE(r5.err.find("p.h5.part: --resume: settings differ: rtol"), std::string::npos) << r5.err;
  EXPECT_TRUE(std::filesystem::exists(part));  // left as it was
}
namespace {
// y_j = exp(psi) t_j + c (j = 1..3): the patients' Jacobian exp(psi) t_j grows with the random
// effect, so the Laplace objective's ln|A'A/sigma^2 + Omega^-1| moves with the population values
// and the alternation's fixed point lies several -2LL units above the Laplace minimum.
class ExpoModel final : public PatientModel {
 public:
  explicit ExpoModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    const double k = std::exp(p[0]);
    for (size_t j = 0; j < y_.size(); ++j) {
      const double t = 1.0 + j;
      r.push_back(k * t + p[1] - y_[j]);
      jac.push_back(k * t);
      jac.push_back(1.0);
    }
    return true;
  }

 private:
  std::vector<double> y_;
};
}  // namespace

// 100 patients of ExpoModel, ln k ~ N(0, 0.6^2), c = 1, noise sd 0.3, started above the truth:
// the alternation's steps toward its fixed point raise the Laplace -2LL by more than step (c)
// allows, and halving them does not help (measured: "not converged" after 5 iterations, the
// last step halved 5 times). The Newton steps on the Laplace -2LL (e) end converged, lower.
TEST(Population, NewtonStepConvergesWhereTheHalvingsCannot) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 100; ++i) {
    const double k = std::exp(0.6 * z(rng));
    std::vector<double> y;
    for (int j = 0; j < 3; ++j) y.push_back(k * (1.0 + j) + 1.0 + 0.3 * z(rng));
    pts.push_back({[y] { return std::make_unique<ExpoModel>(y); }, {1.0}});
  }
  PopulationOptions o = linear_options();
  o.beta0 = {0.8};
  o.phi0 = {1.0};
  o.omega0 = {0.5};
  o.sigma0 = 0.5;
  o.max_outer = 60;
  o.param_tolerance = 1e-2;
  o.ll_tolerance = 1e-2;
  o.max_newton = 0;
  const PopulationResult h = fit_population(pts, o);
  EXPECT_FALSE(h.converged) << h.message;
  EXPECT_EQ(h.message.rfind("not converged: the next population step raised the Laplace -2LL", 0), 0u) << h.message;
  o.max_newton = 8;
  const PopulationResult r = fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_LT(r.m2ll, h.m2ll - 1) << "the Newton steps did not find a lower Laplace -2LL";
  ASSERT_EQ(r.step_newton.size(), r.m2ll_trace.size());
  EXPECT_EQ(r.step_newton.back(), 1);
  for (size_t k = 1; k < r.m2ll_trace.size(); ++k)
    if (r.step_newton[k] == 1) {
      EXPECT_LT(r.m2ll_trace[k], r.m2ll_trace[k - 1]) << k;  // the line search accepts only descent
      EXPECT_LE(r.step_halvings[k], 4) << k;
    }
  EXPECT_NEAR(r.beta[0], 0.0, 1.96 * r.beta_se[0]);
  EXPECT_NEAR(r.omega[0], 0.6, 1.96 * r.omega_se[0]);
  EXPECT_NEAR(r.m2ll, r.m2ll_linearised, 1e-3);  // the FOCE-I identity at the final modes
}
