// Model D — closed loop: circulation + baroreflex (docs/model.md "Model D", the identification model).
//
// Model A's circulation with elastance ventricles and pressure-driven valves, plus model B
// sensing filtered systemic-arterial pressure and setting LV contractility (Emax) and the
// systemic arterial resistance (vasomotor effector). Inputs: u[0] = HR(t) (bpm), u[1] = w(t)
// workload in [0, 1], both piecewise linear.
// State (20): model A's 14 (SI), V_lv, V_rv [m^3], Pbar [Pa], x1, S [-], phi [beats].
// The parameter array starts with model A's K_Sao..R_closed in model A's order, so the
// circulation building blocks of OpenLoop apply unchanged.
// The RHS is continuous (diode valves: Q is continuous at dP = 0; a(tau) is continuous), so
// there are no breakpoints. Thread-safety: immutable; rhs() is pure.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <span>
#include <string_view>

#include "core/models/baroreflex_parts.hpp"
#include "core/models/open_loop.hpp"

namespace cvsid::models {

struct ParamSet;  // core/models/parameter_sets.hpp

struct ClosedLoop {
  static constexpr std::string_view name = to_string(ModelKind::ClosedLoop);
  using A = OpenLoop;

  enum X : int { V_lv = A::NX, V_rv, Pbar, x1, S, phi, NX };
  enum P : int {
    // model A's circulation (same order and meaning as OpenLoop::P up to R_closed)
    K_Sao, R_Sao, I_Sao, K_Sar, R_Sar, I_Sar, K_Svn, R_Svn, I_Svn, K_Sra,
    K_PAR, R_PAR, I_PAR, K_Par, R_Par, I_Par, K_Pvn, R_Pvn, I_Pvn, K_Pla, R_open, R_closed,
    // ventricles
    Emin_lv, Emin_rv, Emax_rv,
    // baroreflex (model B) and pressure sensing
    tau_map, P_mid, k_s, K1, T1, G_h, G_n, K2, T2, D0, L1, ESV,
    // effectors and exercise
    k_w, g_w, k_v, G_R, sigma_0,
    // physiological exercise response (docs/model.md note (9)); k_e = k_mp = 0 in legacy-exercise
    k_e, k_mp, w_mp, NP
  };
  static_assert(int(R_closed) == int(A::R_closed) && int(K_Svn) == int(A::K_Svn));
  static constexpr int NU = 2;  // HR (bpm), workload (-)
  static constexpr int NG = 6;  // kink locators: four valve dPs, phase wrap, end of systole

  static std::span<const ParamInfo> params();
  // Named sets (core/models/parameter_sets.hpp): "legacy-exercise".
  static std::span<const ParamSet> parameter_sets();
  static std::span<const char* const> state_names();
  static std::span<const char* const> observable_names();
  static double state_scale(int i) {
    if (i < Pbar) return units::ml;  // volumes ml, flows ml/s
    if (i == Pbar) return units::mmHg;
    return 1.0;
  }

  // docs/model.md: pressures ao 95, sa 92, sv 11, ra 3, pa 12, par 10, pv 6, la 5 mmHg (volumes from
  // the resting elastances); flows 0; V_lv = V_rv = 120 ml; Pbar = 92 mmHg; x1 = S = B'(92); phi = 0.
  template <class T_> static void initial_state(const T_* p, T_* x) {
    const double pressures[8] = {95, 92, 11, 3, 12, 10, 6, 5};
    const int K[8] = {K_Sao, K_Sar, K_Svn, K_Sra, K_PAR, K_Par, K_Pvn, K_Pla};
    for (int i = 0; i < 8; ++i) x[i] = (pressures[i] * units::mmHg) / p[K[i]];
    for (int i = A::Q_ao; i <= A::Q_pv; ++i) x[i] = T_(0.0);
    x[V_lv] = T_(120 * units::ml);
    x[V_rv] = T_(120 * units::ml);
    x[Pbar] = T_(92 * units::mmHg);
    const T_ b0 = baro::s_curve(T_(92.0), p[P_mid], p[k_s]);
    x[x1] = b0;
    x[S] = b0;
    x[phi] = T_(0.0);
  }

