// Tests of the vectorized multi-instance integrator (core/batch: RODAS4 on SIMD lanes).
// Sources of the expected numbers:
//   - closed forms: x' = A x with A = [[-a, -w], [w, -a]] (x = e^{-at} R(wt) x0); the
//     Prothero-Robinson problem y' = lambda (y - sin t) + cos t (y = sin t); a nonlinear
//     rotation with y = (1/(1+t), cos(w ln(1+t)), -sin(w ln(1+t))); a piecewise-constant RHS with
//     a per-lane breakpoint;
//     x' = u(t) for piecewise-linear inputs (the trapezoid rule is exact);
//   - RODAS4's order 4 (Hairer & Wanner 1996, sec. IV.7): error ratio 2^4 when the step halves;
//   - model A (docs/model.md): beat-40 SBP/DBP from CVODES at rtol 1e-10 as the reference (tolerance
//     0.05 mmHg from the issue); docs/model.md's beat-40 reference values (ao 119.6/80.5 timed);
//   - bit-identity: memcmp of results across batch layouts and thread counts (core/batch/README.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/batch/run_batch.hpp"
#include "core/batch/solo.hpp"
#include "core/models/baroreflex.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/open_loop.hpp"
#include "core/simulate.hpp"
#include "core/readings.hpp"
#include "results/h5file.hpp"

using namespace cvsid;
using cvsid::batch::BatchJob;
using cvsid::batch::BatchOptions;
using cvsid::batch::RosenbrockBatch;
using cvsid::models::OpenLoop;
using cvsid::models::ValveMode;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// ---- small test models (same concept as core/models/open_loop.hpp) --------------------------

// x' = A x, A = [[-a, -w], [w, -a]]; p = {a, w}.
struct Linear2 {
  static constexpr std::string_view name = "linear2";
  static constexpr int NX = 2, NP = 2, NU = 0;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(1.0); x[1] = T(0.0); }
  double next_breakpoint(double, const double*) const { return kInf; }
  template <class T, class V> void rhs(const V&, const V&, const T* x, const T* p, const V*, T* dx) const {
    dx[0] = -p[0] * x[0] - p[1] * x[1];
    dx[1] = p[1] * x[0] - p[0] * x[1];
  }
  static void exact(double t, const double* p, double* x) {
    const double e = std::exp(-p[0] * t);
    x[0] = e * std::cos(p[1] * t);
    x[1] = e * std::sin(p[1] * t);
  }
};

// Prothero-Robinson: y' = lambda (y - sin t) + cos t, y(0) = 0 -> y = sin t (stiff, time-dependent).
struct Prothero {
  static constexpr std::string_view name = "prothero";
  static constexpr int NX = 1, NP = 1, NU = 0;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(0.0); }
  double next_breakpoint(double, const double*) const { return kInf; }
  template <class T, class V> void rhs(const V& t, const V&, const T* x, const T* p, const V*, T* dx) const {
    using std::cos;
    using std::sin;
    dx[0] = p[0] * (x[0] - sin(t)) + cos(t);
  }
};

// Nonlinear, smooth: y0' = -y0^2, y1' = w y0 y2, y2' = -w y0 y1 from (1, 1, 0); exact
// y = (1/(1+t), cos(w ln(1+t)), -sin(w ln(1+t))).
struct Rotation {
  static constexpr std::string_view name = "rotation";
  static constexpr int NX = 3, NP = 1, NU = 0;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(1.0); x[1] = T(1.0); x[2] = T(0.0); }
  double next_breakpoint(double, const double*) const { return kInf; }
  template <class T, class V> void rhs(const V&, const V&, const T* x, const T* p, const V*, T* dx) const {
    dx[0] = -(x[0] * x[0]);
    dx[1] = p[0] * x[0] * x[2];
    dx[2] = -(p[0] * x[0] * x[1]);
  }
};

// x' = +1 before the lane's breakpoint p[0], -1 after (evaluated at t_seg): x(t) = t, then 2 p0 - t.
struct Kink {
  static constexpr std::string_view name = "kink";
  static constexpr int NX = 1, NP = 1, NU = 0;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(0.0); }
  double next_breakpoint(double t, const double* p) const { return t < p[0] ? p[0] : kInf; }
  template <class T, class V> void rhs(const V&, const V& t_seg, const T*, const T* p, const V*, T* dx) const {
    dx[0] = select(t_seg < value_of(p[0]), T(1.0), T(-1.0));
  }
};

// A state-dependent kink located by a root function: x' = 1 while x < p[0], 3 after; g = x - p[0].
// x(t) = t up to t* = p[0], then p[0] + 3 (t - p[0]).
struct StateKink {
  static constexpr std::string_view name = "state-kink";
  static constexpr int NX = 1, NP = 1, NU = 0, NG = 1;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(0.0); }
  double next_breakpoint(double, const double*) const { return kInf; }
  template <class T, class V> void rhs(const V&, const V&, const T* x, const T* p, const V*, T* dx) const {
    dx[0] = select(x[0] < p[0], T(1.0), T(3.0));
  }
  void roots(double, const double* x, const double* p, const double*, double* g) const { g[0] = x[0] - p[0]; }
};

// x' = u(t) with the instance's own piecewise-linear input.
struct Integrate {
  static constexpr std::string_view name = "integrate";
  static constexpr int NX = 1, NP = 1, NU = 1;
  static double state_scale(int) { return 1.0; }
  template <class T> static void initial_state(const T*, T* x) { x[0] = T(0.0); }
  double next_breakpoint(double, const double*) const { return kInf; }
  template <class T, class V> void rhs(const V&, const V&, const T*, const T*, const V* u, T* dx) const {
    dx[0] = T(0.0) + u[0];
  }
};

