// Compile-time facts about a model type that integrators need and a model may omit.
// The model concept itself is described in core/models/open_loop.hpp.
#pragma once

namespace cvsid {

// Number of root functions a model declares (M::NG), 0 if it declares none. A model with
// NG > 0 provides roots(t, x, p, u, g): g's zeros are the right-hand side's kinks (a diode
// valve's dP = 0, ...). Integrators locate them and restart there (CVODES: CVodeRootInit;
// the batch integrator: per lane, on its dense output).
template <class M>
constexpr int n_roots() {
  if constexpr (requires { M::NG; }) return M::NG; else return 0;
}

}  // namespace cvsid
