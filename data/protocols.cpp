#include "data/protocols.hpp"

#include <cmath>
#include <optional>
#include <stdexcept>

#include "base/error.hpp"
#include "data/csv.hpp"

namespace cvsid::data {

namespace {

[[noreturn]] void bad(std::string_view who, std::string_view field, double v, std::string_view rule) {
  throw InputError(std::string(who) + ": " + std::string(field) + "=" +
                   shortest(v) + " " + std::string(rule));
}

void check_positive(std::string_view who, std::string_view field, double v) {
  if (!(std::isfinite(v) && v > 0.0)) bad(who, field, v, "must be finite and > 0");
}
void check_lag(std::string_view who, std::string_view field, double v) {
  if (!(std::isfinite(v) && v >= 0.0)) bad(who, field, v, "must be finite and >= 0 s");
}
void check_hr(std::string_view who, std::string_view field, double v) {
  if (!(v >= 20.0 && v <= 250.0)) bad(who, field, v, "must be within 20-250 bpm");
}
void check_w(std::string_view who, std::string_view field, double v) {
  if (!(v >= 0.0 && v <= 1.0)) bad(who, field, v, "must be within [0,1]");
}

// Number of dt steps in `total`, requiring an (almost) exact multiple so the last sample lands
// on the end of the protocol.
long steps_of(std::string_view who, double total, double dt) {
  const double n = total / dt;
  const double r = std::round(n);
  if (std::abs(n - r) > 1e-9 * std::max(1.0, r)) {
    bad(who, "total duration", total, "must be a whole number of dt_s=" + shortest(dt));
  }
  if (r > 1e8) bad(who, "total duration", total, "gives more than 1e8 samples");
  return static_cast<long>(r);
}

// Exact response of tau y' = u - y over `dt` from y with constant target u.
double lag_step(double y, double u, double dt, double tau) {
  if (tau == 0.0) return u;
  return u + (y - u) * std::exp(-dt / tau);
}

}  // namespace

void StagedProtocol::validate() const {
  const std::string who = "StagedProtocol '" + name + "'";
  if (stages.empty()) throw InputError(who + ": stages must not be empty");
  for (std::size_t k = 0; k < stages.size(); ++k) {
    const std::string f = "stages[" + std::to_string(k) + "].";
    check_positive(who, f + "duration_s", stages[k].duration_s);
    check_hr(who, f + "hr_bpm", stages[k].hr_bpm);
    check_w(who, f + "workload", stages[k].workload);
  }
  check_hr(who, "hr_start_bpm", hr_start_bpm);
  check_w(who, "workload_start", workload_start);
  check_lag(who, "hr_lag_s", hr_lag_s);
  check_lag(who, "workload_lag_s", workload_lag_s);
  check_positive(who, "dt_s", dt_s);
  double total = 0.0;
  for (const auto& s : stages) total += s.duration_s;
  steps_of(who, total, dt_s);
}

InputSeries make_protocol(const StagedProtocol& p) {
  p.validate();
  double total = 0.0;
  for (const auto& s : p.stages) total += s.duration_s;
  const long n = steps_of(p.name, total, p.dt_s);

  InputSeries out;
  out.source = "protocol " + p.name;
  out.time_s.resize(n + 1);
  out.hr_bpm.resize(n + 1);
  out.workload.resize(n + 1);

  // State at the start of the current stage; each sample is evaluated from the stage start in
  // closed form, so rounding does not accumulate across the thousand samples of a stage.
  std::size_t k = 0;
  double t_k = 0.0, hr_k = p.hr_start_bpm, w_k = p.workload_start;
  double t_next = p.stages[0].duration_s;
  for (long i = 0; i <= n; ++i) {
    const double t = (i == n) ? total : static_cast<double>(i) * p.dt_s;
    // Advance to the stage containing t (right-continuous targets; t == total stays in the last).
    while (k + 1 < p.stages.size() && t >= t_next) {
      const auto& s = p.stages[k];
      hr_k = lag_step(hr_k, s.hr_bpm, t_next - t_k, p.hr_lag_s);
      w_k = lag_step(w_k, s.workload, t_next - t_k, p.workload_lag_s);
      t_k = t_next;
      ++k;
      t_next = t_k + p.stages[k].duration_s;
    }
    const auto& s = p.stages[k];
    out.time_s[i] = t;
    out.hr_bpm[i] = lag_step(hr_k, s.hr_bpm, t - t_k, p.hr_lag_s);
    out.workload[i] = lag_step(w_k, s.workload, t - t_k, p.workload_lag_s);
  }
  return out;
}

void RestOptions::validate() const {
  check_positive("RestOptions", "duration_s", duration_s);
  check_hr("RestOptions", "hr_bpm", hr_bpm);
  check_positive("RestOptions", "dt_s", dt_s);
}

void SteadyExerciseOptions::validate() const {
  const char* who = "SteadyExerciseOptions";
  check_positive(who, "duration_s", duration_s);
  check_hr(who, "hr_rest_bpm", hr_rest_bpm);
  check_hr(who, "hr_bpm", hr_bpm);
  check_w(who, "workload", workload);
  check_lag(who, "hr_lag_s", hr_lag_s);
  check_lag(who, "workload_lag_s", workload_lag_s);
  check_positive(who, "dt_s", dt_s);
}

SteadyExerciseOptions walk_defaults() { return {}; }

SteadyExerciseOptions run_defaults() {
  SteadyExerciseOptions o;
  o.hr_bpm = 140.0;
  o.workload = 0.75;
  return o;
}

void BruceOptions::validate() const {
  const char* who = "BruceOptions";
  check_positive(who, "rest_s", rest_s);
  if (n_stages < 1 || n_stages > 100) bad(who, "n_stages", n_stages, "must be within 1-100");
  check_positive(who, "stage_s", stage_s);
  check_positive(who, "recovery_s", recovery_s);
  check_hr(who, "hr_rest_bpm", hr_rest_bpm);
  check_hr(who, "hr_peak_bpm", hr_peak_bpm);
  check_hr(who, "hr_recovery_bpm", hr_recovery_bpm);
  check_lag(who, "hr_lag_s", hr_lag_s);
  check_lag(who, "workload_lag_s", workload_lag_s);
  check_positive(who, "dt_s", dt_s);
}

StagedProtocol BruceOptions::staged() const {
  validate();
  StagedProtocol p;
  p.name = "bruce";
  p.stages.push_back({rest_s, hr_rest_bpm, 0.0});
  for (int k = 1; k <= n_stages; ++k) {
    const double f = static_cast<double>(k) / n_stages;
    p.stages.push_back({stage_s, hr_rest_bpm + (hr_peak_bpm - hr_rest_bpm) * f, f});
  }
  p.stages.push_back({recovery_s, hr_recovery_bpm, 0.0});
  p.hr_start_bpm = hr_rest_bpm;
  p.workload_start = 0.0;
  p.hr_lag_s = hr_lag_s;
  p.workload_lag_s = workload_lag_s;
  p.dt_s = dt_s;
  return p;
}

InputSeries rest_protocol(const RestOptions& o) {
  o.validate();
  StagedProtocol p;
  p.name = "rest";
  p.stages = {{o.duration_s, o.hr_bpm, 0.0}};
  p.hr_start_bpm = o.hr_bpm;
  p.dt_s = o.dt_s;
  return make_protocol(p);
}

InputSeries steady_exercise_protocol(const SteadyExerciseOptions& o, std::string name) {
  o.validate();
  StagedProtocol p;
  p.name = std::move(name);
  p.stages = {{o.duration_s, o.hr_bpm, o.workload}};
  p.hr_start_bpm = o.hr_rest_bpm;
  p.workload_start = 0.0;
  p.hr_lag_s = o.hr_lag_s;
  p.workload_lag_s = o.workload_lag_s;
  p.dt_s = o.dt_s;
  return make_protocol(p);
}

InputSeries walk_protocol() { return steady_exercise_protocol(walk_defaults(), std::string(to_string(Protocol::walk))); }
InputSeries run_protocol() { return steady_exercise_protocol(run_defaults(), std::string(to_string(Protocol::run))); }
InputSeries bruce_protocol(const BruceOptions& o) { return make_protocol(o.staged()); }

InputSeries builtin_protocol(Protocol p) {
  switch (p) {
    case Protocol::rest: return rest_protocol();
    case Protocol::walk: return walk_protocol();
    case Protocol::run: return run_protocol();
    case Protocol::bruce: return bruce_protocol();
  }
  return {};  // unreachable for a value of Protocol
}

InputSeries protocol_by_name(std::string_view name) {
  if (const std::optional<Protocol> p = from_string<Protocol>(name)) return builtin_protocol(*p);
  std::string list;  // "rest, walk, run or bruce"
  const auto& all = Names<Protocol>::all;
  for (std::size_t i = 0; i < all.size(); ++i) list += (i == 0 ? "" : i + 1 < all.size() ? ", " : " or ") + std::string(all[i].second);
  throw InputError("unknown protocol '" + std::string(name) + "' (expected " + list + ")");
}

}  // namespace cvsid::data