  double next_breakpoint(double, const double*) const { return std::numeric_limits<double>::infinity(); }
  static double beat_period(double, const double*, const double* u) { return 60.0 / u[0]; }

  // Zeros at the RHS's kinks: diode valves' dP = 0, phi integer (sin(pi phi)), tau = Tsys.
  void roots(double t, const double* x, const double* p, const double* u, double* g) const {
    const Aux<double> a = aux(t, x, p, u);
    g[0] = a.c.P_lv - a.c.P_ao; g[1] = a.c.P_la - a.c.P_lv; g[2] = a.c.P_ra - a.c.P_rv; g[3] = a.c.P_rv - a.c.P_pa;
    g[4] = std::sin(units::pi * x[phi]);
    const double Tb = 60.0 / u[0];
    g[5] = (x[phi] - std::floor(x[phi])) * Tb - 0.34 * std::sqrt(Tb / 0.75);
  }

  template <class T_> struct Aux {
    A::Aux<T_> c;          // circulation pressures (Pa) and valve flows (m^3/s)
    T_ emax, sigma, b_prime, b_b, R_sar, E_lv, E_rv;
  };

  // Venous elastance K_Svn(t) = K_Svn (1 + k_v w + k_mp (1 - exp(-w / w_mp))): venous stiffening
  // in proportion to the workload (note (7)) and the muscle pump, which moves venous blood to the
  // heart from the onset of exercise and saturates once the working muscles' veins are emptied
  // (note (9)). T_: the parameter type, V: the input's.
  template <class T_, class V>
  static T_ venous_elastance(const T_* p, const V& w) {
    using std::exp;
    return p[K_Svn] * (1.0 + p[k_v] * w + p[k_mp] * (1.0 - exp(-w / p[w_mp])));
  }

  // Auxiliary quantities. The discrete states (valves open/closed, systole/diastole, beat
  // index) are decided from the state (held == nullptr: diode valves, tau from frac(phi)) or
  // taken from `held` (the held-mode form below, for integrators that switch them only at
  // located events).
  template <class T_, class V>
  Aux<T_> aux(const V& t, const T_* x, const T_* p, const V* u, const V* held = nullptr) const {
    (void)t;
    using std::floor;
    using std::sin;
    using std::sqrt;
    Aux<T_> a;
    const V hr = u[0], w = u[1];
    A::compartment_pressures(x, p, venous_elastance(p, w), a.c);
    // Cardiac phase: T = 60/HR, tau = frac(phi) T, Tsys = 0.34 s sqrt(T / 0.75 s).
    const V Tb = 60.0 / hr;
    const V Ts = 0.34 * sqrt(Tb / 0.75);
    T_ act;
    if (held == nullptr) {
      const T_ tau = (x[phi] - floor(value_of(x[phi]))) * Tb;
      act = select(tau < Ts, sin(units::pi * tau / Ts), T_(0.0));
    } else {
      const T_ tau = (x[phi] - held[kBeat]) * Tb;
      act = held[kSystole] * sin(units::pi * tau / Ts);
    }
    // Baroreflex driven by the filtered arterial pressure Pbar (Pa -> mmHg).
    a.b_prime = baro::s_curve(x[Pbar] * (1.0 / units::mmHg), p[P_mid], p[k_s]);
    a.b_b = baro::baroreceptor_out(p[K1], a.b_prime, x[x1]);
    a.sigma = p[K2] * x[S];
    // Exercise inotropy (note (9)): the sympathetic drive of exercise raises the contractility
    // of both ventricles beyond the reflex's, in proportion to the workload.
    const T_ inotropy = 1.0 + p[k_e] * w;
    a.emax = baro::emax_of(p[L1], p[D0], a.sigma) * inotropy;
    a.E_lv = p[Emin_lv] + (a.emax - p[Emin_lv]) * act;  // mmHg/ml
    a.E_rv = p[Emin_rv] + (p[Emax_rv] * inotropy - p[Emin_rv]) * act;
    const double to_pa = units::mmHg / units::ml;         // (mmHg/ml) * m^3 -> Pa
    a.c.P_lv = a.E_lv * x[V_lv] * to_pa;
    a.c.P_rv = a.E_rv * x[V_rv] * to_pa;
    if (held == nullptr) {
      A::diode_valves(p, a.c);
    } else {  // Q = dP (g_closed + open (g_open - g_closed)): the held valve state, no sign test
      const T_ g_open = 1.0 / p[R_open], g_closed = 1.0 / p[R_closed], dg = g_open - g_closed;
      a.c.Q_av = (a.c.P_lv - a.c.P_ao) * (g_closed + held[kAv] * dg);
      a.c.Q_mv = (a.c.P_la - a.c.P_lv) * (g_closed + held[kMv] * dg);
      a.c.Q_tv = (a.c.P_ra - a.c.P_rv) * (g_closed + held[kTv] * dg);
      a.c.Q_pvalve = (a.c.P_rv - a.c.P_pa) * (g_closed + held[kPv] * dg);
    }
    using std::exp;
    a.R_sar = p[R_Sar] / (1.0 + p[k_w] * w) * exp(-p[G_R] * (a.sigma - p[sigma_0]));
    return a;
  }

