// Envelope following on the fit kernel: integrate the heartbeats that matter, step over the
// rest along the slow envelope.
//
// Model D's circulation repeats itself beat after beat while only the slow states move (the
// reflex's x1 and S, the sensed pressure Pbar; time constants of seconds to tens of seconds).
// The method of circuit simulators for a fast periodic cycle under a slow envelope (envelope
// following: L. Petzold, "An efficient numerical method for highly oscillatory ordinary
// differential equations", SIAM J. Numer. Anal. 18, 1981; K. Kundert, J. White,
// A. Sangiovanni-Vincentelli, "An envelope-following method for the efficient transient
// simulation of switching power and filter circuits", ICCAD 1988) applied to the beat map:
//
//   - Sections: the times t_n where the cardiac phase is n + theta (theta = section_phase, late
//     diastole, where no valve switches and no systole starts). The phase is the integral of
//     HR/60 (model D: dphi/dt = u[0] / 60 with HR the first input), so the sections depend on
//     the inputs only and are the same in every lane: the lanes' differences stay derivatives.
//   - The beat map F: x(t_n) -> x(t_{n+1}) is evaluated EXACTLY by the fit kernel (GroupRodas,
//     every lane, observers attached). After `exact_beats` exact beats the last three sections
//     give the per-beat change d = x_n - x_{n-1} and the second difference s = d - (x_{n-1} -
//     x_{n-2}). Extrapolating x_{n+m} = x_n + m d errs by about m^2 / 2 |s| (the quadratic term
//     left out), so m is the largest with m^2 / 2 |s_i| <= tol * scale_i in every state i and
//     every lane (scale_i: the state's user unit, ml, ml/s, mmHg), and with m^2 / 2 |s_R| <= tol
//     in the beat's readings R (SBP, DBP, MAP at the site, mmHg). Every lane takes the same m.
//   - No jump crosses an input kink (a stage change: a knot where an input's slope changes by
//     more than kKinkFraction of the input's range per second) or comes within exact_beats + 1
//     beats of the end; the estimate is not taken from beats that straddle a kink. After a jump,
//     exact beats resume; a transient (a kink, or the jump's own error relaxing) shows as a large
//     s and keeps the beats exact until it has passed.
//   - Readings: a reading whose window [t - T(t), t] lies inside exactly integrated beats is the
//     kernel's own (BeatReadings). One whose window touches a skipped stretch is interpolated
//     linearly in time between the nearest exact readings before and after it (the readings of
//     exact beats at their sections and the exact data readings): the sliding one-beat
//     max/min/mean of a periodic signal does not depend on the window's phase, so it follows
//     the envelope.
//
// Cost: exact_beats beats per jump of m beats. The jump adds no derivative machinery: each lane
// is extrapolated on its own, so the lane differences (the fit's Jacobian) are the derivatives
// of the envelope solution.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/batch/envelope_options.hpp"
#include "core/batch/group_rodas.hpp"
#include "base/error.hpp"
#include "core/inputs.hpp"
#include "core/readings.hpp"
#include "core/status.hpp"
#include "core/units.hpp"

namespace cvsid::batch {


// Work of the last run (lane 0's view; every lane takes the same steps and jumps).
struct EnvelopeStats {
  long exact_beats = 0, skipped_beats = 0, jumps = 0, steps = 0;
  // (start of the skipped stretch, its end, beats skipped) for each jump.
  std::vector<std::array<double, 3>> jumped;
};

// Section times t_n (phase phi0 + integral of HR/60 = n + theta) in (t0, t_end), HR = hr
// piecewise linear (held constant outside its knots).
std::vector<double> section_times(const PiecewiseLinear& hr, double t0, double phi0, double theta, double t_end);
// Knots in (t0, t_end) where an input's slope changes by more than `fraction` of its range
// over [t0, t_end] per second: the stage changes no jump may cross.
std::vector<double> input_kinks(const InputSignals& in, double t0, double t_end, double fraction);
// Whether [a, b] lies inside one of the stretches `exact` (disjoint [lo, hi]).
bool inside(const std::vector<std::pair<double, double>>& exact, double a, double b);
// Linear interpolation of v (at the increasing times t) at `at`, constant beyond the ends.
double interpolate(const std::vector<double>& t, const std::vector<double>& v, double at);

template <HeldModeModel M>
class EnvelopeRodas {
 public:
  using Kernel = GroupRodas<M>;
  static constexpr int L = Kernel::L, NX = M::NX;
  static constexpr double kKinkFraction = 1e-3;