// Records the end of every accepted step and, optionally, the dense-output error vs a closed form.
template <class M>
struct StepLog final : Observer {
  std::vector<double> ends;
  const double* p = nullptr;
  double max_dense_err = 0;
  bool on_step(double t_lo, double t_hi, double, const DenseView& v) override {
    ends.push_back(t_hi);
    if constexpr (requires(double* x) { M::exact(0.0, x, x); })
      for (double s : {0.25, 0.5, 0.75}) {
        const double t = t_lo + s * (t_hi - t_lo);
        double x[M::NX], xe[M::NX];
        v.state(t, x);
        M::exact(t, p, xe);
        for (int i = 0; i < M::NX; ++i) max_dense_err = std::max(max_dense_err, std::abs(x[i] - xe[i]));
      }
    return true;
  }
};

template <class M>
std::vector<SimOutcome> run_in_order(const M& m, const std::vector<BatchJob>& jobs, const BatchOptions& o) {
  std::vector<SimOutcome> out(jobs.size());
  auto integ = std::make_unique<RosenbrockBatch<M>>(m, o);  // tens of KB: not on the stack
  integ->run(jobs, out);
  return out;
}

// One job per parameter set over [0, t_end] (no inputs), each with a StepLog; in order, default options.
template <class M>
std::pair<std::vector<SimOutcome>, std::vector<StepLog<M>>> run_logged(const M& m, const std::vector<std::vector<double>>& ps,
                                                                       double t_end) {
  std::vector<StepLog<M>> logs(ps.size());
  std::vector<std::vector<Observer*>> obs(ps.size());
  std::vector<BatchJob> jobs;
  for (size_t i = 0; i < ps.size(); ++i) {
    obs[i] = {&logs[i]};
    jobs.push_back(BatchJob{ps[i], nullptr, 0.0, t_end, {}, obs[i]});
  }
  auto out = run_in_order(m, jobs, BatchOptions{});
  return {std::move(out), std::move(logs)};
}

// ---- model A helpers ------------------------------------------------------------------------

// Every elastance, resistance and inertance of docs/model.md's model A table (K_*, segment R_*, I_*)
// drawn uniformly within +-30 % of its default; valve and source parameters stay at defaults.
std::vector<std::vector<double>> random_params(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> f(0.7, 1.3);
  const auto table = OpenLoop::params();
  std::vector<std::vector<double>> ps;
  for (int k = 0; k < n; ++k) {
    auto p = default_params(table);
    for (int i = 0; i < OpenLoop::R_open; ++i) p[i] *= f(rng);  // K_Sao .. K_Pla: the table rows
    ps.push_back(p);
  }
  return ps;
}

// One model-A instance with beat-wise readings at the given times (sites ao, sa).
struct Instance {
  std::vector<double> p;
  std::unique_ptr<BeatReadings<OpenLoop>> br;
  std::vector<Observer*> obs;
};

std::vector<Instance> make_instances(const OpenLoop& m, const std::vector<std::vector<double>>& ps,
                                     const std::vector<double>& times) {
  std::vector<Instance> v(ps.size());
  for (size_t i = 0; i < ps.size(); ++i) {
    v[i].p = ps[i];
    v[i].br = std::make_unique<BeatReadings<OpenLoop>>(m, v[i].p, nullptr, times,
                                                       std::vector<std::string>{"ao", "sa"}, 0.0);
    v[i].obs = {v[i].br.get()};
  }
  return v;
}

std::vector<BatchJob> jobs_of(const std::vector<Instance>& v, double t_end) {
  std::vector<BatchJob> jobs(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    jobs[i].params = v[i].p;
    jobs[i].t_end = t_end;
    jobs[i].observers = v[i].obs;
  }
  return jobs;
}

// Everything an instance produced, as one flat vector of doubles (for memcmp).
std::vector<double> fingerprint(const SimOutcome& o, const BeatReadings<OpenLoop>& br) {
  std::vector<double> f = o.x_end;
  f.push_back(o.t_reached);
  f.push_back(double(o.steps));
  f.push_back(double(static_cast<int>(o.status)));
  for (const auto& s : br.series()) {
    f.insert(f.end(), s.sbp.begin(), s.sbp.end());
    f.insert(f.end(), s.dbp.begin(), s.dbp.end());
    f.insert(f.end(), s.map.begin(), s.map.end());
  }
  return f;
}

bool bitwise_equal(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

}  // namespace

// ---- (d) closed forms and order ---------------------------------------------------------------

TEST(BatchAnalytic, DampedRotationMatchesClosedFormAndDenseOutput) {
  // Eight instances with different (a, w) in one pack; rtol 1e-9 -> relative error < 1e-6.
  Linear2 m;
  std::vector<std::vector<double>> ps;
  for (int k = 0; k < 11; ++k) ps.push_back({0.2 + 0.1 * k, 5.0 + 2.0 * k});
  std::vector<StepLog<Linear2>> logs(ps.size());
  std::vector<std::vector<Observer*>> obs(ps.size());
  std::vector<BatchJob> jobs(ps.size());
  for (size_t i = 0; i < ps.size(); ++i) {
    logs[i].p = ps[i].data();
    obs[i] = {&logs[i]};
    jobs[i] = BatchJob{ps[i], nullptr, 0.0, 2.0, {}, obs[i]};
  }
  BatchOptions o;
  o.rtol = 1e-9;
  o.atol = 1e-12;
  auto out = run_in_order(m, jobs, o);
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    EXPECT_EQ(out[i].t_reached, 2.0);
    double xe[2];
    Linear2::exact(2.0, ps[i].data(), xe);
    const double norm = std::hypot(xe[0], xe[1]);
    EXPECT_LT(std::hypot(out[i].x_end[0] - xe[0], out[i].x_end[1] - xe[1]) / norm, 1e-6) << "instance " << i;
    // Dense output (order 3) inside the steps: within 1e-6 of |x(0)| = 1.
    EXPECT_LT(logs[i].max_dense_err, 1e-6) << "instance " << i;
  }
}