  template <class T_, class V>
  void rhs(const V& t, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* dx) const {
    derivatives(aux(t, x, p, u), x, p, u, dx);
  }

  // ---- Held-mode form (core/batch/group_rodas.hpp) -----------------------------------------
  // The same equations with the discrete states held fixed between located events, as AMICI
  // does with Heaviside variables: no sign test inside the right-hand side, so no step
  // straddles a kink, and the event times are located per instance (they depend smoothly on
  // the parameters, which is what differences across lanes need).
  // held[kAv..kPv]: valve open (1) / closed (0); held[kSystole]: 1 in systole; held[kBeat]: the
  // beat index k (tau = (phi - k) T). Event c happens when events()[c] < 0:
  //   valves   open: dP, closed: -dP            (Pa)       -> the valve flips
  //   systole  in systole: Tsys - tau, else 1   (s)        -> diastole
  //   beat     k + 1 - phi                      (beats)    -> k + 1, systole
  // At each of these the right-hand side is continuous (Q = 0 at dP = 0; a(tau) = 0 at tau = 0
  // and tau = Tsys), so the state needs no jump and the sensitivities no jump term.
  enum Held : int { kAv, kMv, kTv, kPv, kSystole, kBeat, NH };
  static constexpr int NE = NH;  // one event function per held state

