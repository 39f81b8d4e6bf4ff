// The accuracy settings every integrator takes — CVODES (core/cvodes.hpp CvodesOptions) and
// RODAS4 on SIMD lanes (core/batch/rosenbrock.hpp BatchOptions) both extend this struct — so a
// command-line flag or a config key maps onto either integrator in one place.
#pragma once

namespace cvsid {

struct Tolerances {
  double rtol = 1e-6;        // relative tolerance
  double atol = 1e-6;        // absolute tolerance in user units (ml, ml/s, ...): atol * state_scale(i)
  double h_max = 0.0;        // largest step (s); 0 = no limit
  long max_steps = 5000000;  // accepted-step budget of one instance
};

}  // namespace cvsid