TEST(BatchAnalytic, StiffProtheroRobinson) {
  // lambda from -1e1 to -1e7 (stiff): L-stability and the f_t term keep y on sin t.
  Prothero m;
  std::vector<std::vector<double>> ps;
  for (double lam : {-1e1, -1e3, -1e5, -1e7}) ps.push_back({lam});
  std::vector<BatchJob> jobs;
  for (auto& p : ps) jobs.push_back(BatchJob{p, nullptr, 0.0, 3.0, {}, {}});
  BatchOptions o;
  o.rtol = 1e-8;
  o.atol = 1e-10;
  auto out = run_in_order(m, jobs, o);
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    EXPECT_LT(std::abs(out[i].x_end[0] - std::sin(3.0)) / std::sin(3.0), 1e-6) << "lambda " << ps[i][0];
  }
}

TEST(BatchAnalytic, ObservedOrderIsFour) {
  // Fixed steps h = 0.1 ... 0.00625 on [0, 2] (error control switched off by a huge atol,
  // h_init = h_max = h): log2 of the error ratio per halving tends to 4 (RODAS4's order).
  Rotation m;
  std::vector<double> p{10.0};
  const double s = 10.0 * std::log(3.0);
  std::vector<double> err;
  for (double h : {0.1, 0.05, 0.025, 0.0125, 0.00625}) {
    BatchOptions o;
    o.rtol = 0.1;  // with atol = 1e30 the error control accepts every fixed step
    o.atol = 1e30;
    o.h_init = o.h_max = h;
    o.h_min = 1e-6;
    std::vector<BatchJob> jobs{BatchJob{p, nullptr, 0.0, 2.0, {}, {}}};
    auto out = run_in_order(m, jobs, o);
    ASSERT_TRUE(out[0].ok()) << out[0].message;
    EXPECT_EQ(out[0].steps, std::lround(2.0 / h));
    const auto& x = out[0].x_end;
    err.push_back(std::sqrt(std::pow(x[0] - 1.0 / 3.0, 2) + std::pow(x[1] - std::cos(s), 2) + std::pow(x[2] + std::sin(s), 2)));
  }
  for (size_t k = 1; k < err.size(); ++k) {
    const double order = std::log2(err[k - 1] / err[k]);
    std::printf("[ info ] h=%.5f error %.3e observed order %.3f\n", 0.1 / std::pow(2, k), err[k], order);
    EXPECT_GT(order, 3.6);
    EXPECT_LT(order, 4.4);
    if (k + 1 == err.size()) {
      EXPECT_NEAR(order, 4.0, 0.15);
    }
  }
}

TEST(BatchAnalytic, PerLaneBreakpointsAreHitExactly) {
  // 13 lanes, each with its own breakpoint tb: x(2) = 2 tb - 2 (exact: the RHS is constant on
  // each piece), and one accepted step ends exactly at tb.
  std::vector<std::vector<double>> ps;
  for (int k = 0; k < 13; ++k) ps.push_back({0.1 + 0.137 * k});
  const auto [out, logs] = run_logged(Kink{}, ps, 2.0);
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    EXPECT_NEAR(out[i].x_end[0], 2 * ps[i][0] - 2.0, 1e-12);
    EXPECT_NE(std::find(logs[i].ends.begin(), logs[i].ends.end(), ps[i][0]), logs[i].ends.end());
  }
}

TEST(BatchAnalytic, PerLaneValveEventsAreLocatedAndRestartedFrom) {
  // 11 lanes, each with its own state-dependent kink at t* = x* = p0: every lane reports one
  // event (SimOutcome::restarts), an accepted step ends at t* (within 1e-8 s; ~1e-9 is found, the
  // zero being re-located on redone steps) and x(2) = p0 + 3 (2 - p0) to 1e-8: the redone step
  // ends on the kink, so the RHS is constant on every step and RODAS4 is exact up to the root.
  std::vector<std::vector<double>> ps;
  for (int k = 0; k < 11; ++k) ps.push_back({0.15 + 0.131 * k});
  const auto [out, logs] = run_logged(StateKink{}, ps, 2.0);
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    EXPECT_EQ(out[i].restarts, 1) << "lane " << i;
    EXPECT_NEAR(out[i].x_end[0], ps[i][0] + 3 * (2.0 - ps[i][0]), 1e-8) << "lane " << i;
    double nearest = kInf;
    for (double t : logs[i].ends) nearest = std::min(nearest, std::abs(t - ps[i][0]));
    EXPECT_LT(nearest, 1e-8) << "lane " << i;
  }
}

TEST(BatchAnalytic, PerLaneInputs) {
  // Each instance integrates its own piecewise-linear u(t): x(3) = trapezoid integral of u.
  Integrate m;
  std::vector<InputSignals> in(10);
  std::vector<double> exact(in.size());
  std::vector<double> p{0.0};
  std::vector<BatchJob> jobs;
  for (size_t k = 0; k < in.size(); ++k) {
    PiecewiseLinear pl;
    pl.t = {0.0, 0.5 + 0.1 * k, 2.0, 3.0};
    pl.y = {1.0, -2.0 + k, 3.0, 0.5 * k};
    double s = 0;
    for (size_t i = 1; i < pl.t.size(); ++i) s += 0.5 * (pl.y[i] + pl.y[i - 1]) * (pl.t[i] - pl.t[i - 1]);
    exact[k] = s;
    in[k].channels = {pl};
  }
  for (auto& i : in) jobs.push_back(BatchJob{p, &i, 0.0, 3.0, {}, {}});
  BatchOptions o;
  o.rtol = 1e-10;
  o.atol = 1e-10;
  auto out = run_in_order(m, jobs, o);
  for (size_t k = 0; k < in.size(); ++k) {
    ASSERT_TRUE(out[k].ok()) << out[k].message;
    EXPECT_NEAR(out[k].x_end[0], exact[k], 1e-7 * (1 + std::abs(exact[k]))) << "instance " << k;
  }
}