  // Held states that agree with the state-decided form at (t, x).
  void held_init(double t, const double* x, const double* p, const double* u, double* held) const {
    const Aux<double> a = aux(t, x, p, u);
    held[kAv] = a.c.P_lv - a.c.P_ao > 0 ? 1 : 0;
    held[kMv] = a.c.P_la - a.c.P_lv > 0 ? 1 : 0;
    held[kTv] = a.c.P_ra - a.c.P_rv > 0 ? 1 : 0;
    held[kPv] = a.c.P_rv - a.c.P_pa > 0 ? 1 : 0;
    held[kBeat] = std::floor(x[phi]);
    const double Tb = 60.0 / u[0];
    held[kSystole] = (x[phi] - held[kBeat]) * Tb < 0.34 * std::sqrt(Tb / 0.75) ? 1 : 0;
  }
  // V: double (one instance) or a SIMD pack (one instance per lane); arithmetic only, so both.
  template <class V>
  void events(const V& t, const V* x, const V* p, const V* u, const V* held, V* g) const {
    using std::sqrt;
    const Aux<V> a = aux(t, x, p, u, held);
    const V dP[4] = {a.c.P_lv - a.c.P_ao, a.c.P_la - a.c.P_lv, a.c.P_ra - a.c.P_rv, a.c.P_rv - a.c.P_pa};
    for (int c = kAv; c <= kPv; ++c) g[c] = (2.0 * held[c] - 1.0) * dP[c];  // open: dP, closed: -dP
    const V Tb = 60.0 / u[0];
    const V to_end = 0.34 * sqrt(Tb / 0.75) - (x[phi] - held[kBeat]) * Tb;
    g[kSystole] = held[kSystole] * to_end + (1.0 - held[kSystole]);   // diastole: 1
    g[kBeat] = held[kBeat] + 1.0 - x[phi];
  }
  // Plausible band of the compartment and ventricular pressures (mmHg): a state outside it (or
  // non-finite) is a failed instance, not a result (docs/model.md "Limits").
  static constexpr double kPlausibleLow = -50, kPlausibleHigh = 400;
  // nullptr when every compartment pressure at (t, x) lies in the band, else the first
  // offending name (the ventricles' follow through the valves).
  // Every compartment pressure at (x, u) inside the band: V double (a bool) or a SIMD pack (a
  // mask of the lanes, NaN outside), so the fit kernel checks all lanes at once per step.
  template <class V>
  auto in_plausible_band(const V* x, const V* p, const V* u) const {
    Aux<V> a;
    A::compartment_pressures(x, p, venous_elastance(p, u[1]), a.c);
    const V lo(kPlausibleLow * units::mmHg), hi(kPlausibleHigh * units::mmHg);
    auto ok = (a.c.P_ao >= lo) & (a.c.P_ao <= hi);
    for (const V* P : {&a.c.P_sa, &a.c.P_sv, &a.c.P_ra, &a.c.P_pa, &a.c.P_par, &a.c.P_pv, &a.c.P_la})
      ok = ok & (*P >= lo) & (*P <= hi);
    return ok;
  }
  const char* implausible(const double* x, const double* p, const double* u) const {
    Aux<double> a;
    A::compartment_pressures(x, p, venous_elastance(p, u[1]), a.c);
    const double* P[8] = {&a.c.P_ao, &a.c.P_sa, &a.c.P_sv, &a.c.P_ra, &a.c.P_pa, &a.c.P_par, &a.c.P_pv, &a.c.P_la};
    static constexpr const char* names[8] = {"p_ao", "p_sa", "p_sv", "p_ra", "p_pa", "p_par", "p_pv", "p_la"};
    for (int i = 0; i < 8; ++i) {
      const double mm = *P[i] / units::mmHg;
      if (!(mm >= kPlausibleLow && mm <= kPlausibleHigh)) return names[i];
    }
    return nullptr;
  }
  static void switch_held(int c, double* held) {
    if (c <= kPv) held[c] = held[c] != 0 ? 0 : 1;
    else if (c == kSystole) held[kSystole] = 0;
    else { held[kBeat] += 1; held[kSystole] = 1; }
  }
  // Pattern of the held-mode Jacobian d(dx)/dx, row i: the states dx_i depends on (through the
  // ventricles, whose elastance depends on V, S (Emax) and phi, the valve flows tie V_lv and V_rv
  // to their neighbours; S also sets the systemic arterial resistance). The fit kernel compiles
  // its elimination order and substitutions from it, and checks it on first use against
  // dual-number probes of rhs_held (core/batch/group_rodas.hpp).
  static constexpr std::array<std::uint32_t, NX> kJacobianRows = [] {
    auto row = [](std::initializer_list<int> deps) {
      std::uint32_t m = 0;
      for (int j : deps) m |= 1u << j;
      return m;
    };
    using enum A::X;
    return std::array<std::uint32_t, X::NX>{
        row({V_ao, Q_ao, V_lv, S, phi}),         // dV_ao
        row({Q_ao, Q_sa}),                       // dV_sa
        row({Q_sa, Q_sv}),                       // dV_sv
        row({V_ra, Q_sv, V_rv, phi}),            // dV_ra
        row({V_pa, Q_pa, V_rv, phi}),            // dV_pa
        row({Q_pa, Q_par}),                      // dV_par
        row({Q_par, Q_pv}),                      // dV_pv
        row({V_la, Q_pv, V_lv, S, phi}),         // dV_la
        row({V_ao, V_sa, Q_ao}),                 // dQ_ao
        row({V_sa, V_sv, Q_sa, S}),              // dQ_sa
        row({V_sv, V_ra, Q_sv}),                 // dQ_sv
        row({V_pa, V_par, Q_pa}),                // dQ_pa
        row({V_par, V_pv, Q_par}),               // dQ_par
        row({V_pv, V_la, Q_pv}),                 // dQ_pv
        row({V_ao, V_la, V_lv, S, phi}),         // dV_lv
        row({V_ra, V_pa, V_rv, phi}),            // dV_rv
        row({V_sa, Pbar}),                       // dPbar
        row({Pbar, x1}),                         // dx1
        row({Pbar, x1, S}),                      // dS
        row({}),                                 // dphi: HR is an input
    };
  }();
  template <class T_, class V>
  void rhs_held(const V& t, const T_* x, const T_* p, const V* u, const V* held, T_* dx) const {
    derivatives(aux(t, x, p, u, held), x, p, u, dx);
  }

