// Model B — forward baroreflex (docs/model.md "Model B"; thesis 4.2.1–4.2.2, Fig 4.5/4.6, Table 4.1).
//
// Recorded blood pressure drives the reflex open loop: MAP(t) -> S-curve B' -> baroreceptor
// (K1, T1) -> B_b -> CVCC (G_h G_n) -> N -> sympathetic lag (T2) -> S -> effector
// Emax = L1 D0 - K2 S -> ESP = Emax ESV. The pieces are core/models/baroreflex_parts.hpp.
// State (2, dimensionless): x1 (baroreceptor lag), S (sympathetic activity).
// Input (NU = 1): u[0] = MAP(t) in mmHg, piecewise linear through the readings'
// MAP_k = DBP_k + (SBP_k - DBP_k)/3 and held constant outside the record (map_signal()).
// Parameters: docs/model.md's names and units (mmHg, s, mmHg/ml, ml).
// Initial state: the steady state at MAP(t_0): x1 = B'_0, S = G_h G_n (K1 - 1) B'_0.
// The RHS is smooth except at the input's knots (the reading times): next_breakpoint()
// returns them so the integrator never steps across a kink of MAP(t).
//
// Thread-safety: a Baroreflex value is immutable after construction; rhs() is pure.
#pragma once
#include <cmath>
#include <span>
#include <string_view>
#include <vector>

#include "core/cvodes.hpp"
#include "core/inputs.hpp"
#include "core/models/baroreflex_parts.hpp"
#include "core/params.hpp"
#include "core/simulate.hpp"
#include "core/vocabulary.hpp"

namespace cvsid::batch {
struct BatchOptions;
}

namespace cvsid::models {

struct Baroreflex {
  static constexpr std::string_view name = to_string(ModelKind::Baroreflex);

  enum X : int { x1, S, NX };
  enum P : int { P_mid, k_s, K1, T1, G_h, G_n, K2, T2, D0, L1, ESV, NP };
  static constexpr int NU = 1;  // u[0] = MAP (mmHg)

  // The record's MAP signal fixes the initial steady state (MAP at its first sample) and the
  // breakpoints (its sample times). `map` must be non-empty (map_signal() guarantees it).
  explicit Baroreflex(const PiecewiseLinear& map);

  double map0 = 0;            // mmHg: MAP(t_0)
  std::vector<double> knots;  // s: sample times of MAP(t), strictly increasing

  static std::span<const ParamInfo> params();
  static std::span<const char* const> state_names();  // "x1", "S"
  static double state_scale(int /*i*/) { return 1.0; }  // states are dimensionless

  template <class T_> void initial_state(const T_* p, T_* x) const {
    const T_ b0 = baro::s_curve(map0, p[P_mid], p[k_s]);
    x[x1] = b0;
    // N at the initial state itself (= G_h G_n (K1 - 1) B'_0), so dS/dt(t_0) is exactly 0.
    x[S] = p[G_h] * p[G_n] * baro::baroreceptor_out(p[K1], b0, b0);
  }

  // First knot of MAP(t) strictly after t, or +inf.
  double next_breakpoint(double t, const double* p) const;

  template <class T_> struct Aux {
    T_ b_prime, b_b, N, emax;  // B', B_b, N (dimensionless); Emax (mmHg/ml)
  };
  template <class T_, class V> static Aux<T_> aux(const T_* x, const T_* p, const V* u) {
    Aux<T_> a;
    a.b_prime = baro::s_curve(u[0], p[P_mid], p[k_s]);
    a.b_b = baro::baroreceptor_out(p[K1], a.b_prime, x[x1]);
    a.N = p[G_h] * p[G_n] * a.b_b;  // CVCC
    a.emax = baro::emax_of(p[L1], p[D0], p[K2] * x[S]);
    return a;
  }

  // dx/dt (1/s). Pure: no I/O, allocation or globals.
  template <class T_, class V>
  void rhs(const V& /*t*/, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* dx) const {
    const Aux<T_> a = aux(x, p, u);
    dx[x1] = baro::baroreceptor_dx1(p[T1], a.b_prime, x[x1]);
    dx[S] = baro::sympathetic_dS(p[T2], a.N, x[S]);
  }

  // Observables (docs/model.md names): map (mmHg), b_prime, b_b, s (dimensionless), emax (mmHg/ml),
  // esp = Emax ESV (mmHg).
  static std::span<const char* const> observable_names();
  template <class T_, class V>
  void observables(const V& /*t*/, const V& /*t_seg*/, const T_* x, const T_* p, const V* u, T_* out) const {
    const Aux<T_> a = aux(x, p, u);
    out[0] = T_(u[0]);
    out[1] = a.b_prime;
    out[2] = a.b_b;
    out[3] = x[S];
    out[4] = a.emax;
    out[5] = a.emax * p[ESV];
  }
};

// MAP_k = DBP_k + (SBP_k - DBP_k)/3 (mmHg) at times t_k (s) as a piecewise-linear signal.
// Throws InputError unless the three spans have the same length n >= 1, the times are finite
// and strictly increasing and the pressures finite.
PiecewiseLinear map_signal(std::span<const double> time_s, std::span<const double> sbp_mmHg,
                           std::span<const double> dbp_mmHg);

// Integrates model B over the record [map.t.front(), map.t.back()] from the initial steady
// state and samples states and observables every sample_dt s from t_0 (the grid
// t_0 + k sample_dt <= t_last). Needs at least two samples in `map` (InputError otherwise);
// `p` has Baroreflex::NP values in docs/model.md units. Numerical failure is reported in
// result.outcome (the samples up to the failure are kept), never thrown.
SimulationResult simulate_baroreflex(const std::vector<double>& p, const PiecewiseLinear& map,
                                     const CvodesOptions& opt, double sample_dt = 1.0);
// The same on the batch integrator (RODAS4 on one SIMD lane, core/batch/solo.hpp).
SimulationResult simulate_baroreflex(const std::vector<double>& p, const PiecewiseLinear& map,
                                     const batch::BatchOptions& opt, double sample_dt = 1.0);

}  // namespace cvsid::models