TEST(BatchOptionsTest, ValidateNamesFieldValueAndRule) {
  BatchOptions o;
  o.rtol = 2;
  try {
    o.validate();
    FAIL() << "rtol=2 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("rtol=2"), std::string::npos) << e.what();
  }
  o = BatchOptions{};
  o.h_init = 1e-15;
  EXPECT_THROW(o.validate(), InputError);
  o = BatchOptions{};
  o.max_steps = 0;
  EXPECT_THROW(o.validate(), InputError);
}

// ---- (a) accuracy on model A against CVODES at tight tolerances ------------------------------

class BatchVsCvodes : public ::testing::TestWithParam<ValveMode> {};

TEST_P(BatchVsCvodes, BeatFortySbpDbpWithin005mmHg) {
  OpenLoop m;
  m.valves = GetParam();
  const double T = 0.75, t_end = 40 * T;
  const auto ps = random_params(64, 20241214u);
  auto bi = make_instances(m, ps, {t_end});
  auto ci = make_instances(m, ps, {t_end});
  const auto bjobs = jobs_of(bi, t_end), cjobs = jobs_of(ci, t_end);
  auto bout = batch::run_batch(m, std::span<const BatchJob>(bjobs), BatchOptions{}, 2);
  CvodesOptions tight;
  tight.rtol = 1e-10;
  tight.atol = 1e-10;
  auto cout_ = batch::run_cvodes(m, std::span<const BatchJob>(cjobs), tight, 2);
  double worst = 0;
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(bout[i].ok()) << bout[i].message;
    ASSERT_TRUE(cout_[i].ok()) << cout_[i].message;
    for (int s = 0; s < 2; ++s) {
      const auto& b = bi[i].br->series()[s];
      const auto& c = ci[i].br->series()[s];
      EXPECT_NEAR(b.sbp[0], c.sbp[0], 0.05) << "instance " << i << " site " << b.site;
      EXPECT_NEAR(b.dbp[0], c.dbp[0], 0.05) << "instance " << i << " site " << b.site;
      worst = std::max({worst, std::abs(b.sbp[0] - c.sbp[0]), std::abs(b.dbp[0] - c.dbp[0])});
    }
  }
  std::printf("[ info ] %s valves: max |batch - CVODES(1e-10)| over 64 instances, SBP/DBP ao+sa: %.2e mmHg\n",
              GetParam() == ValveMode::Timed ? "timed" : "pressure", worst);
}

INSTANTIATE_TEST_SUITE_P(BothValveModes, BatchVsCvodes, ::testing::Values(ValveMode::Timed, ValveMode::Pressure),
                         [](const auto& info) { return info.param == ValveMode::Timed ? "timed" : "pressure"; });

TEST(BatchModelA, DefaultParametersReproduceModelReferenceBeat40) {
  // docs/model.md reference (independent solver, beat 40, timed valves): ao 119.6/80.5, sa 103.0/81.1,
  // printed to 0.1 mmHg; its beat-200 value 119.55 (and CVODES at rtol 1e-10: 119.545) show the
  // 119.6 is 119.545 rounded twice, so the tolerance is one unit of the printed digit.
  OpenLoop m;
  auto inst = make_instances(m, {default_params(OpenLoop::params())}, {30.0});
  auto jobs = jobs_of(inst, 30.0);
  auto out = run_in_order(m, jobs, BatchOptions{});
  ASSERT_TRUE(out[0].ok()) << out[0].message;
  const auto& ao = inst[0].br->series()[0];
  const auto& sa = inst[0].br->series()[1];
  EXPECT_NEAR(ao.sbp[0], 119.6, 0.1);
  EXPECT_NEAR(ao.dbp[0], 80.5, 0.1);
  EXPECT_NEAR(sa.sbp[0], 103.0, 0.1);
  EXPECT_NEAR(sa.dbp[0], 81.1, 0.1);
}

// ---- the other models of docs/model.md run unchanged (model concept only) ---------------------------

