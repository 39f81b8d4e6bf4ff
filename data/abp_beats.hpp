// Beat-wise readings from an arterial blood pressure (ABP) waveform.
//
// Method: pulse-onset detection with the slope sum function (SSF) of Zong, Heldt, Moody and Mark,
// "An open-source algorithm to detect onset of arterial blood pressure pulses", Computers in
// Cardiology 30 (2003) 259-262 (the PhysioNet `wabp` detector), then per-beat readings:
//   1. low-pass: 2nd-order Butterworth at lowpass_hz (clamped to 0.4 fs), run forward and
//      backward (zero phase, so onsets are not delayed), started at steady state;
//   2. SSF(k) = sum over the last ssf_window_s of max(0, y(j) - y(j-1))   (mmHg);
//   3. threshold = threshold_fraction * base; base starts at 3 * mean SSF over the first
//      init_window_s, and after each detected pulse moves threshold_adapt of the way to that
//      pulse's SSF maximum (searched over search_window_s after the crossing); after no_pulse_s
//      without a pulse it is halved; it never falls below min_threshold_mmHg;
//   4. a pulse is detected where SSF rises through the threshold at least refractory_s after the
//      previous detection (the "eye-closing" period); its onset is the minimum of the filtered
//      pressure within the SSF window before the crossing (where the SSF begins to rise); an
//      onset at the first sample of a run (the run starts on an upstroke) is discarded;
//   5. beat i spans onset i to onset i+1 on the RAW samples: SBP = max and DBP = min over the
//      closed window [onset_i, onset_i+1], MAP = mean over [onset_i, onset_i+1), HR =
//      60 / (onset_i+1 - onset_i). The reading's time is onset_i+1 (the end of the beat), matching
//      docs/model.md's observables (max/min over the beat preceding t_k).
// NaN samples (invalid codes, null segments) split the waveform into runs that are analysed
// separately; no beat spans a gap. Beats with HR outside [min_hr_bpm, max_hr_bpm], pulse pressure
// below min_pulse_mmHg, or SBP/DBP outside 0-300 mmHg are rejected and counted in n_rejected
// (never dropped silently).
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include "data/bp_csv.hpp"

namespace cvsid::data {

struct BeatOptions {
  double lowpass_hz = 16.0;         // Hz, > 0
  double ssf_window_s = 0.128;      // s (Zong et al.: 128 ms)
  double init_window_s = 10.0;      // s, initial threshold window
  double threshold_fraction = 0.6;  // (0,1]
  double threshold_adapt = 0.1;     // [0,1]
  double search_window_s = 0.15;    // s
  double refractory_s = 0.25;       // s (allows up to 240 bpm)
  double no_pulse_s = 2.5;          // s
  double min_threshold_mmHg = 0.5;  // SSF units (mmHg), > 0
  double min_hr_bpm = 20.0;
  double max_hr_bpm = 250.0;
  double min_pulse_mmHg = 5.0;      // SBP - DBP below this is not a pulse (damped/flush)
  void validate() const;            // std::invalid_argument naming field, value and rule
};

// All vectors have one entry per accepted beat.
struct BeatSeries {
  std::string source;
  std::vector<double> onset_s;   // s, beat start (from sample 0 = t 0)
  std::vector<double> time_s;    // s, beat end = next onset: the reading's time
  std::vector<double> sbp_mmHg;
  std::vector<double> dbp_mmHg;
  std::vector<double> map_mmHg;
  std::vector<double> hr_bpm;
  std::size_t n_onsets = 0;      // onsets detected (all runs)
  std::size_t n_rejected = 0;    // onset-to-onset intervals rejected by the plausibility rules
};

// p_mmHg: ABP samples at fs_hz (sample k at t = k / fs_hz); NaN/inf = missing.
// Throws std::invalid_argument for bad options or fs_hz; never throws for odd waveforms
// (a flat or noisy signal gives few or no beats).
BeatSeries detect_beats(std::span<const double> p_mmHg, double fs_hz,
                        const BeatOptions& options = {}, std::string source = "");

// time_s, sbp, dbp of the beats, for write_bp_readings (a measurements file).
BpReadings to_bp_readings(const BeatSeries& beats);

}  // namespace cvsid::data
