// The per-instance CVODES integrator (core/cvodes.hpp) against a closed-form linear problem: a
// two-element Windkessel driven by a known flow, written here as a model that follows the model
// concept of core/models/open_loop.hpp.
//
//   C dP/dt = Q(t) - P / R,   Q(t) = Q0 + Q1 sin(w t),   P(0) = Q0 R.
// With tau = R C and A = Q1 R / (1 + (w tau)^2) the solution is
//   P(t) = Q0 R + A (sin(w t) - w tau cos(w t)) + A w tau exp(-t / tau)
// (particular solution A sin + B cos with B = -w tau A; the constant A w tau makes P(0) = Q0 R).
// The model reports a breakpoint every T seconds although its RHS is smooth, so the integrator's
// stop-and-reinitialise path (state and sensitivities) is exercised on every "beat".
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <span>
#include <string_view>
#include <vector>

#include "core/cvodes.hpp"
#include "core/params.hpp"
#include "core/readings.hpp"

namespace {

using cvsid::Cvodes;
using cvsid::CvodesOptions;
using cvsid::DenseView;
using cvsid::Observer;
using cvsid::ParamInfo;
using cvsid::Rule;
using cvsid::SimStatus;

struct Windkessel {
  static constexpr std::string_view name = "windkessel";
  enum X : int { P_art, NX };  // arterial pressure, Pa
  enum P : int { R, C, Q0, Q1, w, T, NP };
  static constexpr int NU = 0;

  static std::span<const ParamInfo> params() {
    static constexpr ParamInfo table[NP] = {
        {"R", "Ns/m^5", 1e8, Rule::Positive, "peripheral resistance (0.75 mmHg s/ml)"},
        {"C", "m^5/N", 1.5e-8, Rule::Positive, "arterial compliance (tau = R C = 1.5 s)"},
        {"Q0", "m^3/s", 1e-4, Rule::Any, "mean inflow (100 ml/s)"},
        {"Q1", "m^3/s", 8e-5, Rule::Any, "inflow amplitude (80 ml/s)"},
        {"w", "rad/s", 2 * 3.14159265358979323846 / 0.75, Rule::Positive, "inflow angular frequency"},
        {"T", "s", 0.75, Rule::Positive, "breakpoint spacing"},
    };
    return table;
  }
  static std::span<const char* const> state_names() {
    static constexpr const char* n[NX] = {"P_art"};
    return n;
  }
  static std::span<const char* const> observable_names() {
    static constexpr const char* n[] = {"p_art", "q_in"};  // Pa, m^3/s
    return n;
  }
  static double state_scale(int) { return 1.0; }  // atol in Pa
  template <class T_> static void initial_state(const T_* p, T_* x) { x[P_art] = p[Q0] * p[R]; }
  double next_breakpoint(double t, const double* p) const {
    double b = (std::floor(t / p[T]) + 1) * p[T];
    return b > t * (1 + 1e-12) + 1e-15 ? b : b + p[T];
  }
  static double beat_period(double, const double* p, const double*) { return p[T]; }
  template <class T_, class V> static T_ inflow(const V& t, const T_* p) {
    using std::sin;
    return p[Q0] + p[Q1] * sin(p[w] * t);
  }
  template <class T_, class V>
  void rhs(const V& t, const V&, const T_* x, const T_* p, const V*, T_* dx) const {
    dx[P_art] = (inflow(t, p) - x[P_art] / p[R]) / p[C];  // Pa/s
  }
  template <class T_, class V>
  void observables(const V& t, const V&, const T_* x, const T_* p, const V*, T_* out) const {
    out[0] = x[P_art];
    out[1] = inflow(t, p);
  }
};

std::vector<double> defaults() { return cvsid::default_params(Windkessel::params()); }

// The closed form above.
double exact(double t, const std::vector<double>& p) {
  using W = Windkessel;
  const double tau = p[W::R] * p[W::C], wt = p[W::w] * tau;
  const double A = p[W::Q1] * p[W::R] / (1 + wt * wt);
  return p[W::Q0] * p[W::R] + A * (std::sin(p[W::w] * t) - wt * std::cos(p[W::w] * t)) + A * wt * std::exp(-t / tau);
}

// dP/dp_k of the closed form by central differences (relative step 1e-5: truncation ~1e-10,
// rounding ~1e-11 relative — far below the 1e-5 being tested).
double exact_sens(double t, std::vector<double> p, int k) {
  const double h = 1e-5 * p[k], pk = p[k];
  p[k] = pk + h;
  const double up = exact(t, p);
  p[k] = pk - h;
  return (up - exact(t, p)) / (2 * h);
}

constexpr double kEnd = 6 * 0.75;  // six periods, three time constants

TEST(Integrator, WindkesselDenseOutputMatchesClosedForm) {
  const auto p = defaults();
  Windkessel m;
  CvodesOptions opt;
  opt.rtol = 1e-10;
  opt.atol = 1e-8;  // Pa
  Cvodes<Windkessel> cv(m, p, nullptr, opt);
  cvsid::Sampler<Windkessel> s(m, p, nullptr, 0.0, kEnd, 1e-3);
  Observer* obs[] = {&s};
  const auto out = cv.run(0.0, cv.initial_state(), kEnd, obs);
  ASSERT_TRUE(out.ok()) << out.message;
  EXPECT_NEAR(out.t_reached, kEnd, 1e-12);
  ASSERT_EQ(s.time.size(), 4501u);  // 0, 1 ms, ..., 4.5 s
  double worst = 0;
  for (size_t i = 0; i < s.time.size(); ++i) {
    const double ex = exact(s.time[i], p);
    worst = std::max(worst, std::abs(s.states[i] - ex) / std::abs(ex));
    EXPECT_DOUBLE_EQ(s.obs[2 * i], s.states[i]);
  }
  EXPECT_LT(worst, 1e-6);
  EXPECT_NEAR(out.x_end[0], exact(kEnd, p), 1e-6 * exact(kEnd, p));
}

// Records the state and forward sensitivities on a uniform grid from the dense output.
class SensGrid final : public Observer {
 public:
  explicit SensGrid(double dt) : dt_(dt) {}
  bool on_step(double t_lo, double t_hi, double, const DenseView& d) override {
    for (double t = next_ * dt_; t <= t_hi; t = ++next_ * dt_) {
      const double tc = std::clamp(t, t_lo, t_hi);
      double x, s;
      d.state(tc, &x);
      time.push_back(tc);
      state.push_back(x);
      sens.resize(d.n_sensitivities());
      for (int k = 0; k < d.n_sensitivities(); ++k) d.sensitivity(tc, k, &s), sens[k].push_back(s);
    }
    return true;
  }
  std::vector<double> time, state;
  std::vector<std::vector<double>> sens;  // [k][sample]

