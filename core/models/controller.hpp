// Model C — overwhelming controller in place of the ANS (docs/model.md "Model C"; thesis 4.2.3,
// Eq 4.1, Table 4.2).
//
// Plant: one series I_p, R_p, K_p, K_r path whose volume q charges the arterial elastance K_r.
// Controller: a series I_c, R_c, K_c path driven by the pressure error P_ref - P_sa; its reactive
// pressure K_c q_c, amplified by alpha, drives the plant (the LV actuator pressure u):
//     I_p df/dt = alpha K_c q_c - R_p f - (K_p + K_r) q,     dq/dt = f
//     I_c dg/dt = P_ref(t) - K_r q - R_c g - K_c q_c,        dq_c/dt = g
//     P_sa = K_r q,   u = alpha K_c q_c
// State (4, SI): f [m^3/s], q [m^3], g [m^3/s], q_c [m^3].  Input (NU = 1): u[0] = P_ref(t) in
// mmHg (piecewise linear; converted to Pa inside).  Parameters: docs/model.md's names and SI units;
// the plant defaults are read from model A's table (I_p = I_Sao, R_p = R_Sao, K_p = K_Svn,
// K_r = K_Sar), the controller's are Table 4.2.
//
// Initial state: the steady state for the reference `p_ref0` (mmHg), normally P_ref(t_0):
//     q = G(0) P_ref0 / K_r,  q_c = (K_p + K_r) q / (alpha K_c),  f = g = 0.
// Eq 4.1 in closed form (transfer(), characteristic(), poles(), alpha_critical()) is provided
// for tests and the tuning study: G(s) = alpha T2 / (T1 + alpha T2),
// T1(s) = (I_p s^2 + R_p s + K_p + K_r)(I_c s^2 + R_c s + K_c), T2 = K_r K_c.
//
// Thread-safety: a Controller value is immutable after construction; rhs() is pure.
#pragma once
#include <array>
#include <cmath>
#include <complex>
#include <limits>
#include <span>
#include <string_view>
#include <vector>

#include "core/cvodes.hpp"
#include "base/error.hpp"
#include "core/inputs.hpp"
#include "core/params.hpp"
#include "core/simulate.hpp"
#include "core/units.hpp"
#include "core/vocabulary.hpp"

namespace cvsid::models {

struct Controller {
  static constexpr std::string_view name = to_string(ModelKind::Controller);

  enum X : int { f, q, g, q_c, NX };
  enum P : int { alpha, R_c, K_c, I_c, I_p, R_p, K_p, K_r, NP };
  static constexpr int NU = 1;  // u[0] = P_ref(t), mmHg

  double p_ref0 = 0.0;  // mmHg: the reference whose steady state is the initial state

  static std::span<const ParamInfo> params();
  static std::span<const char* const> state_names();  // "f", "q", "g", "q_c"
  // Scale of each state in SI per user unit (ml/s for f, g; ml for q, q_c): atol_i = atol * scale.
  static double state_scale(int) { return units::ml; }

  // Steady-state gain G(0) = alpha / (alpha + 1 + K_p / K_r) (Eq 4.1 at s = 0).
  template <class T_> static T_ dc_gain(const T_* p) { return p[alpha] / (p[alpha] + 1.0 + p[K_p] / p[K_r]); }

  template <class T_> void initial_state(const T_* p, T_* x) const {
    x[q] = dc_gain(p) * (p_ref0 * units::mmHg) / p[K_r];
    x[q_c] = (p[K_p] + p[K_r]) * x[q] / (p[alpha] * p[K_c]);
    x[f] = T_(0.0);
    x[g] = T_(0.0);
  }

  // The RHS is smooth in t between the knots of P_ref, which the model does not see (kinks in the
  // forcing only; CVODES' error control handles them): no breakpoints.
  double next_breakpoint(double, const double*) const { return std::numeric_limits<double>::infinity(); }
  // No heartbeat: beat-wise readings, if asked for, use a nominal 1 s window.
  static double beat_period(double, const double*, const double*) { return 1.0; }