  EnvelopeRodas(const M& model, const BatchOptions& opt, const EnvelopeOptions& env)
      : model_(model), env_(env), kernel_(std::make_unique<Kernel>(model, opt)) {
    env_.validate();
    const auto names = M::observable_names();
    for (size_t k = 0; k < names.size(); ++k)
      if (std::string_view(names[k]).starts_with("p_")) pressures_.push_back(static_cast<int>(k));
  }

  // Lanes as GroupRodas::run (the model's initial state, the inputs shared); readings of every
  // lane at `times` at `site`, windows clipped at t0, out[l] lane l's series (sbp, dbp, map).
  // The run ends at times.back().
  SimOutcome run(std::span<const std::vector<double>> lanes, const InputSignals* inputs, double t0,
                 const std::vector<double>& times, const std::string& site, std::vector<ReadingSeries>& out);

  const EnvelopeStats& stats() const { return stats_; }
  const GroupStats& kernel_stats() const { return kernel_->stats(); }

 private:
  using Lanes = std::vector<std::vector<double>>;  // a state per lane
  // What the error estimate judges at a section, per lane, each in units where `tol` applies:
  // the beat's readings (NaN at a jump target: none), the compartment pressures (p_*
  // observables, mmHg), and the states that are not a compartment's volume or flow (model D:
  // Pbar in mmHg, x1 and S) in their user units. The volumes and flows themselves are judged by
  // their pressures: an extrapolation error of a flow relaxes within milliseconds, of a large
  // venous volume shows as a small pressure, while the reflex's states keep their errors.
  Lanes judged(double t, const Lanes& x, std::span<const std::vector<double>> lanes, const InputSignals& in,
               const std::vector<std::array<double, 3>>* readings) const;
  // Largest jump (beats) the judged values of the last three sections allow (0: none).
  int allowed_jump(const std::array<const Lanes*, 3>& v) const;
  std::vector<int> pressures_;  // observable indices of p_*