TEST(BatchOtherModels, ClosedLoopPerLaneHeartRateMatchesCvodes) {
  // Model D, 20 s, each instance with its own HR/workload inputs (per-lane inputs): beat-wise
  // SBP/DBP at ao and sa every 5 s agree with CVODES at rtol 1e-10 within 0.05 mmHg.
  models::ClosedLoop m;
  const auto p = default_params(models::ClosedLoop::params());
  const std::vector<double> times{5, 10, 15, 20};
  std::vector<InputSignals> in(5);
  for (size_t k = 0; k < in.size(); ++k)
    in[k].channels = {PiecewiseLinear{{0, 8, 20}, {70.0 + 5 * k, 70.0 + 10 * k, 90.0}},
                      PiecewiseLinear{{0, 20}, {0.0, 0.1 * k}}};
  auto make = [&](std::vector<std::unique_ptr<BeatReadings<models::ClosedLoop>>>& br,
                  std::vector<std::vector<Observer*>>& obs) {
    std::vector<BatchJob> jobs;
    for (size_t k = 0; k < in.size(); ++k) {
      br.push_back(std::make_unique<BeatReadings<models::ClosedLoop>>(m, p, &in[k], times,
                                                                      std::vector<std::string>{"ao", "sa"}, 0.0));
      obs.push_back({br.back().get()});
    }
    for (size_t k = 0; k < in.size(); ++k) jobs.push_back(BatchJob{p, &in[k], 0.0, 20.0, {}, obs[k]});
    return jobs;
  };
  std::vector<std::unique_ptr<BeatReadings<models::ClosedLoop>>> bb, cb;
  std::vector<std::vector<Observer*>> bo, co;
  const auto bj = make(bb, bo);
  const auto cj = make(cb, co);
  auto bout = run_in_order(m, bj, BatchOptions{});
  CvodesOptions tight;
  tight.rtol = 1e-10;
  tight.atol = 1e-10;
  auto cout_ = batch::run_cvodes(m, std::span<const BatchJob>(cj), tight, 2);
  for (size_t k = 0; k < in.size(); ++k) {
    ASSERT_TRUE(bout[k].ok()) << bout[k].message;
    ASSERT_TRUE(cout_[k].ok()) << cout_[k].message;
    for (int s = 0; s < 2; ++s)
      for (size_t r = 0; r < times.size(); ++r) {
        EXPECT_NEAR(bb[k]->series()[s].sbp[r], cb[k]->series()[s].sbp[r], 0.05) << k << " " << s << " " << r;
        EXPECT_NEAR(bb[k]->series()[s].dbp[r], cb[k]->series()[s].dbp[r], 0.05) << k << " " << s << " " << r;
      }
  }
}

TEST(BatchOtherModels, ControllerSettlesAtEq41SteadyStateGain) {
  // Model C from the steady state of P_ref = 90 mmHg, then P_ref = 100 mmHg: after 10 s
  // P_sa = K_r q = G(0) * 100 mmHg with G(0) = alpha / (alpha + 1 + K_p/K_r) (docs/model.md, Eq 4.1).
  models::Controller m;
  m.p_ref0 = 90.0;
  std::vector<std::vector<double>> ps;
  for (double alpha : {2.0, 8.5, 20.0}) {
    auto p = default_params(models::Controller::params());
    p[models::Controller::alpha] = alpha;
    ps.push_back(p);
  }
  InputSignals ref;
  ref.channels = {PiecewiseLinear{{0, 0.5}, {90.0, 100.0}}};
  std::vector<BatchJob> jobs;
  for (auto& p : ps) jobs.push_back(BatchJob{p, &ref, 0.0, 10.0, {}, {}});
  auto out = run_in_order(m, jobs, BatchOptions{});
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    const double p_sa = ps[i][models::Controller::K_r] * out[i].x_end[models::Controller::q] / units::mmHg;
    const double G0 = models::Controller::dc_gain(ps[i].data());
    EXPECT_NEAR(p_sa, G0 * 100.0, 1e-4 * G0 * 100.0) << "alpha " << ps[i][0];
  }
}

TEST(BatchOtherModels, BaroreflexMatchesCvodes) {
  // Model B on a MAP ramp 90 -> 130 -> 100 mmHg (knots are breakpoints): states agree with CVODES.
  const PiecewiseLinear map{{0, 60, 120, 180}, {90, 130, 110, 100}};
  models::Baroreflex m(map);
  InputSignals in;
  in.channels = {map};
  std::vector<std::vector<double>> ps;
  for (double K2 : {0.3, 0.48, 0.7}) {
    auto p = default_params(models::Baroreflex::params());
    p[models::Baroreflex::K2] = K2;
    ps.push_back(p);
  }
  std::vector<BatchJob> jobs;
  for (auto& p : ps) jobs.push_back(BatchJob{p, &in, 0.0, 200.0, {}, {}});
  BatchOptions bo;
  bo.rtol = 1e-8;
  bo.atol = 1e-10;
  auto bout = run_in_order(m, jobs, bo);
  CvodesOptions tight;
  tight.rtol = 1e-11;
  tight.atol = 1e-12;
  auto cout_ = batch::run_cvodes(m, std::span<const BatchJob>(jobs), tight, 1);
  for (size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(bout[i].ok()) << bout[i].message;
    ASSERT_TRUE(cout_[i].ok()) << cout_[i].message;
    for (int k = 0; k < models::Baroreflex::NX; ++k)
      EXPECT_NEAR(bout[i].x_end[k], cout_[i].x_end[k], 1e-6 * (1 + std::abs(cout_[i].x_end[k])));
  }
}

TEST(BatchSolo, SimulateDriverRunsOnTheBatchIntegrator) {
  // core/simulate.hpp with batch::Solo (the CLI's `--integrator batch` for one instance): the
  // periodic-steady-state search and the recorded window work; readings agree with CVODES.
  OpenLoop m;
  const auto p = default_params(OpenLoop::params());
  SimulationSpec spec;
  spec.t_end = 300 * 0.75;
  spec.steady_tol = 1e-3;
  spec.record_span = 0.75;
  const auto b = simulate<OpenLoop, batch::Solo<OpenLoop>>(m, p, nullptr, BatchOptions{}, spec);
  const auto c = simulate(m, p, nullptr, CvodesOptions{}, spec);
  ASSERT_TRUE(b.outcome.ok()) << b.outcome.message;
  ASSERT_TRUE(b.steady);
  ASSERT_FALSE(b.readings.empty());
  EXPECT_NEAR(b.readings[0].sbp.back(), c.readings[0].sbp.back(), 0.05);
  EXPECT_NEAR(b.readings[0].dbp.back(), c.readings[0].dbp.back(), 0.05);
  // docs/model.md periodic steady state (beat 200, rtol 1e-9), timed valves: ao 119.55/80.51.
  EXPECT_NEAR(b.readings[0].sbp.back(), 119.55, 0.02);
  EXPECT_NEAR(b.readings[0].dbp.back(), 80.51, 0.02);
}

