// Per-instance outcome of a simulation. Failures are values, not exceptions, so a batch or a
// cohort never loses the other instances. Codes are stored as /batch/status and /fit/status-like
// integers (see docs/schema.md).
#pragma once
#include <string>
#include <vector>

namespace cvsid {

enum class SimStatus : int {
  Ok = 0,
  NonFinite = 1,     // a state or derivative became NaN/inf
  StepCollapse = 2,  // step size fell below the minimum / repeated error or convergence failures
  TooManySteps = 3,  // the step budget was exhausted
  SolverError = 4,   // any other integrator failure (message says which call and code)
  // 5 is the study's "invalid sample" (studies/study.hpp)
  Implausible = 6,   // a compartment pressure left the plausible band (core/model_traits.hpp)
};

struct SimOutcome {
  SimStatus status = SimStatus::Ok;
  std::string message;  // empty when Ok
  double t_reached = 0;  // last time successfully reached (s)
  long steps = 0;        // accepted steps
  std::vector<double> x_end;  // state at t_reached
  long err_test_fails = 0, conv_fails = 0, rhs_evals = 0, restarts = 0;  // integrator counters
  bool ok() const { return status == SimStatus::Ok; }
};

}  // namespace cvsid
