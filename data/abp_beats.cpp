#include "data/abp_beats.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <numbers>
#include <numeric>
#include <stdexcept>

#include "base/error.hpp"
#include "data/csv.hpp"

namespace cvsid::data {

namespace {

[[noreturn]] void bad(std::string_view field, double v, std::string_view rule) {
  throw InputError("BeatOptions: " + std::string(field) + "=" + shortest(v) + " " + std::string(rule));
}

struct Biquad {
  double b0, b1, b2, a1, a2;
};

// 2nd-order Butterworth low-pass by the bilinear transform with pre-warping.
Biquad butterworth_lowpass(double fc, double fs) {
  const double k = std::tan(std::numbers::pi * fc / fs);
  const double norm = 1.0 / (1.0 + std::numbers::sqrt2 * k + k * k);
  Biquad q;
  q.b0 = k * k * norm;
  q.b1 = 2.0 * q.b0;
  q.b2 = q.b0;
  q.a1 = 2.0 * (k * k - 1.0) * norm;
  q.a2 = (1.0 - std::numbers::sqrt2 * k + k * k) * norm;
  return q;
}

// Direct form II transposed, state initialised to the steady state of a constant input x[0]
// (unit DC gain), so the start of a run shows no filter transient that could look like a pulse.
void filter_in_place(const Biquad& q, std::vector<double>& x) {
  if (x.empty()) return;
  const double c = x.front();
  double z2 = (q.b2 - q.a2) * c;
  double z1 = (q.b1 - q.a1) * c + z2;
  for (double& v : x) {
    const double in = v;
    const double out = q.b0 * in + z1;
    z1 = q.b1 * in - q.a1 * out + z2;
    z2 = q.b2 * in - q.a2 * out;
    v = out;
  }
}

// round(seconds * fs) as a sample count, clamped to [lo, cap] before the conversion so that
// absurd options cannot overflow it.
std::size_t samples_of(double seconds, double fs, std::size_t lo, std::size_t cap) {
  const double n = std::round(seconds * fs);
  if (!(n < static_cast<double>(cap))) return cap;
  return std::max(lo, static_cast<std::size_t>(std::max(0.0, n)));
}

// Onsets (sample indices into run) of one finite run of samples.
std::vector<std::size_t> detect_onsets(std::span<const double> run, double fs, const BeatOptions& o) {
  std::vector<std::size_t> onsets;
  const std::size_t n = run.size();
  if (n < 3) return onsets;

  // Zero-phase low-pass: forward pass, reverse, forward pass, reverse.
  std::vector<double> y(run.begin(), run.end());
  const Biquad q = butterworth_lowpass(std::min(o.lowpass_hz, 0.4 * fs), fs);
  filter_in_place(q, y);
  std::reverse(y.begin(), y.end());
  filter_in_place(q, y);
  std::reverse(y.begin(), y.end());

  const std::size_t w = samples_of(o.ssf_window_s, fs, 1, n);
  // SSF as a running sum of the last w positive slopes; the rounding of the running sum is
  // ~1e-15 mmHg a step, negligible against thresholds of several mmHg even over long records.
  auto du = [&y](std::size_t k) { return std::max(0.0, y[k] - y[k - 1]); };  // positive slope, k >= 1
  std::vector<double> ssf(n, 0.0);
  double acc = 0.0;
  for (std::size_t k = 1; k < n; ++k) {
    acc += du(k);
    if (k > w) acc -= du(k - w);
    ssf[k] = std::max(0.0, acc);
  }

  const std::size_t init_n = samples_of(o.init_window_s, fs, 1, n);
  double base = 3.0 * std::accumulate(ssf.begin(), ssf.begin() + init_n, 0.0) / static_cast<double>(init_n);
  base = std::max(base, o.min_threshold_mmHg / o.threshold_fraction);

  const std::size_t refractory = samples_of(o.refractory_s, fs, 0, n);
  const std::size_t search = samples_of(o.search_window_s, fs, 1, n);
  const std::size_t no_pulse = samples_of(o.no_pulse_s, fs, 1, n);

  bool have_detection = false;
  std::size_t last_detection = 0;  // crossing index of the last pulse
  std::size_t last_lowered = 0;    // where the threshold was last halved or a pulse was found
  for (std::size_t k = 1; k < n; ++k) {
    if (k - last_lowered > no_pulse) {
      base = std::max(0.5 * base, o.min_threshold_mmHg / o.threshold_fraction);
      last_lowered = k;
    }
    if (have_detection && k - last_detection < refractory) continue;
    const double thr = o.threshold_fraction * base;
    if (!(ssf[k] >= thr && ssf[k - 1] < thr)) continue;

    const std::size_t end = std::min(n, k + search + 1);
    const double peak = *std::max_element(ssf.begin() + k, ssf.begin() + end);
    std::size_t lo = (k > w) ? k - w : 0;
    if (!onsets.empty()) lo = std::max(lo, onsets.back() + 1);
    if (lo > k) continue;
    const std::size_t onset = static_cast<std::size_t>(std::min_element(y.begin() + lo, y.begin() + k + 1) - y.begin());
    // A minimum at the very first sample means the run began on an upstroke: the foot lies before
    // the data, so this is a partial beat and not an onset (it still starts the eye-closing).
    if (onset != 0) onsets.push_back(onset);
    base += o.threshold_adapt * (peak - base);
    base = std::max(base, o.min_threshold_mmHg / o.threshold_fraction);
    have_detection = true;
    last_detection = k;
    last_lowered = k;
  }
  return onsets;
}

}  // namespace

void BeatOptions::validate() const {
  auto pos = [](std::string_view f, double v) {
    if (!(std::isfinite(v) && v > 0.0)) bad(f, v, "must be finite and > 0");
  };
  pos("lowpass_hz", lowpass_hz);
  pos("ssf_window_s", ssf_window_s);
  pos("init_window_s", init_window_s);
  if (!(threshold_fraction > 0.0 && threshold_fraction <= 1.0)) {
    bad("threshold_fraction", threshold_fraction, "must be within (0,1]");
  }
  if (!(threshold_adapt >= 0.0 && threshold_adapt <= 1.0)) {
    bad("threshold_adapt", threshold_adapt, "must be within [0,1]");
  }
  pos("search_window_s", search_window_s);
  if (!(std::isfinite(refractory_s) && refractory_s >= 0.0)) bad("refractory_s", refractory_s, "must be finite and >= 0");
  pos("no_pulse_s", no_pulse_s);
  pos("min_threshold_mmHg", min_threshold_mmHg);
  pos("min_hr_bpm", min_hr_bpm);
  if (!(std::isfinite(max_hr_bpm) && max_hr_bpm > min_hr_bpm)) bad("max_hr_bpm", max_hr_bpm, "must be finite and > min_hr_bpm");
  if (!(std::isfinite(min_pulse_mmHg) && min_pulse_mmHg >= 0.0)) bad("min_pulse_mmHg", min_pulse_mmHg, "must be finite and >= 0");
  if (!(std::isfinite(max_pulse_mmHg) && max_pulse_mmHg > min_pulse_mmHg)) {
    bad("max_pulse_mmHg", max_pulse_mmHg, "must be finite and > min_pulse_mmHg");
  }
  if (!std::isfinite(min_pressure_mmHg)) bad("min_pressure_mmHg", min_pressure_mmHg, "must be finite");
  if (!(std::isfinite(max_pressure_mmHg) && max_pressure_mmHg > min_pressure_mmHg)) {
    bad("max_pressure_mmHg", max_pressure_mmHg, "must be finite and > min_pressure_mmHg");
  }
  pos("flat_s", flat_s);
  if (!(std::isfinite(flat_range_mmHg) && flat_range_mmHg >= 0.0)) bad("flat_range_mmHg", flat_range_mmHg, "must be finite and >= 0");
  if (clip_samples < 1) bad("clip_samples", clip_samples, "must be >= 1");
  pos("max_delta_sbp_mmHg", max_delta_sbp_mmHg);
  pos("max_delta_dbp_mmHg", max_delta_dbp_mmHg);
  pos("max_delta_duration_s", max_delta_duration_s);
}

BeatSeries detect_beats(std::span<const double> p, double fs, const BeatOptions& o, std::string source,
                        std::span<const std::uint8_t> at_limit) {
  o.validate();
  if (!(std::isfinite(fs) && fs > 0.0)) {
    throw InputError("detect_beats: fs_hz=" + shortest(fs) + " must be finite and > 0");
  }
  if (!at_limit.empty() && at_limit.size() != p.size()) {  // the caller's arrays, not the user's input
    throw std::invalid_argument("detect_beats: at_limit has " + std::to_string(at_limit.size()) +
                                " flags for " + std::to_string(p.size()) + " samples");
  }
  BeatSeries b;
  b.source = std::move(source);
  auto& rej = b.rejected;
  const std::size_t flat_n = samples_of(o.flat_s, fs, 2, std::max<std::size_t>(2, p.size() + 1));
  const auto clip_n = static_cast<std::size_t>(o.clip_samples);
  std::vector<std::uint32_t> flat_cum, clip_cum;  // prefix counts of flat / clipped window ends
  std::deque<std::size_t> qmin, qmax;
  std::size_t i = 0;
  bool seen_finite = false;
  while (i < p.size()) {
    const std::size_t gap_start = i;
    while (i < p.size() && !std::isfinite(p[i])) ++i;
    std::size_t j = i;
    while (j < p.size() && std::isfinite(p[j])) ++j;
    if (j > i && seen_finite && i > gap_start) {
      ++rej.gap;
      rej.gap_s += static_cast<double>(i - gap_start) / fs;
    }
    if (j > i) {
      seen_finite = true;
      const auto run = p.subspan(i, j - i);
      const std::size_t n = run.size();
      const auto on = detect_onsets(run, fs, o);
      b.n_onsets += on.size();
      // flat_cum[k+1] - flat_cum[a] = windows of flat_n samples ending in [a, k] with range <= tol.
      flat_cum.assign(n + 1, 0);
      clip_cum.assign(n + 1, 0);
      qmin.clear();
      qmax.clear();
      std::size_t clip_len = 0;
      for (std::size_t k = 0; k < n; ++k) {
        while (!qmin.empty() && run[qmin.back()] >= run[k]) qmin.pop_back();
        while (!qmax.empty() && run[qmax.back()] <= run[k]) qmax.pop_back();
        qmin.push_back(k);
        qmax.push_back(k);
        if (qmin.front() + flat_n <= k) qmin.pop_front();
        if (qmax.front() + flat_n <= k) qmax.pop_front();
        const bool flat = k + 1 >= flat_n && run[qmax.front()] - run[qmin.front()] <= o.flat_range_mmHg;
        flat_cum[k + 1] = flat_cum[k] + (flat ? 1 : 0);
        clip_len = (!at_limit.empty() && at_limit[i + k]) ? clip_len + 1 : 0;
        clip_cum[k + 1] = clip_cum[k] + (clip_len >= clip_n ? 1 : 0);
      }
      // A window of w samples ending at k lies within [a, e] iff k in [a + w - 1, e].
      auto any_in = [](const std::vector<std::uint32_t>& cum, std::size_t a, std::size_t e, std::size_t w) {
        if (e + 1 < a + w) return false;
        return cum[e + 1] - cum[a + w - 1] > 0;
      };
      bool have_prev = false;
      double prev_sbp = 0, prev_dbp = 0, prev_dur = 0;
      for (std::size_t k = 0; k + 1 < on.size(); ++k) {
        const std::size_t a = on[k], e = on[k + 1];
        const double dur = static_cast<double>(e - a) / fs;
        const double hr = 60.0 / dur;
        const auto first = run.begin() + static_cast<std::ptrdiff_t>(a);
        const auto last = run.begin() + static_cast<std::ptrdiff_t>(e) + 1;  // closed window
        const auto [mn, mx] = std::minmax_element(first, last);
        const double sbp = *mx, dbp = *mn;
        const double map = std::accumulate(first, last - 1, 0.0) / static_cast<double>(e - a);
        std::size_t* reason = nullptr;
        BeatVerdict verdict = BeatVerdict::kAccepted;
        if (any_in(clip_cum, a, e, clip_n)) {
          reason = &rej.clipped, verdict = BeatVerdict::kClipped;
        } else if (any_in(flat_cum, a, e, flat_n)) {
          reason = &rej.flat, verdict = BeatVerdict::kFlat;
        } else if (dbp < o.min_pressure_mmHg || sbp > o.max_pressure_mmHg) {
          reason = &rej.pressure, verdict = BeatVerdict::kPressure;
        } else if (sbp - dbp < o.min_pulse_mmHg || sbp - dbp > o.max_pulse_mmHg) {
          reason = &rej.pulse, verdict = BeatVerdict::kPulse;
        } else if (hr < o.min_hr_bpm || hr > o.max_hr_bpm) {
          reason = &rej.hr, verdict = BeatVerdict::kHr;
        } else if (have_prev && (std::abs(sbp - prev_sbp) > o.max_delta_sbp_mmHg ||
                                 std::abs(dbp - prev_dbp) > o.max_delta_dbp_mmHg ||
                                 std::abs(dur - prev_dur) > o.max_delta_duration_s)) {
          reason = &rej.jump, verdict = BeatVerdict::kJump;
        }
        have_prev = true;
        prev_sbp = sbp;
        prev_dbp = dbp;
        prev_dur = dur;
        auto at_s = [&](auto it) { return static_cast<double>(i + static_cast<std::size_t>(it - run.begin())) / fs; };
        b.intervals.push_back({static_cast<double>(i + a) / fs, static_cast<double>(i + e) / fs, sbp, dbp, at_s(mx),
                               at_s(mn), verdict});
        if (reason) {
          ++*reason;
          ++b.n_rejected;
          continue;
        }
        b.onset_s.push_back(static_cast<double>(i + a) / fs);
        b.time_s.push_back(static_cast<double>(i + e) / fs);
        b.sbp_mmHg.push_back(sbp);
        b.dbp_mmHg.push_back(dbp);
        b.map_mmHg.push_back(map);
        b.hr_bpm.push_back(hr);
      }
    }
    i = j;
  }
  return b;
}

const char* beat_verdict_name(BeatVerdict v) {
  static constexpr const char* kNames[kBeatVerdicts] = {"accepted", "clipped", "flat", "pressure", "pulse", "hr", "jump"};
  const auto k = static_cast<std::size_t>(v);
  return k < kBeatVerdicts ? kNames[k] : "unknown";
}

BpReadings to_bp_readings(const BeatSeries& beats) {
  BpReadings r;
  r.source = beats.source;
  r.time_s = beats.time_s;
  r.sbp_mmHg = beats.sbp_mmHg;
  r.dbp_mmHg = beats.dbp_mmHg;
  return r;
}

}  // namespace cvsid::data