// ---- (b) bit-identity across batch layouts and thread counts ----------------------------------

TEST(BatchBitIdentity, SameResultsForAnyCompositionOrderPaddingAndThreads) {
  OpenLoop m;
  const double T = 0.75;
  const int n = 21;
  const auto ps = random_params(n, 7u);
  // Different end times (3..8 beats) so that neighbours finish, and lanes refill, at different times.
  auto t_end_of = [&](int i) { return (3 + i % 6) * T; };
  std::vector<double> times;
  for (int k = 1; k <= 8; ++k) times.push_back(k * T);
  auto run_layout = [&](const std::vector<std::vector<int>>& groups, int threads) {
    std::vector<std::vector<double>> fp(n);
    for (const auto& g : groups) {
      std::vector<std::vector<double>> gp;
      for (int i : g) gp.push_back(ps[i]);
      auto inst = make_instances(m, gp, times);
      auto jobs = jobs_of(inst, 0);
      for (size_t k = 0; k < g.size(); ++k) jobs[k].t_end = t_end_of(g[k]);
      auto out = threads > 0 ? batch::run_batch(m, std::span<const BatchJob>(jobs), BatchOptions{}, threads)
                             : run_in_order(m, jobs, BatchOptions{});
      for (size_t k = 0; k < g.size(); ++k) fp[g[k]] = fingerprint(out[k], *inst[k].br);
    }
    return fp;
  };
  std::vector<int> all(n), rev(n);
  for (int i = 0; i < n; ++i) all[i] = i, rev[i] = n - 1 - i;
  const auto ref = run_layout({all}, 0);
  for (int i = 0; i < n; ++i) ASSERT_GT(ref[i].size(), 20u);
  std::vector<std::vector<int>> solo, threes, shuffled(1, all);
  for (int i = 0; i < n; ++i) solo.push_back({i});  // one instance and seven (or three) ghost lanes
  for (int i = 0; i < n; i += 3) {
    std::vector<int> g;
    for (int k = i; k < std::min(n, i + 3); ++k) g.push_back(k);
    threes.push_back(g);
  }
  std::mt19937 rng(3);
  std::shuffle(shuffled[0].begin(), shuffled[0].end(), rng);
  struct Layout {
    const char* name;
    std::vector<std::vector<int>> groups;
    int threads;
  };
  const std::vector<Layout> layouts = {{"reversed", {rev}, 0},      {"shuffled", shuffled, 0}, {"solo", solo, 0},
                                       {"groups of 3", threes, 0},  {"1 thread", {all}, 1},    {"2 threads", {all}, 2},
                                       {"3 threads", {rev}, 3}};
  for (const auto& l : layouts) {
    const auto fp = run_layout(l.groups, l.threads);
    for (int i = 0; i < n; ++i) EXPECT_TRUE(bitwise_equal(fp[i], ref[i])) << l.name << ": instance " << i;
  }
}

// ---- (c) failing lanes -----------------------------------------------------------------------

TEST(BatchFailures, NonFiniteLaneStopsOthersMatchSoloRuns) {
  // I_Sao = 1e-310 (a positive subnormal, legal by the parameter rule) makes dQ_ao/dt overflow to
  // inf: that lane must stop with NonFinite; the other 10 must equal their solo runs bitwise.
  OpenLoop m;
  const double t_end = 4 * 0.75;
  auto ps = random_params(11, 11u);
  const int bad = 3;
  ps[bad][OpenLoop::I_Sao] = 1e-310;
  std::vector<double> times{0.75, 1.5, 2.25, 3.0};
  auto inst = make_instances(m, ps, times);
  auto jobs = jobs_of(inst, t_end);
  auto out = run_in_order(m, jobs, BatchOptions{});
  EXPECT_EQ(out[bad].status, SimStatus::NonFinite);
  EXPECT_NE(out[bad].message.find("non-finite"), std::string::npos) << out[bad].message;
  for (int i = 0; i < 11; ++i) {
    if (i == bad) continue;
    ASSERT_TRUE(out[i].ok()) << out[i].message;
    auto solo = make_instances(m, {ps[i]}, times);
    auto sj = jobs_of(solo, t_end);
    auto so = run_in_order(m, sj, BatchOptions{});
    EXPECT_TRUE(bitwise_equal(fingerprint(out[i], *inst[i].br), fingerprint(so[0], *solo[0].br))) << "instance " << i;
  }
}

TEST(BatchFailures, StepBudgetAndStepCollapseAreReported) {
  OpenLoop m;
  auto ps = random_params(3, 5u);
  auto inst = make_instances(m, ps, {0.75});
  auto jobs = jobs_of(inst, 0.75);
  BatchOptions few;
  few.max_steps = 20;
  for (const auto& o : run_in_order(m, jobs, few)) {
    EXPECT_EQ(o.status, SimStatus::TooManySteps);
    EXPECT_NE(o.message.find("max_steps=20"), std::string::npos) << o.message;
    EXPECT_EQ(o.steps, 20);
  }
  // The aortic valve opening needs steps of ~2e-5 s: h_min = 1e-3 s cannot follow it.
  BatchOptions coarse;
  coarse.h_min = 1e-3;
  coarse.h_init = 1e-3;
  for (const auto& o : run_in_order(m, jobs, coarse)) {
    EXPECT_EQ(o.status, SimStatus::StepCollapse);
    EXPECT_NE(o.message.find("h_min"), std::string::npos) << o.message;
  }
}

// ---- (e) CLI --------------------------------------------------------------------------------

