// Controller-gain tuning study for model C (docs/model.md "Model C"; `cvsid tune`).
//
// Question it answers: which controller gain alpha (and stiffness K_c, or any other model C
// parameter) makes the arterial pressure follow a reference — e.g. the thesis' TMT MAP —
// within a tracking error, without the LV actuator pressure or the step overshoot exceeding
// their bounds, and with a stable closed loop (Eq 4.1 poles).
//
// Per candidate parameter vector it computes (metric_names(), in this order):
//   rms_error_mmHg      RMS of P_sa - P_ref on the sampled grid of the reference run
//   max_error_mmHg      max |P_sa - P_ref| on that grid
//   steady_state_error  1 - y(T)/1 mmHg for a unit step of P_ref from rest (dimensionless;
//                       Eq 4.1 predicts 1 - G(0) = (1 + K_p/K_r) / (alpha + 1 + K_p/K_r))
//   overshoot_pct       100 max(0, max y - y(T)) / y(T) of that step
//   peak_u_mmHg         max of the actuator pressure u on the reference run
//   settling_time_s     2% settling time of the step: from the step to the last sample with
//                       |y - y(T)| > 0.02 |y(T)|
// where the step runs for T = step_duration_s (default 25 time constants of the slowest closed-
// loop pole, within [1, 3600] s) sampled at T / step_samples. Unstable candidates (a pole with
// Re >= 0) are not simulated: their metrics are NaN. A failed simulation gives NaN metrics and
// a status (core/status.hpp codes) with a message.
//
// Config (TOML, toml++; every key is checked, unknown keys are rejected; errors are InputError
// "<file>:<line>: <key>: <rule>"):
//   [reference]  file = "REF.csv"    (required; relative to the config; time_s,p_ref_mmHg, or
//                                     time_s,sbp_mmHg,dbp_mmHg and then P_ref = MAP)
//   [simulation] integrator = "cvodes" | "batch", duration_s (default: the reference's span),
//                sample_every_s = 1, rtol = 1e-8,
//                atol = 1e-8 (ml; atol_ml: deprecated spelling), step_duration_s (default: see above), step_samples = 20000
//   [params]     NAME = VALUE       fixed model C parameters (defaults: docs/model.md)
//   [grid]       NAME = [v, ...] | {from, to, count, scale = "linear"|"log"}   Cartesian product;
//                axes ordered as the model's parameter table (alpha, R_c, K_c, I_c, I_p, ...)
//   [optimize]   minimize = "alpha" (a free parameter) | a metric name;  xtol_rel = 1e-6,
//                max_evaluations = 400, active_tol = 1e-3, min_decay_rate_per_s = 0
//     [optimize.free]         NAME = {lower, upper, start (default mid), scale}
//     [optimize.constraints]  METRIC = BOUND       (metric <= bound)
// The optimisation is NLopt COBYLA (derivative-free, inequality constraints) on the free
// parameters mapped to [0, 1] (linearly or logarithmically); stability (every pole's real part
// <= -min_decay_rate_per_s) is always a constraint. A constraint is reported active when its
// value is within active_tol (relative to max(|bound|, 1e-12)) of its bound.
//
// Thread-safety: run_tune evaluates grid points in parallel (OpenMP, `threads`); each point
// owns its integrator. Results do not depend on the thread count.
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/inputs.hpp"
#include "core/status.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"
#include "data/cohort.hpp"

