// Model A — open-loop circulation (docs/model.md "Model A"; thesis ch. 3, Fig 3.3/3.4).
//
// Eight capacitive compartments (P = K V, zero unstressed volume) joined by six series R-I
// segments, driven by semi-sinusoidal ventricular pressure sources through four valves.
// State (14, SI): V_ao..V_la [m^3], Q_ao..Q_pv [m^3/s].  Parameters: docs/model.md's names and
// units (SI for K, R, I; mmHg for the source pressures; s for T and Tsys).
//
// Valves: Q = dP / R with R = R_open when open and R_closed when closed.
//   timed    — open on the tau-intervals of Table 3.2 (half-open, wrapping past T). The RHS is
//              discontinuous there, so the integrators stop at every switching instant
//              (breakpoints()) and evaluate the valve states at `t_seg`, a time strictly inside
//              the current smooth segment — never at the boundary, where rounding could put
//              tau on the wrong side.
//   pressure — a valve is open iff its dP > 0 (a diode). Q is continuous across dP = 0.
//
// Thread-safety: an OpenLoop value is immutable after construction; rhs() is pure.
#pragma once
#include <array>
#include <cmath>
#include <span>
#include <string_view>
#include <vector>

#include "core/math.hpp"
#include "core/params.hpp"
#include "core/units.hpp"
#include "core/vocabulary.hpp"

namespace cvsid::models {

struct OpenLoop {
  static constexpr std::string_view name = to_string(ModelKind::OpenLoop);

  enum X : int { V_ao, V_sa, V_sv, V_ra, V_pa, V_par, V_pv, V_la, Q_ao, Q_sa, Q_sv, Q_pa, Q_par, Q_pv, NX };
  enum P : int {
    K_Sao, R_Sao, I_Sao, K_Sar, R_Sar, I_Sar, K_Svn, R_Svn, I_Svn, K_Sra,
    K_PAR, R_PAR, I_PAR, K_Par, R_Par, I_Par, K_Pvn, R_Pvn, I_Pvn, K_Pla,
    R_open, R_closed, Ps_lv, Pd_lv, Ps_rv, Pd_rv, T, Tsys, NP
  };
  static constexpr int NU = 0;  // no input signals
  static constexpr int NG = 4;  // kink locators (pressure mode: the valves' dP)

  // Valve timings of Table 3.2 (s after the start of the beat; close times > T wrap).
  static constexpr double av_open = 0.077, av_close = 0.250;
  static constexpr double pv_open = 0.035, pv_close = 0.296;
  static constexpr double tv_open = 0.361, mv_open = 0.374, wrap_close = 0.001;  // close at T + 0.001

  ValveMode valves = ValveMode::Timed;

  static std::span<const ParamInfo> params();
  static std::span<const char* const> state_names();  // "V_ao", ...
  // Scale of each state in SI per "user unit" (ml, ml/s): atol_i = atol * state_scale(i).
  static double state_scale(int i) { (void)i; return units::ml; }

  // docs/model.md initial state: pressures ao 90, sa 88, sv 5, ra 4, pa 12, par 11, pv 6, la 5 mmHg.
  template <class T_> static void initial_state(const T_* p, T_* x) {
    const double pressures[8] = {90, 88, 5, 4, 12, 11, 6, 5};
    const int K[8] = {K_Sao, K_Sar, K_Svn, K_Sra, K_PAR, K_Par, K_Pvn, K_Pla};
    for (int i = 0; i < 8; ++i) x[i] = (pressures[i] * units::mmHg) / p[K[i]];
    for (int i = Q_ao; i <= Q_pv; ++i) x[i] = T_(0.0);
  }

  // Times in (t, t + T] where the RHS is not smooth (valve switches in timed mode; the source's
  // kinks at tau = Tsys and tau = 0 in both modes). Returns the first one strictly after t.
  double next_breakpoint(double t, const double* p) const;

  // Beat period (s) used for beat-wise readings at time t.
  static double beat_period(double /*t*/, const double* p, const double* /*u*/) { return p[T]; }