namespace {
struct CliResult {
  int code;
  std::string err;
};
CliResult run_cli(const std::string& args, const std::string& tag) {
  const std::string err_path = std::string(CVSID_BINARY_DIR) + "/test_batch_" + tag + ".stderr";
  const std::string cmd = std::string(CVSID_EXE) + " " + args + " 2> " + err_path + " > /dev/null";
  const int rc = std::system(cmd.c_str());
  std::ifstream f(err_path);
  std::stringstream ss;
  ss << f.rdbuf();
  return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, ss.str()};
}
std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = std::string(CVSID_BINARY_DIR) + "/" + name;
  std::ofstream(path) << text;
  return path;
}
}  // namespace

TEST(BatchCli, BadColumnsAndCellsNameFileLineAndColumn) {
  const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_bad.h5";
  struct Case {
    std::string csv, where, what;
  } cases[] = {
      {"instance_id,K_Sao,R_Sa0\na,4.4e8,60e5\n", ":1:3:", "R_Sa0"},          // unknown column name
      {"K_Sao,R_Sao\n4.4e8,60e5\n4.4e8,sixty\n", ":3:2:", "not a number"},   // non-numeric cell
      {"R_Sao,K_Sao\n60e5,-4.4e8\n", ":2:2:", "must be > 0"},                 // rule broken
      {"K_Sao,instance_id\n4.4e8,a\n", ":1:2:", "instance_id"},               // id not first
  };
  int k = 0;
  for (const auto& c : cases) {
    const std::string csv = write_file("test_batch_bad" + std::to_string(k) + ".csv", c.csv);
    const auto r = run_cli("simulate --model open-loop --beats 2 --batch " + csv + " --out " + out, "bad" + std::to_string(k));
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find(csv + c.where), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(c.what), std::string::npos) << r.err;
    ++k;
  }
}

TEST(BatchCli, WritesBatchGroupWithBothIntegrators) {
  // Three instances, 4 beats, readings every beat: both integrators write /batch with the
  // documented shapes and agree on SBP/DBP within 0.05 mmHg (CVODES at rtol 1e-9 as reference).
  const std::string csv = write_file("test_batch_ok.csv",
                                     "instance_id,K_Sao,R_Sar\n"
                                     "base,4.44e8,1267e5\n"
                                     "stiff_aorta,6e8,1267e5\n"
                                     "high_R,4.44e8,1500e5\n");
  std::vector<std::vector<double>> sbp;
  for (std::string integ : {"batch", "cvodes"}) {
    const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_" + integ + ".h5";
    const std::string tol = integ == "cvodes" ? " --rtol 1e-9 --atol 1e-9" : "";
    const auto r = run_cli("--threads 2 simulate --model open-loop --beats 4 --batch " + csv + " --integrator " + integ +
                               tol + " --out " + out,
                           integ);
    ASSERT_EQ(r.code, 0) << r.err;
    auto f = results::File::open(out, results::Mode::ReadOnly);
    EXPECT_EQ(f.read_strings("/batch/instance_id"), (std::vector<std::string>{"base", "stiff_aorta", "high_R"}));
    const auto names = f.read_strings("/batch/param_names");
    ASSERT_EQ(names.size(), static_cast<size_t>(OpenLoop::NP));
    EXPECT_EQ(names[0], "K_Sao");
    const auto params = f.read_doubles("/batch/params");
    EXPECT_EQ(params.dims, (std::vector<size_t>{3, static_cast<size_t>(OpenLoop::NP)}));
    EXPECT_EQ(params.data[1 * OpenLoop::NP + OpenLoop::K_Sao], 6e8);
    EXPECT_EQ(params.data[2 * OpenLoop::NP + OpenLoop::R_Sar], 1500e5);
    EXPECT_EQ(params.data[0 * OpenLoop::NP + OpenLoop::I_Sao], 1e5);  // default fills the absent columns
    const auto status = f.read_ints("/batch/status");
    EXPECT_EQ(status.data, (std::vector<std::int64_t>{0, 0, 0}));
    EXPECT_EQ(f.read_strings("/batch/message"), (std::vector<std::string>{"", "", ""}));
    const auto rt = f.read_doubles("/batch/reading_time_s");
    ASSERT_EQ(rt.data.size(), 4u);
    EXPECT_DOUBLE_EQ(rt.data[3], 3.0);
    for (const char* o : {"sbp_ao", "dbp_ao", "map_ao", "sbp_sa", "dbp_sa", "map_sa"}) {
      const auto a = f.read_doubles(std::string("/batch/observables/") + o);
      EXPECT_EQ(a.dims, (std::vector<size_t>{3, 4})) << o;
    }
    sbp.push_back(f.read_doubles("/batch/observables/sbp_ao").data);
    auto dbp = f.read_doubles("/batch/observables/dbp_sa").data;
    sbp.back().insert(sbp.back().end(), dbp.begin(), dbp.end());
  }
  ASSERT_EQ(sbp[0].size(), sbp[1].size());
  for (size_t i = 0; i < sbp[0].size(); ++i) EXPECT_NEAR(sbp[0][i], sbp[1][i], 0.05) << i;
  // A higher peripheral resistance slows the diastolic run-off (Windkessel): beat-4 diastolic
  // pressure at sa of high_R (instance 2) lies above that of base (instance 0).
  const size_t dbp_sa = 3 * 4;  // dbp_sa follows the 3 x 4 sbp_ao values
  EXPECT_GT(sbp[0][dbp_sa + 2 * 4 + 3], sbp[0][dbp_sa + 0 * 4 + 3] + 1.0);
}