 private:
  double dt_;
  long next_ = 0;
};

// Forward sensitivities dP/dR and dP/dC (exact sensitivity RHS by dual numbers, initial
// sensitivity dP(0)/dR = Q0 by differentiating initial_state) against the closed form, within
// 1e-5 of each sensitivity's largest magnitude over the run (pointwise relative error is
// meaningless where dP/dC crosses zero).
TEST(Integrator, WindkesselForwardSensitivities) {
  const auto p = defaults();
  Windkessel m;
  CvodesOptions opt;
  opt.rtol = 1e-10;
  opt.atol = 1e-8;
  Cvodes<Windkessel> cv(m, p, nullptr, opt);
  cv.enable_sensitivities({Windkessel::R, Windkessel::C});
  SensGrid g(5e-3);
  Observer* obs[] = {&g};
  const auto out = cv.run(0.0, cv.initial_state(), kEnd, obs);
  ASSERT_TRUE(out.ok()) << out.message;
  ASSERT_EQ(g.sens.size(), 2u);
  ASSERT_EQ(g.time.size(), 901u);
  EXPECT_NEAR(g.sens[0][0], p[Windkessel::Q0], 1e-12);  // dP(0)/dR = Q0
  for (int k = 0; k < 2; ++k) {
    const int ip = k == 0 ? Windkessel::R : Windkessel::C;
    double scale = 0, worst = 0;
    for (double t : g.time) scale = std::max(scale, std::abs(exact_sens(t, p, ip)));
    for (size_t i = 0; i < g.time.size(); ++i)
      worst = std::max(worst, std::abs(g.sens[k][i] - exact_sens(g.time[i], p, ip)) / scale);
    EXPECT_LT(worst, 1e-5) << Windkessel::params()[ip].name;
    EXPECT_GT(scale, 0);
  }
  // The states are unaffected by carrying sensitivities.
  for (size_t i = 0; i < g.time.size(); ++i) EXPECT_NEAR(g.state[i], exact(g.time[i], p), 1e-6 * exact(g.time[i], p));
}

// Failures are values (core/status.hpp), never exceptions.
TEST(Integrator, StepBudgetExhaustedIsAStatus) {
  const auto p = defaults();
  Windkessel m;
  CvodesOptions opt;
  opt.max_steps = 5;
  Cvodes<Windkessel> cv(m, p, nullptr, opt);
  cvsid::SimOutcome out;
  EXPECT_NO_THROW(out = cv.run(0.0, cv.initial_state(), kEnd, {}));
  EXPECT_EQ(out.status, SimStatus::TooManySteps);
  EXPECT_EQ(out.steps, 5);
  EXPECT_LT(out.t_reached, kEnd);
  EXPECT_NE(out.message.find("max_steps=5"), std::string::npos) << out.message;
}

TEST(Integrator, NonFiniteDerivativeIsAStatus) {
  auto p = defaults();
  p[Windkessel::C] = std::numeric_limits<double>::quiet_NaN();  // dP/dt is NaN from the start
  Windkessel m;
  Cvodes<Windkessel> cv(m, p, nullptr, CvodesOptions{});
  cvsid::SimOutcome out;
  EXPECT_NO_THROW(out = cv.run(0.0, cv.initial_state(), kEnd, {}));
  EXPECT_EQ(out.status, SimStatus::NonFinite) << out.message;
  EXPECT_FALSE(out.ok());
  EXPECT_EQ(out.t_reached, 0.0);
}

}  // namespace