namespace cvsid::studies {

// Reference pressure of model C from a CSV file (data/ readers and their validation): either
// time_s,p_ref_mmHg, or BP readings time_s,sbp_mmHg,dbp_mmHg and then P_ref = MAP =
// DBP + (SBP - DBP)/3. InputError "<file>:<line>: <rule>" otherwise.
data::PrefSeries read_reference(const std::filesystem::path& path);
inline PiecewiseLinear as_signal(const data::PrefSeries& s) { return {s.time_s, s.p_ref_mmHg}; }
// End time of a model C run over `ref` from its first sample (the rule of `simulate --model
// controller --duration` and of [simulation] duration_s, as for model D's inputs): duration_s
// (s; <= 0: not given) defaults to the reference's span. A reference of one sample is a constant
// set-point, held for the whole run, and needs a duration; a longer reference must cover the run,
// so a duration past its last sample is an InputError "<option>=<v>: ..." (holding its last value
// would track a reference nobody gave).
double reference_end(const data::PrefSeries& ref, double duration_s, const std::string& option);

std::span<const char* const> metric_names();

struct GridAxis {
  std::string name;  // model C parameter
  int index = 0;     // into the model's parameter array
  std::vector<double> values;
};
struct FreeParam {
  std::string name;
  int index = 0;
  double lower = 0, upper = 0, start = 0;
  bool log_scale = false;
};
struct Constraint {
  std::string metric;  // a metric name; metric <= bound
  int index = 0;       // into metric_names()
  double bound = 0;
};

struct TuneConfig {
  std::string source;             // config file as given (for messages)
  std::string reference_file;     // resolved path of the reference
  data::PrefSeries reference;
  std::vector<double> params;     // model C parameters: defaults + [params]
  double duration_s = 0;          // s, from the first reference sample (resolved)
  double sample_every_s = 1.0;    // s
  Integrator integrator = Integrator::cvodes;  // [simulation] integrator: cvodes (BDF) | batch (RODAS4)
  Tolerances tol{1e-8, 1e-8};    // [simulation] rtol, atol (ml)
  double step_duration_s = std::numeric_limits<double>::quiet_NaN();  // NaN: automatic
  int step_samples = 20000;
  std::vector<GridAxis> grid;     // empty: no grid
  bool optimize = false;
  std::string minimize;           // a free parameter's name or a metric name
  std::vector<FreeParam> free;
  std::vector<Constraint> constraints;
  double xtol_rel = 1e-6, active_tol = 1e-3, min_decay_rate_per_s = 0;
  int max_evaluations = 400;
  std::string resolved;           // the resolved configuration as TOML (every key, defaults too)
};

// InputError naming file, line, key and rule. Relative reference paths resolve against the
// config's directory (parse_tune_config: against base_dir).
TuneConfig read_tune_config(const std::filesystem::path& path);
TuneConfig parse_tune_config(std::string_view text, const std::string& source, const std::filesystem::path& base_dir);

// Metrics of one parameter vector (see above). traces: keep the reference run's samples.
struct Evaluation {
  std::vector<double> metrics;  // metric_names() order; NaN when unstable or failed
  bool stable = false;
  double max_pole_real = 0;     // 1/s
  SimStatus status = SimStatus::Ok;
  std::string message;
  std::vector<double> time_s, p_ref, p_sa, u;  // reference run (traces only)
};
Evaluation evaluate(const TuneConfig& c, const std::vector<double>& p, bool traces = false);

struct TuneOptimum {
  std::vector<std::string> param_names;  // free parameters
  std::vector<double> param_values;
  std::vector<double> params;            // all model C parameters at the optimum
  std::string minimize;
  double objective = 0;
  std::vector<double> metrics;           // metric_names() order
  // Constraints: the [optimize.constraints] metrics, the stability constraint
  // ("max_pole_real_per_s" <= -min_decay_rate_per_s) and each free parameter's bounds
  // ("<name>:lower" >=, "<name>:upper" <=).
  std::vector<std::string> constraint_names, constraint_sense;  // sense "<=" or ">="
  std::vector<double> constraint_bounds, constraint_values;
  std::vector<std::int64_t> active;      // 1: within active_tol of its bound
  bool feasible = false, stable = false;
  double max_pole_real = 0;
  std::string result;                    // NLopt termination (e.g. "XTOL_REACHED") or failure
  int evaluations = 0;
  std::vector<double> time_s, p_ref, p_sa, u;  // tracking at the optimum
};

struct TuneResult {
  std::vector<std::string> param_names;        // grid axes (P)
  std::vector<double> grid;                    // (M, P)
  std::vector<std::string> metric_names;       // (Q)
  std::vector<double> metrics;                 // (M, Q)
  std::vector<std::int64_t> stable, status;    // (M)
  std::vector<double> max_pole_real;           // (M) 1/s
  std::vector<std::string> message;            // (M)
  std::optional<TuneOptimum> optimum;
  std::string reference_file;
};

// Runs the grid (in parallel) and the optimisation. progress gets one-line messages (may be
// called from any thread, never concurrently).
TuneResult run_tune(const TuneConfig& c, int threads, const std::function<void(const std::string&)>& progress = {});

}  // namespace cvsid::studies