  M model_;
  EnvelopeOptions env_;
  std::unique_ptr<Kernel> kernel_;
  EnvelopeStats stats_;
};

// ---- implementation -------------------------------------------------------------------------

template <HeldModeModel M>
typename EnvelopeRodas<M>::Lanes EnvelopeRodas<M>::judged(double t, const Lanes& x, std::span<const std::vector<double>> lanes,
                                                         const InputSignals& in,
                                                         const std::vector<std::array<double, 3>>* readings) const {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  Lanes v(x.size());
  std::vector<double> u(static_cast<size_t>(std::max(1, M::NU))), obs(M::observable_names().size());
  in.eval(t, u.data());
  for (size_t l = 0; l < x.size(); ++l) {
    for (int k = 0; k < 3; ++k) v[l].push_back(readings ? (*readings)[l][k] : kNaN);
    model_.template observables<double, double>(t, t, x[l].data(), lanes[l].data(), u.data(), obs.data());
    for (int k : pressures_) v[l].push_back(obs[k]);
    for (int i = 0; i < NX; ++i)
      if (i != M::phi && M::state_scale(i) != units::ml) v[l].push_back(x[l][i] / M::state_scale(i));
  }
  return v;
}

template <HeldModeModel M>
int EnvelopeRodas<M>::allowed_jump(const std::array<const Lanes*, 3>& v) const {
  double worst = 0;  // largest |second difference| / tol over the judged values and lanes
  for (size_t l = 0; l < v[0]->size(); ++l)
    for (size_t i = 0; i < (*v[0])[l].size(); ++i) {
      const double s = (*v[2])[l][i] - 2 * (*v[1])[l][i] + (*v[0])[l][i];
      if (!std::isnan(s)) worst = std::max(worst, std::abs(s) / env_.tol);  // NaN: a jump target's readings
    }
  // The extrapolation error m^2 / 2 * |s| stays within tol.
  const double m = worst > 0 ? std::sqrt(2.0 / worst) : static_cast<double>(env_.max_jump);
  return static_cast<int>(std::min<double>(env_.max_jump, std::floor(m)));
}

template <HeldModeModel M>
SimOutcome EnvelopeRodas<M>::run(std::span<const std::vector<double>> lanes, const InputSignals* inputs, double t0,
                                 const std::vector<double>& times, const std::string& site,
                                 std::vector<ReadingSeries>& out) {
  if (times.empty()) throw InputError("envelope: no reading times");
  if (inputs == nullptr || inputs->channels.empty()) throw InputError("envelope: needs the heart-rate input");
  const size_t nl = lanes.size();
  const double t_end = times.back();
  stats_ = EnvelopeStats{};
  kernel_->set_first_step(0);
  Lanes x(nl);
  for (size_t l = 0; l < nl; ++l) {
    x[l].resize(NX);
    model_.template initial_state<double>(lanes[l].data(), x[l].data());
  }
  const std::vector<double> sec = section_times(inputs->channels[0], t0, x[0][M::phi], env_.section_phase, t_end);
  const std::vector<double> kinks = input_kinks(*inputs, t0, t_end, kKinkFraction);
  // Observers: the data readings and the readings at the sections, per lane.
  std::vector<std::unique_ptr<BeatReadings<M>>> data_obs, sec_obs;
  std::vector<std::vector<Observer*>> obs(nl);
  constexpr auto kExact = BeatReadings<M>::Extrema::Exact;
  for (size_t l = 0; l < nl; ++l) {
    data_obs.push_back(std::make_unique<BeatReadings<M>>(model_, lanes[l], inputs, times, std::vector<std::string>{site}, t0,
                                                         1e-3, false, kExact));
    obs[l].push_back(data_obs.back().get());
    if (!sec.empty()) {
      sec_obs.push_back(std::make_unique<BeatReadings<M>>(model_, lanes[l], inputs, sec, std::vector<std::string>{site}, t0,
                                                          1e-3, false, kExact));
      obs[l].push_back(sec_obs.back().get());
    }
  }
  std::vector<std::pair<double, double>> exact;  // stretches integrated exactly
  SimOutcome total;
  auto integrate = [&](double a, double b) {
    SimOutcome o = kernel_->run(lanes, inputs, a, b, obs, x);
    kernel_->set_first_step(kernel_->next_step());
    total.steps += o.steps;
    total.restarts += o.restarts;
    if (!o.ok()) {
      total.status = o.status;
      total.message = o.message;
      total.t_reached = o.t_reached;
      return false;
    }
    const auto& lo = kernel_->lane_outcomes();
    for (size_t l = 0; l < nl; ++l) x[l] = lo[l].x_end;
    if (!exact.empty() && exact.back().second == a) exact.back().second = b;
    else exact.emplace_back(a, b);
    return true;
  };
  // Section readings of lane l at section n: (sbp, dbp, map).
  auto sec_reading = [&](size_t n) {
    std::vector<std::array<double, 3>> r(nl);
    for (size_t l = 0; l < nl; ++l) {
      const ReadingSeries& s = sec_obs[l]->series()[0];
      r[l] = {s.sbp[n], s.dbp[n], s.map[n]};
    }
    return r;
  };
  // Recent exact sections (index, states, readings), contiguous: cleared at each jump.
  struct Section {
    size_t n;
    Lanes x;
    Lanes v;  // judged values (judged())
  };
  std::vector<Section> hist;
  size_t next_kink = 0;
  double t = t0;
  size_t n = 0;  // next section to reach
  const int eb = env_.exact_beats;
  while (n < sec.size()) {
    if (!integrate(t, sec[n])) return total;
    ++stats_.exact_beats;
    t = sec[n];
    while (next_kink < kinks.size() && kinks[next_kink] <= t) ++next_kink;
    // A section whose beat straddled a kink starts the history afresh.
    if (!hist.empty() && next_kink > 0 && kinks[next_kink - 1] > sec[hist.back().n]) hist.clear();
    const double T = t - (n > 0 ? sec[n - 1] : t0);
    const bool window_exact = inside(exact, t - 1.0001 * T, t);
    if (!window_exact) hist.clear();
    const auto r = sec_reading(n);
    hist.push_back({n, x, judged(t, x, lanes, *inputs, &r)});
    ++n;
    if (static_cast<int>(hist.size()) < eb + 1 && !(stats_.jumps == 0 && static_cast<int>(hist.size()) >= 3)) continue;
    const size_t h = hist.size();
    int m = allowed_jump({&hist[h - 3].v, &hist[h - 2].v, &hist[h - 1].v});
    // Land exact_beats + 1 beats before the next kink and before the end: the beats around a
    // stage change and the last ones are integrated, and readings near them are never
    // interpolated across the kink.
    const size_t last = hist.back().n;
    const double limit = next_kink < kinks.size() ? kinks[next_kink] : std::numeric_limits<double>::infinity();
    while (m >= 2 && (last + m + eb + 1 >= sec.size() || sec[last + m + eb + 1] >= limit)) --m;
    if (m < 2) continue;
    for (size_t l = 0; l < nl; ++l)
      for (int i = 0; i < NX; ++i) x[l][i] = hist[h - 1].x[l][i] + m * (hist[h - 1].x[l][i] - hist[h - 2].x[l][i]);
    stats_.jumps += 1;
    stats_.skipped_beats += m;
    stats_.jumped.push_back({t, sec[last + m], static_cast<double>(m)});
    t = sec[last + m];
    n = last + m + 1;
    hist.clear();
    // The jump target has no readings of its own; with exact_beats >= 3 the estimate uses the
    // three exact sections after it.
    hist.push_back({last + m, x, judged(t, x, lanes, *inputs, nullptr)});
  }
  if (t < t_end && !integrate(t, t_end)) return total;
  stats_.steps = total.steps;
  // Readings: the kernel's where the window was integrated exactly, else the envelope's.
  out.assign(nl, ReadingSeries{});
  for (size_t l = 0; l < nl; ++l) {
    ReadingSeries s = data_obs[l]->series()[0];
    std::vector<double> ts, sbp, dbp, map;
    auto add = [&](double tt, double a, double b, double c) {
      ts.push_back(tt);
      sbp.push_back(a);
      dbp.push_back(b);
      map.push_back(c);
    };
    std::vector<bool> direct(times.size());
    std::vector<double> u(static_cast<size_t>(std::max(1, M::NU)));
    // Merge the exact data readings and exact section readings in time order.
    size_t j = 0;
    for (size_t k = 0; k <= sec.size(); ++k) {
      const double tk = k < sec.size() ? sec[k] : std::numeric_limits<double>::infinity();
      for (; j < times.size() && times[j] <= tk; ++j) {
        inputs->eval(times[j], u.data());
        const double a = std::max(t0, times[j] - M::beat_period(times[j], lanes[l].data(), u.data()));
        direct[j] = inside(exact, a, times[j]);
        if (direct[j]) add(times[j], s.sbp[j], s.dbp[j], s.map[j]);
      }
      if (k == sec.size()) break;
      inputs->eval(tk, u.data());
      const double a = std::max(t0, tk - M::beat_period(tk, lanes[l].data(), u.data()));
      const ReadingSeries& r = sec_obs[l]->series()[0];
      if (inside(exact, a, tk) && (ts.empty() || tk > ts.back())) add(tk, r.sbp[k], r.dbp[k], r.map[k]);
    }
    for (size_t jj = 0; jj < times.size(); ++jj) {
      if (direct[jj]) continue;
      s.sbp[jj] = interpolate(ts, sbp, times[jj]);
      s.dbp[jj] = interpolate(ts, dbp, times[jj]);
      s.map[jj] = interpolate(ts, map, times[jj]);
    }
    out[l] = std::move(s);
  }
  total.t_reached = t_end;
  total.x_end = x[0];
  return total;
}

}  // namespace cvsid::batch