  // dx/dt (SI). Pure: no I/O, allocation or globals.
  template <class T_, class V>
  void rhs(const V& /*t*/, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* dx) const {
    const V P_ref = u[0] * units::mmHg;                                              // Pa
    dx[f] = (p[alpha] * p[K_c] * x[q_c] - p[R_p] * x[f] - (p[K_p] + p[K_r]) * x[q]) / p[I_p];  // m^3/s^2
    dx[q] = x[f];                                                                     // m^3/s
    dx[g] = (P_ref - p[K_r] * x[q] - p[R_c] * x[g] - p[K_c] * x[q_c]) / p[I_c];     // m^3/s^2
    dx[q_c] = x[g];                                                                   // m^3/s
  }

  // Observables: p_sa, u, p_ref (mmHg); f (ml/s), q (ml), g (ml/s), q_c (ml) — the states.
  static std::span<const char* const> observable_names();
  template <class T_, class V>
  void observables(const V& /*t*/, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* out) const {
    const double mm = 1.0 / units::mmHg, ml = 1.0 / units::ml;
    out[0] = p[K_r] * x[q] * mm;
    out[1] = p[alpha] * p[K_c] * x[q_c] * mm;
    out[2] = T_(u[0]);
    for (int i = 0; i < NX; ++i) out[3 + i] = x[i] * ml;
  }

  // ---- Eq 4.1 in closed form (p: the model's parameter array) ----
  // T1(s) in the factored form of docs/model.md.
  static std::complex<double> T1(const double* p, std::complex<double> s);
  // G(s) = alpha T2 / (T1(s) + alpha T2).
  static std::complex<double> transfer(const double* p, std::complex<double> s);
  // Coefficients of the closed-loop characteristic polynomial T1(s) + alpha T2, constant term
  // first: c[0] + c[1] s + ... + c[4] s^4 (SI products of the parameters).
  static std::array<double, 5> characteristic(const double* p);
  // Its four roots (1/s), the closed-loop poles, from the balanced companion matrix (Eigen).
  static std::array<std::complex<double>, 4> poles(const double* p);
  // Largest real part of the poles (1/s): < 0 means asymptotically stable.
  static double max_pole_real(const double* p);
  // Routh-Hurwitz: with all other parameters fixed, the alpha at which the closed loop becomes
  // marginally stable (a pole pair on the imaginary axis at s = +-j sqrt(c1 / c3)); stable for
  // 0 < alpha < alpha_critical, unstable above. Only c0 = (K_p + K_r) K_c + alpha K_r K_c depends
  // on alpha, so the quartic's Hurwitz condition c3 c2 c1 > c4 c1^2 + c3^2 c0 gives it in closed
  // form (the other condition, c3 c2 > c4 c1, holds for all positive parameters: T1 is the product
  // of two stable quadratics). Always > 0.
  static double alpha_critical(const double* p);
};

// One run of model C driven by P_ref (mmHg, piecewise linear), sampled every sample_dt on
// [t0, t_end]. The run starts at the steady state of p_ref_initial (mmHg; NaN: P_ref(t0)).
// Returns the samples (states SI, observables as observable_names()) and the integrator's
// outcome; numerical failures are a status, never an exception. Integrator/Options: CVODES by
// default, or simulate_controller<batch::Solo<Controller>>(..., batch::BatchOptions{...}) for
// the batch integrator (core/batch/solo.hpp). cancel: as SimulationSpec::cancel (core/simulate.hpp).
template <class Integrator = Cvodes<Controller>, class Options = CvodesOptions>
SimulationResult simulate_controller(const std::vector<double>& p, const PiecewiseLinear& p_ref, double t0,
                                     double t_end, double sample_dt, const Options& opt,
                                     double p_ref_initial = std::numeric_limits<double>::quiet_NaN(),
                                     const std::atomic<bool>* cancel = nullptr) {
  if (p.size() != static_cast<size_t>(Controller::NP)) throw InputError("simulate_controller: wrong number of parameters");
  if (!(t_end > t0)) throw InputError("simulate_controller: t_end must be after t0");
  Controller m;
  m.p_ref0 = std::isnan(p_ref_initial) ? p_ref.at(t0) : p_ref_initial;
  InputSignals inputs{{p_ref}};
  return simulate_sampled<Controller, Integrator>(m, p, &inputs, opt, t0, t_end, sample_dt, cancel);
}

}  // namespace cvsid::models
