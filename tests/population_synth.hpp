// Synthetic model D populations with known truth for the population tests: the CI-sized version
// of data/sets/population/generate.py. Ages spread evenly over 25-75, alternately men and women;
// a UCI-like exercise test shortened to 60 s (rest to 20 s, cuff reading at 15 s; HR and
// workload ramp linearly to the peak at 60 s, cuff reading at 60 s; HR from a resting 60-80 bpm
// to 85 % of 220 - age); readings are the engine's (fitting/problem.hpp, SBP/DBP at the aorta)
// plus N(0, noise^2) mmHg, every parameter at its docs/model.md value except
//   ln K2  = theta0 + theta_age (age - 40) + theta_sex [female] + eta_1
//   ln k_w = ln k_w0 + eta_2                       (only when omega_kw > 0)
//   (eta_1, eta_2) ~ N(0, Omega), sds omega_k2 and omega_kw, correlation `correlation`.
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/models/closed_loop.hpp"
#include "fitting/fit.hpp"
#include "fitting/problem.hpp"

namespace test_synth {

struct Truth {
  double theta0 = std::log(0.48), theta_age = -0.02, theta_sex = 0;
  double omega_k2 = 0.3;
  double k_w0 = 3.25, omega_kw = 0, correlation = 0;  // omega_kw 0: k_w at k_w0 for everyone
  double noise = 5;                                   // mmHg
};

struct Patient {
  double age = 0, female = 0, hr_rest = 0, hr_peak = 0;
  double ln_k2 = 0, ln_kw = 0;
  cvsid::InputSignals in;
  cvsid::fitting::Readings r;  // at 15 and 60 s
};

inline const std::vector<double>& protocol_times() {
  static const std::vector<double> t = {0, 20, 60};
  return t;
}

inline cvsid::CvodesOptions kernel_tol() {
  cvsid::CvodesOptions o;
  o.rtol = o.atol = 1e-5;  // the lanes kernel's default in `cvsid fit`
  return o;
}

// The model D problem of a patient's readings (lanes kernel), as `cvsid fit` builds it.
inline std::unique_ptr<cvsid::fitting::Problem> problem(const Patient& s) {
  return cvsid::fitting::make_closed_loop_problem(s.in, 0.0, s.r, "ao", kernel_tol(), cvsid::fitting::FitIntegrator::lanes);
}

inline std::vector<Patient> population(int n, const Truth& truth, unsigned seed) {
  using namespace cvsid;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<double> p;
  for (const auto& q : models::ClosedLoop::params()) p.push_back(q.value);
  std::vector<Patient> out;
  for (int i = 0; i < n; ++i) {
    Patient s;
    s.age = 25 + 50 * (i + U(rng)) / n;
    s.female = i % 2;
    const double z1 = z(rng), z2 = truth.omega_kw > 0 ? z(rng) : 0.0;
    // (eta_1, eta_2) = L (z1, z2), L the Cholesky factor of Omega
    s.ln_k2 = truth.theta0 + truth.theta_age * (s.age - 40) + truth.theta_sex * s.female + truth.omega_k2 * z1;
    s.ln_kw = std::log(truth.k_w0) +
              truth.omega_kw * (truth.correlation * z1 + std::sqrt(1 - truth.correlation * truth.correlation) * z2);
    s.hr_rest = 60 + 20 * U(rng), s.hr_peak = 0.85 * (220 - s.age);
    const auto& t = protocol_times();
    s.in.channels = {PiecewiseLinear{t, {s.hr_rest, s.hr_rest, s.hr_peak}}, PiecewiseLinear{t, {0, 0, 1}}};
    s.r = fitting::Readings{{15.0, 60.0}, {100, 100}, {70, 70}};
    std::vector<double> q = p;
    q[models::ClosedLoop::K2] = std::exp(s.ln_k2);
    q[models::ClosedLoop::k_w] = std::exp(s.ln_kw);
    fitting::Prediction pred;
    const auto o = problem(s)->simulate(q, {}, pred);
    EXPECT_TRUE(o.ok()) << o.message;
    for (int k = 0; k < 2; ++k) s.r.sbp[k] = pred.sbp[k] + truth.noise * z(rng), s.r.dbp[k] = pred.dbp[k] + truth.noise * z(rng);
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace test_synth
