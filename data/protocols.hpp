// Built-in exercise protocols as model-D input series (heart rate, workload) on a fixed grid.
//
// Every protocol is a sequence of stages with constant *targets* (HR, workload) that the body
// follows through first-order lags:
//     tau_hr dHR/dt = HR_target(t) - HR,      tau_w dw/dt = w_target(t) - w,
// started at (hr_start_bpm, workload_start) at t = 0. The lag is applied EXACTLY: the targets are
// piecewise constant (right-continuous: at a stage boundary the new target applies), so within a
// stage starting at t_k with state y_k,
//     y(t) = u_k + (y_k - u_k) exp(-(t - t_k) / tau),
// which is evaluated at every grid time t_n = n * dt_s (no numerical integration, no error
// accumulation). tau = 0 means no lag (y = target). Samples run from 0 to the total duration
// inclusive (the total must be a whole number of dt_s), so the result has total/dt_s + 1 rows.
// Between samples the engine interpolates linearly (docs/model.md model D inputs).
//
// Built-ins (all on a 1 s grid by default):
//   rest   5 min at HR 80 bpm, w 0 (constant).
//   walk   30 min at a target of HR 100 bpm, w 0.25, from rest (HR 80, w 0); lags 30 s / 20 s.
//   run    30 min at a target of HR 140 bpm, w 0.75, from rest; lags 30 s / 20 s.
//          [project choice: the thesis (Fig 4.8) records 30 min of walking and running but gives
//          no heart rate or intensity; these targets are Bruce stages 1 and 3 of the default
//          bruce protocol, i.e. the same HR-workload relation.]
//   bruce  docs/model.md's "Bruce-like test" for model D: 2 min at HR 80, w 0; four 3 min stages at HR
//          100/120/140/160 and w 0.25/0.5/0.75/1; 3 min recovery at HR 95, w 0; lags 30 s (HR)
//          and 20 s (w). 17 min, 1021 samples. Stage k of n has HR target
//          hr_rest + (hr_peak - hr_rest) k/n and workload target k/n.
// Thread-safety: pure functions.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "base/names.hpp"
#include "data/cohort.hpp"

namespace cvsid::data {
// The built-in protocols below; the name is the `--protocol` value and a study's [protocol] builtin.
enum class Protocol { rest, walk, run, bruce };
}  // namespace cvsid::data

namespace cvsid {
template <>
struct Names<data::Protocol> {
  static constexpr std::array<std::pair<data::Protocol, std::string_view>, 4> all{
      {{data::Protocol::rest, "rest"}, {data::Protocol::walk, "walk"}, {data::Protocol::run, "run"}, {data::Protocol::bruce, "bruce"}}};
};
}  // namespace cvsid

namespace cvsid::data {

struct ProtocolStage {
  double duration_s = 0.0;  // s, > 0
  double hr_bpm = 80.0;     // target heart rate, 20-250 bpm
  double workload = 0.0;    // target workload, [0,1]
};

struct StagedProtocol {
  std::string name = "custom";
  std::vector<ProtocolStage> stages;  // >= 1
  double hr_start_bpm = 80.0;         // lag state at t = 0
  double workload_start = 0.0;
  double hr_lag_s = 30.0;             // s, >= 0 (0 = no lag)
  double workload_lag_s = 20.0;       // s, >= 0
  double dt_s = 1.0;                  // s, > 0; total duration must be a multiple of it
  void validate() const;              // cvsid::InputError naming field, value and rule
};

// Samples a staged protocol with the exact lag (see above).
InputSeries make_protocol(const StagedProtocol& p);

struct RestOptions {
  double duration_s = 300.0;
  double hr_bpm = 80.0;
  double dt_s = 1.0;
  void validate() const;
};

struct SteadyExerciseOptions {
  double duration_s = 1800.0;
  double hr_rest_bpm = 80.0;  // start of the lags
  double hr_bpm = 100.0;      // target
  double workload = 0.25;     // target
  double hr_lag_s = 30.0;
  double workload_lag_s = 20.0;
  double dt_s = 1.0;
  void validate() const;
};
SteadyExerciseOptions walk_defaults();  // HR 100, w 0.25, 30 min
SteadyExerciseOptions run_defaults();   // HR 140, w 0.75, 30 min

struct BruceOptions {
  double rest_s = 120.0;           // initial rest at hr_rest_bpm, w 0
  int n_stages = 4;                // exercise stages, workload k/n
  double stage_s = 180.0;          // duration of each stage
  double recovery_s = 180.0;       // recovery at hr_recovery_bpm, w 0
  double hr_rest_bpm = 80.0;
  double hr_peak_bpm = 160.0;      // target of the last stage
  double hr_recovery_bpm = 95.0;
  double hr_lag_s = 30.0;
  double workload_lag_s = 20.0;
  double dt_s = 1.0;
  void validate() const;
  StagedProtocol staged() const;   // the stage list described above
};

InputSeries rest_protocol(const RestOptions& o = {});
InputSeries steady_exercise_protocol(const SteadyExerciseOptions& o, std::string name = "steady");
InputSeries walk_protocol();
InputSeries run_protocol();
InputSeries bruce_protocol(const BruceOptions& o = {});

// A built-in protocol with its default options.
InputSeries builtin_protocol(Protocol p);
// The protocol named "rest", "walk", "run" or "bruce" with default options; cvsid::InputError otherwise.
InputSeries protocol_by_name(std::string_view name);

}  // namespace cvsid::data
