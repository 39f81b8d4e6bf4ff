// One simulation of one instance, as the `simulate` command runs it: a transient, an optional
// periodic-steady-state search, a recorded window sampled on a uniform grid, and beat-wise
// readings. Generic over the model; integrator: core/cvodes.hpp.
#pragma once
#include <algorithm>
#include <atomic>
#include <cmath>
#include <string>
#include <vector>

#include "core/cvodes.hpp"
#include "core/readings.hpp"

namespace cvsid {

struct SimulationSpec {
  double t_end = 30.0;         // s: end of the run (with steady_tol > 0: the latest end)
  double steady_tol = 0.0;     // > 0: stop at the periodic steady state (SteadyState observer)
  double record_span = 2.25;   // s: the sampled window is the last record_span seconds (<= 0: all)
  double sample_dt = 1e-3;     // s: grid of the sampled window
  std::vector<std::string> reading_sites{"ao", "sa"};
  std::vector<double> reading_times;  // empty: every beat end (models with a fixed period)
  // Set: simulate() throws Cancelled within a step of *cancel becoming true (CancelCheck).
  const std::atomic<bool>* cancel = nullptr;
  void validate() const;
  // Bytes of the result before it is computed, for --max-output: the sampled window (time,
  // nx states, nobs observables per sample) and the beat-wise readings (6 series per site;
  // every `period` seconds when reading_times is empty).
  double estimated_bytes(std::size_t nx, std::size_t nobs, double period) const {
    const double window = record_span > 0 ? std::min(record_span, t_end) : t_end;
    const double samples = window / sample_dt + 2;
    const double readings = reading_times.empty() ? t_end / period + 1 : static_cast<double>(reading_times.size());
    return 8.0 * (samples * static_cast<double>(1 + nx + nobs) +
                  readings * 6.0 * static_cast<double>(reading_sites.size()));
  }
};

struct SimulationResult {
  SimOutcome outcome;
  bool steady = false;               // steady_tol > 0 and reached
  double steady_change = NAN;        // last beat-to-beat change (mmHg, ml/s)
  int beats = 0;                     // beats simulated (fixed-period models)
  std::vector<double> time;          // sampled window (T)
  std::vector<double> states;        // (T, NX) SI
  std::vector<double> obs;           // (T, n_obs)
  std::vector<std::string> state_names, obs_names;
  std::vector<double> reading_time;  // (R)
  std::vector<ReadingSeries> readings;
  BeatFlows flows;                   // model D: SV, CO, SVR per reading (R); empty otherwise
};

// Integrator: Cvodes<M> by default; any type with Cvodes' constructor (model, params, inputs,
// options), initial_state() and run(t0, x0, t_end, observers) works, e.g. batch::Solo<M>
// (core/batch/solo.hpp): simulate<M, batch::Solo<M>>(model, p, inputs, batch_options, spec).
template <class M, class Integrator = Cvodes<M>, class Options = CvodesOptions>
SimulationResult simulate(const M& model, const std::vector<double>& p, const InputSignals* inputs,
                          const Options& opt, const SimulationSpec& spec) {
  spec.validate();
  SimulationResult res;
  for (auto n : M::state_names()) res.state_names.push_back(n);
  for (auto n : M::observable_names()) res.obs_names.push_back(n);
  Integrator cv(model, p, inputs, opt);
  std::vector<double> x = cv.initial_state();
  double u0[M::NU > 0 ? M::NU : 1] = {};
  if constexpr (M::NU > 0) inputs->eval(0.0, u0);
  const double T = M::beat_period(0.0, p.data(), u0);
  auto beat_ends = [&](double a, double b) {
    std::vector<double> v;
    for (long k = std::lround(std::ceil(a / T - 1e-9)) + 1; k * T <= b * (1 + 1e-12); ++k) v.push_back(k * T);
    return v;
  };
  // The pressure sites, then (model D) the beat-flow series, read in one pass.
  const size_t n_sites = spec.reading_sites.size();
  std::vector<std::string> sites = spec.reading_sites;
  if (has_beat_flows<M>()) sites.insert(sites.end(), kBeatFlowSeries.begin(), kBeatFlowSeries.end());
  auto append = [&](const BeatReadings<M>& br, size_t count) {
    if (res.readings.empty())
      for (size_t si = 0; si < n_sites; ++si) res.readings.push_back(ReadingSeries{br.series()[si].site, {}, {}, {}, {}, {}, {}});
    const auto& ser = br.series();
    for (size_t k = 0; k < count; ++k) {
      res.reading_time.push_back(br.times()[k]);
      for (size_t si = 0; si < n_sites; ++si) {
        res.readings[si].sbp.push_back(ser[si].sbp[k]);
        res.readings[si].dbp.push_back(ser[si].dbp[k]);
        res.readings[si].map.push_back(ser[si].map[k]);
      }
      if (ser.size() > n_sites) {
        double u[M::NU > 0 ? M::NU : 1] = {};
        if constexpr (M::NU > 0) inputs->eval(br.times()[k], u);
        res.flows.push(ser[n_sites].map[k], ser[n_sites + 1].map[k], ser[n_sites + 2].map[k],
                       M::beat_period(br.times()[k], p.data(), u));
      }
    }
  };
  auto completed = [](const BeatReadings<M>& br) {
    size_t n = 0;
    while (n < br.times().size() && !std::isnan(br.series().front().sbp[n])) ++n;
    return n;
  };
  double t0 = 0.0, t_end = spec.t_end;
  CancelCheck cancel(spec.cancel);  // stateless: one for both runs
  if (spec.steady_tol > 0) {
    SteadyState<M> ss(model, p, 0.0, spec.steady_tol);
    BeatReadings<M> br(model, p, inputs, beat_ends(0.0, spec.t_end), sites, 0.0);
    Observer* obs[] = {&ss, &br, &cancel};
    res.outcome = cv.run(0.0, x, spec.t_end, obs);
    cancel.throw_if_set();
    append(br, completed(br));
    res.steady = ss.steady;
    res.steady_change = ss.change;
    if (!res.outcome.ok()) return res;
    t0 = res.outcome.t_reached;
    x = res.outcome.x_end;
    t_end = t0 + (spec.record_span > 0 ? spec.record_span : T);
  }
  const double rec_from = spec.record_span > 0 ? std::max(t0, t_end - spec.record_span) : t0;
  Sampler<M> sampler(model, p, inputs, rec_from, t_end, spec.sample_dt);
  std::vector<double> rtimes = spec.reading_times.empty() ? beat_ends(t0, t_end) : spec.reading_times;
  BeatReadings<M> br(model, p, inputs, rtimes, sites, t0);
  Observer* obs[] = {&sampler, &br, &cancel};
  SimOutcome o2 = cv.run(t0, x, t_end, obs);
  cancel.throw_if_set();
  o2.steps += res.outcome.steps;
  res.outcome = o2;
  append(br, completed(br));
  res.time = std::move(sampler.time);
  res.states = std::move(sampler.states);
  res.obs = std::move(sampler.obs);
  res.beats = static_cast<int>(std::floor(res.outcome.t_reached / T + 1e-9));
  return res;
}

// A run over [t0, t_end] from the model's initial state, sampled every sample_dt (no beats):
// models B and C, whose outputs are signals rather than beat-wise readings. Integrator and
// Options as for simulate(); cancel as SimulationSpec::cancel.
template <class M, class Integrator = Cvodes<M>, class Options = CvodesOptions>
SimulationResult simulate_sampled(const M& model, const std::vector<double>& p, const InputSignals* inputs,
                                  const Options& opt, double t0, double t_end, double sample_dt,
                                  const std::atomic<bool>* cancel = nullptr) {
  SimulationResult res;
  for (auto n : M::state_names()) res.state_names.push_back(n);
  for (auto n : M::observable_names()) res.obs_names.push_back(n);
  Integrator cv(model, p, inputs, opt);
  Sampler<M> sampler(model, p, inputs, t0, t_end, sample_dt);
  CancelCheck check(cancel);
  Observer* obs[] = {&sampler, &check};
  res.outcome = cv.run(t0, cv.initial_state(), t_end, obs);
  check.throw_if_set();
  res.time = std::move(sampler.time);
  res.states = std::move(sampler.states);
  res.obs = std::move(sampler.obs);
  return res;
}

}  // namespace cvsid