  // Auxiliary quantities shared by rhs() and observables().
  template <class T_> struct Aux {
    T_ P_ao, P_sa, P_sv, P_ra, P_pa, P_par, P_pv, P_la, P_lv, P_rv;  // Pa
    T_ Q_av, Q_mv, Q_tv, Q_pvalve;                                    // m^3/s
  };

  // Semi-sinusoidal source (mmHg): Pd + (Ps - Pd) sin(pi tau / Tsys) for tau < Tsys, else Pd.
  template <class T_>
  static T_ source(const T_& tau, const T_& Ps, const T_& Pd, const T_& Ts) {
    using std::sin;
    return select(tau < Ts, Pd + (Ps - Pd) * sin(units::pi * tau / Ts), Pd);
  }

  // tau of time t (value type V: double or a pack).
  template <class V, class B> static V tau_of(const V& t, const B& Tb) {
    using std::floor;
    return t - floor(t / Tb) * Tb;
  }

  // --- building blocks shared with model D (core/models/closed_loop.hpp), whose parameter
  // array starts with model A's K_Sao..R_closed in the same order.

  // Compartment pressures P = K V (Pa); K_svn is passed because model D varies it with workload.
  template <class T_>
  static void compartment_pressures(const T_* x, const T_* p, const T_& K_svn, Aux<T_>& a) {
    a.P_ao = p[K_Sao] * x[V_ao];
    a.P_sa = p[K_Sar] * x[V_sa];
    a.P_sv = K_svn * x[V_sv];
    a.P_ra = p[K_Sra] * x[V_ra];
    a.P_pa = p[K_PAR] * x[V_pa];
    a.P_par = p[K_Par] * x[V_par];
    a.P_pv = p[K_Pvn] * x[V_pv];
    a.P_la = p[K_Pla] * x[V_la];
  }
  // Pressure-mode valves (diodes): Q = dP / R_open if dP > 0 else dP / R_closed. Needs a.P_lv, a.P_rv.
  template <class T_>
  static void diode_valves(const T_* p, Aux<T_>& a) {
    const T_ g_open = 1.0 / p[R_open], g_closed = 1.0 / p[R_closed];
    const T_ dP_av = a.P_lv - a.P_ao, dP_mv = a.P_la - a.P_lv;
    const T_ dP_tv = a.P_ra - a.P_rv, dP_pv = a.P_rv - a.P_pa;
    a.Q_av = dP_av * select(dP_av > 0.0, g_open, g_closed);
    a.Q_mv = dP_mv * select(dP_mv > 0.0, g_open, g_closed);
    a.Q_tv = dP_tv * select(dP_tv > 0.0, g_open, g_closed);
    a.Q_pvalve = dP_pv * select(dP_pv > 0.0, g_open, g_closed);
  }
  // The 14 circulation derivatives (docs/model.md "Equations"); R_sar is the systemic arterial
  // resistance in effect (model D's vasomotor effector changes it).
  template <class T_>
  static void circulation_dx(const T_* x, const T_* p, const Aux<T_>& a, const T_& R_sar, T_* dx) {
    dx[V_ao] = a.Q_av - x[Q_ao];
    dx[V_sa] = x[Q_ao] - x[Q_sa];
    dx[V_sv] = x[Q_sa] - x[Q_sv];
    dx[V_ra] = x[Q_sv] - a.Q_tv;
    dx[V_pa] = a.Q_pvalve - x[Q_pa];
    dx[V_par] = x[Q_pa] - x[Q_par];
    dx[V_pv] = x[Q_par] - x[Q_pv];
    dx[V_la] = x[Q_pv] - a.Q_mv;
    dx[Q_ao] = (a.P_ao - a.P_sa - p[R_Sao] * x[Q_ao]) / p[I_Sao];
    dx[Q_sa] = (a.P_sa - a.P_sv - R_sar * x[Q_sa]) / p[I_Sar];
    dx[Q_sv] = (a.P_sv - a.P_ra - p[R_Svn] * x[Q_sv]) / p[I_Svn];
    dx[Q_pa] = (a.P_pa - a.P_par - p[R_PAR] * x[Q_pa]) / p[I_PAR];
    dx[Q_par] = (a.P_par - a.P_pv - p[R_Par] * x[Q_par]) / p[I_Par];
    dx[Q_pv] = (a.P_pv - a.P_la - p[R_Pvn] * x[Q_pv]) / p[I_Pvn];
  }

