// The model contract as a concept the compiler checks, and compile-time facts about a model type
// that integrators need and a model may omit.
#pragma once
#include <concepts>
#include <cstdio>
#include <string>

#include "core/dual.hpp"
#include "base/limits.hpp"
#include "core/units.hpp"

namespace cvsid {

// What every integrator (core/cvodes.hpp, core/batch) compiles against. A model is an immutable
// value with
//   NX, NP, NU               states, parameters (docs/model.md order) and input channels;
//   state_scale(i)           SI per user unit of state i (atol_i = atol * state_scale(i));
//   initial_state(p, x)      docs/model.md's initial state for parameters p;
//   next_breakpoint(t, p)    the first time after t where the right-hand side is not smooth
//                            (integrators stop and restart there; +inf: none);
//   rhs<T, V>(t, t_seg, x, p, u, dx)  the pure right-hand side, T the state/parameter type
//                            (double, a SIMD pack, Dual for Jacobians and sensitivities), V the
//                            time/input type; t_seg is a time strictly inside the current smooth
//                            segment, where discrete states (timed valves) are decided.
// Optional members have their defaults below (n_roots, implausible_state).
template <class M>
concept Model = requires(const M& m, double t, const double* x, const double* p, const double* u, double* dx,
                         const Dual<double>* xd, const Dual<double>* pd, Dual<double>* dxd) {
  { M::NX } -> std::convertible_to<int>;
  { M::NP } -> std::convertible_to<int>;
  { M::NU } -> std::convertible_to<int>;
  { M::state_scale(0) } -> std::convertible_to<double>;
  m.initial_state(p, dx);
  { m.next_breakpoint(t, p) } -> std::convertible_to<double>;
  m.template rhs<double, double>(t, t, x, p, u, dx);
  m.template rhs<Dual<double>, double>(t, t, xd, pd, u, dxd);
};

// Number of root functions a model declares (M::NG), 0 if it declares none. A model with
// NG > 0 provides roots(t, x, p, u, g): g's zeros are the right-hand side's kinks (a diode
// valve's dP = 0, ...). Integrators locate them and restart there (CVODES: CVodeRootInit;
// the batch integrator: per lane, on its dense output).
template <class M>
constexpr int n_roots() {
  if constexpr (requires { M::NG; }) return M::NG; else return 0;
}

// The plausibility rule of base/limits.hpp, the same for every integrator: for a model whose
// first eight states are model A's compartment volumes (V_ao..V_la, SI) with elastances
// K_Sao..K_Pla, a message naming the first compartment whose pressure K V leaves the plausible
// band; "" when all are inside it (or the model has no such compartments). Integrators call it
// after each accepted step and end the instance with SimStatus::Implausible.
template <class M>
std::string implausible_state(const double* x, const double* p) {
  if constexpr (requires { M::K_Sao; M::K_Sar; M::K_Svn; M::K_Sra; M::K_PAR; M::K_Par; M::K_Pvn; M::K_Pla; }) {
    const int K[8] = {M::K_Sao, M::K_Sar, M::K_Svn, M::K_Sra, M::K_PAR, M::K_Par, M::K_Pvn, M::K_Pla};
    for (int i = 0; i < 8; ++i) {
      const double P = p[K[i]] * x[i] / units::mmHg;
      if (!(P >= limits::kPressureMinMmHg && P <= limits::kPressureMaxMmHg)) {
        char b[160];
        std::snprintf(b, sizeof b, "implausible state: pressure of %s = %.4g mmHg is outside %g..%g mmHg",
                      M::state_names()[i], P, limits::kPressureMinMmHg, limits::kPressureMaxMmHg);
        return b;
      }
    }
  }
  return {};
}

}  // namespace cvsid