TEST(BatchCli, UntilSteadyRunsEachInstanceToItsOwnSteadyBeat) {
  // --until-steady with --batch: every instance stops at its own periodic steady state. The
  // default instance's steady beat is docs/model.md's model A reference (timed valves, "beat 200":
  // ao 119.55/80.51 mmHg) within 0.05 mmHg, with both integrators; a higher R_Sar raises DBP;
  // an instance that cannot settle within --max-beats is reported per instance, the batch succeeds.
  const std::string csv = write_file("test_batch_steady.csv",
                                     "instance_id,R_Sar\n"
                                     "base,1267e5\n"
                                     "high_R,1500e5\n");
  for (std::string integ : {"batch", "cvodes"}) {
    const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_steady_" + integ + ".h5";
    const auto r = run_cli("--threads 2 simulate --model open-loop --until-steady --max-beats 400 --batch " + csv +
                               " --integrator " + integ + " --out " + out,
                           "steady_" + integ);
    ASSERT_EQ(r.code, 0) << r.err;
    auto f = results::File::open(out, results::Mode::ReadOnly);
    EXPECT_EQ(f.read_ints("/batch/steady").data, (std::vector<std::int64_t>{1, 1}));
    const auto beats = f.read_ints("/batch/beats").data;
    ASSERT_EQ(beats.size(), 2u);
    EXPECT_GT(beats[0], 10);
    EXPECT_LT(beats[0], 400);
    const auto ts = f.read_doubles("/batch/steady_time_s").data;
    EXPECT_NEAR(ts[0], beats[0] * 0.75, 1e-9);  // docs/model.md: T = 0.75 s (80 bpm)
    const auto sbp = f.read_doubles("/batch/observables/sbp_ao");
    const auto dbp = f.read_doubles("/batch/observables/dbp_ao");
    EXPECT_EQ(sbp.dims, (std::vector<size_t>{2, 1}));
    EXPECT_NEAR(sbp.data[0], 119.55, 0.05) << integ;
    EXPECT_NEAR(dbp.data[0], 80.51, 0.05) << integ;
    EXPECT_GT(dbp.data[1], dbp.data[0] + 0.1) << integ;  // higher peripheral resistance: higher DBP
    EXPECT_LT(f.read_doubles("/batch/steady_change").data[0], 1e-3);
  }
  const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_unsteady.h5";
  const auto r = run_cli("simulate --model open-loop --until-steady --max-beats 3 --batch " + csv + " --out " + out, "unsteady");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("2 not steady"), std::string::npos) << r.err;
  auto f = results::File::open(out, results::Mode::ReadOnly);
  EXPECT_EQ(f.read_ints("/batch/steady").data, (std::vector<std::int64_t>{0, 0}));
  EXPECT_NE(f.read_strings("/batch/message")[0].find("not steady within --max-beats=3"), std::string::npos);
  EXPECT_TRUE(std::isnan(f.read_doubles("/batch/observables/sbp_ao").data[0]));
  const auto bad = run_cli("simulate --model open-loop --until-steady --beats 5 --batch " + csv + " --out " + out, "steady_beats");
  EXPECT_EQ(bad.code, 2);
}

TEST(BatchCli, ControllerRunsOnEitherIntegrator) {
  // `simulate --model controller --integrator batch|cvodes`: the same /simulation (1 s samples
  // of p_sa) from both integrators within 1e-3 mmHg, CVODES at rtol 1e-9 as the reference.
  const std::string ref = write_file("test_batch_ref.csv", "time_s,p_ref_mmHg\n0,95\n60,95\n120,130\n300,130\n");
  std::vector<std::vector<double>> p_sa;
  for (std::string integ : {"batch", "cvodes"}) {
    const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_ctrl_" + integ + ".h5";
    const std::string tol = integ == "cvodes" ? " --rtol 1e-9 --atol 1e-9" : "";
    const auto r = run_cli("simulate --model controller --inputs " + ref + " --integrator " + integ + tol + " --out " + out,
                           "ctrl_" + integ);
    ASSERT_EQ(r.code, 0) << r.err;
    auto f = results::File::open(out, results::Mode::ReadOnly);
    p_sa.push_back(f.read_doubles("/simulation/observables/p_sa").data);
    EXPECT_EQ(p_sa.back().size(), 301u);
  }
  ASSERT_EQ(p_sa[0].size(), p_sa[1].size());
  double worst = 0;
  for (size_t k = 0; k < p_sa[0].size(); ++k) worst = std::max(worst, std::abs(p_sa[0][k] - p_sa[1][k]));
  EXPECT_LT(worst, 1e-3);
  // 180 s after the last ramp P_sa has settled at G(0) P_ref (Eq 4.1: G(0) = alpha / (alpha + 1 + K_p/K_r)).
  const auto pc = default_params(models::Controller::params());
  EXPECT_NEAR(p_sa[0].back(), models::Controller::dc_gain(pc.data()) * 130.0, 1e-3);
}

TEST(BatchCli, BaroreflexRunsOnEitherIntegrator) {
  // `cvsid baroreflex --integrator batch|cvodes` on the thesis treadmill series
  // (data/sets/thesis/tmt.csv): the same Emax(t) on the 1 s grid within 1e-5 mmHg/ml.
  std::vector<std::vector<double>> emax;
  for (std::string integ : {"batch", "cvodes"}) {
    const std::string out = std::string(CVSID_BINARY_DIR) + "/test_batch_baro_" + integ + ".h5";
    const auto r = run_cli("baroreflex --bp " + std::string(CVSID_SOURCE_DIR) + "/data/sets/thesis/tmt.csv --integrator " +
                               integ + " --out " + out,
                           "baro_" + integ);
    ASSERT_EQ(r.code, 0) << r.err;
    auto f = results::File::open(out, results::Mode::ReadOnly);
    emax.push_back(f.read_doubles("/simulation/observables/emax").data);
  }
  ASSERT_EQ(emax[0].size(), emax[1].size());
  ASSERT_GT(emax[0].size(), 100u);
  for (size_t k = 0; k < emax[0].size(); ++k) EXPECT_NEAR(emax[0][k], emax[1][k], 1e-5) << k;
}