  // Root functions whose zeros are the RHS's kinks: a diode valve's dP in pressure mode
  // (constant in timed mode, whose switches are breakpoints instead).
  void roots(double t, const double* x, const double* p, const double* /*u*/, double* g) const {
    if (valves == ValveMode::Timed) { for (int i = 0; i < NG; ++i) g[i] = 1.0; return; }
    const Aux<double> a = aux(t, t, x, p);
    g[0] = a.P_lv - a.P_ao; g[1] = a.P_la - a.P_lv; g[2] = a.P_ra - a.P_rv; g[3] = a.P_rv - a.P_pa;
  }

  template <class T_, class V>
  Aux<T_> aux(const V& t, const V& t_seg, const T_* x, const T_* p) const {
    using std::floor;
    Aux<T_> a;
    compartment_pressures(x, p, p[K_Svn], a);
    // tau = t - k T with k from the value (k is piecewise constant: d tau / d T = -k).
    const auto Tb = value_of(p[T]);
    const V k = floor(t / Tb);
    const T_ tau = t - k * p[T];
    a.P_lv = source(tau, p[Ps_lv], p[Pd_lv], p[Tsys]) * units::mmHg;
    a.P_rv = source(tau, p[Ps_rv], p[Pd_rv], p[Tsys]) * units::mmHg;
    if (valves == ValveMode::Timed) {
      const T_ g_open = 1.0 / p[R_open], g_closed = 1.0 / p[R_closed];
      const V ts = tau_of(t_seg, Tb);
      auto in = [&](double o, double c) { return land(ts >= V(o), ts < V(c)); };
      auto wrapped = [&](double o) { return lor(ts >= V(o), ts < V(wrap_close)); };
      a.Q_av = (a.P_lv - a.P_ao) * select(in(av_open, av_close), g_open, g_closed);
      a.Q_pvalve = (a.P_rv - a.P_pa) * select(in(pv_open, pv_close), g_open, g_closed);
      a.Q_tv = (a.P_ra - a.P_rv) * select(wrapped(tv_open), g_open, g_closed);
      a.Q_mv = (a.P_la - a.P_lv) * select(wrapped(mv_open), g_open, g_closed);
    } else {
      diode_valves(p, a);
    }
    return a;
  }

  // dx/dt at time t (SI). `u` is unused (NU = 0). Pure: no I/O, allocation or globals.
  template <class T_, class V>
  void rhs(const V& t, const V& t_seg, const T_* x, const T_* p, const V* /*u*/, T_* dx) const {
    const Aux<T_> a = aux(t, t_seg, x, p);
    circulation_dx(x, p, a, p[R_Sar], dx);
  }

  // Observables (docs/model.md names): p_<site> mmHg, q_<segment|valve> ml/s, v_<compartment> ml.
  static std::span<const char* const> observable_names();
  template <class T_, class V>
  void observables(const V& t, const V& t_seg, const T_* x, const T_* p, const V* /*u*/, T_* out) const {
    const Aux<T_> a = aux(t, t_seg, x, p);
    const double mm = 1.0 / units::mmHg, ml = 1.0 / units::ml;
    int i = 0;
    for (const T_* P : {&a.P_ao, &a.P_sa, &a.P_sv, &a.P_ra, &a.P_pa, &a.P_par, &a.P_pv, &a.P_la, &a.P_lv, &a.P_rv})
      out[i++] = *P * mm;
    for (int q = Q_ao; q <= Q_pv; ++q) out[i++] = x[q] * ml;
    for (const T_* Q : {&a.Q_av, &a.Q_mv, &a.Q_tv, &a.Q_pvalve}) out[i++] = *Q * ml;
    for (int v = V_ao; v <= V_la; ++v) out[i++] = x[v] * ml;
  }
};

}  // namespace cvsid::models
