// Per-instance outcome of a simulation. Failures are values, not exceptions, so a batch or a
// cohort never loses the other instances. Codes are stored as /batch/status and /fit/status-like
// integers (see docs/schema.md).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace cvsid {

enum class SimStatus : int {
  Ok = 0,
  NonFinite = 1,     // a state or derivative became NaN/inf
  StepCollapse = 2,  // step size fell below the minimum / repeated error or convergence failures
  TooManySteps = 3,  // the step budget was exhausted
  SolverError = 4,   // any other integrator failure (message says which call and code)
  // 5 is RowStatus::Invalid (a study row that was not simulated)
  Implausible = 6,   // a compartment pressure left the plausible band (core/model_traits.hpp)
};

// A study row's status (/study/status): the sample's SimStatus code, or one of two codes of
// its own: not computed yet (only in files of an interrupted run), or not simulated because a
// sampled parameter breaks its docs/model.md rule.
enum class RowStatus : std::int64_t {
  NotRun = -1,
  Ok = 0,
  NonFinite = 1,
  StepCollapse = 2,
  TooManySteps = 3,
  SolverError = 4,
  Invalid = 5,
  Implausible = 6,
};
constexpr RowStatus row_status(SimStatus s) { return static_cast<RowStatus>(static_cast<std::int64_t>(s)); }
static_assert(row_status(SimStatus::Implausible) == RowStatus::Implausible && row_status(SimStatus::SolverError) == RowStatus::SolverError);
constexpr bool computed(RowStatus s) { return s != RowStatus::NotRun; }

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