  template <class T_, class V>
  void derivatives(const Aux<T_>& a, const T_* x, const T_* p, const V* u, T_* dx) const {
    A::circulation_dx(x, p, a.c, a.R_sar, dx);
    dx[V_lv] = a.c.Q_mv - a.c.Q_av;
    dx[V_rv] = a.c.Q_tv - a.c.Q_pvalve;
    dx[Pbar] = (a.c.P_sa - x[Pbar]) / p[tau_map];
    dx[x1] = baro::baroreceptor_dx1(p[T1], a.b_prime, x[x1]);
    const V w = u[1];
    const T_ G_h_t = p[G_h] * (1.0 - p[g_w] * w);
    dx[S] = baro::sympathetic_dS(p[T2], G_h_t * p[G_n] * a.b_b, x[S]);
    dx[phi] = T_(0.0) + u[0] * (1.0 / 60.0);
  }

  // p_<site> (mmHg), q_<segment|valve> (ml/s), v_<compartment> (ml), emax (mmHg/ml), esp (mmHg),
  // map (= Pbar, mmHg), b_prime, b_b, s, sigma, hr (bpm), workload, r_sar (Ns/m^5).
  template <class T_, class V>
  void observables(const V& t, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* out) const {
    const Aux<T_> a = aux(t, x, p, u);
    const double mm = 1.0 / units::mmHg, ml = 1.0 / units::ml;
    int i = 0;
    const A::Aux<T_>& c = a.c;
    for (const T_* P : {&c.P_ao, &c.P_sa, &c.P_sv, &c.P_ra, &c.P_pa, &c.P_par, &c.P_pv, &c.P_la, &c.P_lv, &c.P_rv})
      out[i++] = *P * mm;
    for (int q = A::Q_ao; q <= A::Q_pv; ++q) out[i++] = x[q] * ml;
    for (const T_* Q : {&c.Q_av, &c.Q_mv, &c.Q_tv, &c.Q_pvalve}) out[i++] = *Q * ml;
    for (int v = A::V_ao; v <= A::V_la; ++v) out[i++] = x[v] * ml;
    out[i++] = x[V_lv] * ml;
    out[i++] = x[V_rv] * ml;
    out[i++] = a.emax;
    out[i++] = a.emax * p[ESV];
    out[i++] = x[Pbar] * mm;
    out[i++] = a.b_prime;
    out[i++] = a.b_b;
    out[i++] = x[S];
    out[i++] = a.sigma;
    out[i++] = T_(0.0) + u[0];
    out[i++] = T_(0.0) + u[1];
    out[i++] = a.R_sar;
  }
};

}  // namespace cvsid::models
