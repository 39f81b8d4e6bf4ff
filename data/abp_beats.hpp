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
// separately; no beat spans a gap (each interrupting gap is counted in rejected.gap).
// Quality rules, applied to every onset-to-onset interval in this order; the first that fails
// is the reason it is rejected and counted (BeatRejections, never dropped silently):
//   clipped   clip_samples or more consecutive samples at an ADC limit (at_limit mask; WFDB
//             records give it from the signal's ADC resolution and zero);
//   flat      a stretch of flat_s or longer within which the pressure varies by at most
//             flat_range_mmHg (a disconnected or stopcock-closed line);
//   pressure  DBP < min_pressure_mmHg or SBP > max_pressure_mmHg;
//   pulse     pulse pressure SBP - DBP < min_pulse_mmHg (damped, flush) or > max_pulse_mmHg;
//   hr        HR outside [min_hr_bpm, max_hr_bpm];
//   jump      against the previous interval of the same run: |dSBP| > max_delta_sbp_mmHg,
//             |dDBP| > max_delta_dbp_mmHg or |d duration| > max_delta_duration_s (the
//             beat-to-beat criteria of Sun, Reisner and Mark, "A signal abnormality index for
//             arterial blood pressure waveforms", Computers in Cardiology 33 (2006) 13-16).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <variant>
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
  double max_pulse_mmHg = 150.0;    // SBP - DBP above this is an artefact
  double min_pressure_mmHg = 0.0;   // DBP below is rejected
  double max_pressure_mmHg = 300.0; // SBP above is rejected
  double flat_s = 0.5;              // s, shortest flat stretch that rejects a beat
  double flat_range_mmHg = 0.5;     // mmHg, "flat" = max - min within flat_s at most this
  int clip_samples = 3;             // consecutive samples at an ADC limit that reject a beat, >= 1
  double max_delta_sbp_mmHg = 20.0;    // beat-to-beat jump limits (Sun et al. 2006)
  double max_delta_dbp_mmHg = 20.0;
  double max_delta_duration_s = 2.0 / 3.0;
  void validate() const;            // cvsid::InputError naming field, value and rule
};

// The quality rules a user sets, by the name `cvsid import wfdb --<option>` gives them (the
// cvsid.read_wfdb keyword is the option with '_' for '-'), the BeatOptions member each sets and
// the field name validate() reports: one table for both front ends and their messages.
struct BeatRule {
  std::string_view option;  // "min-hr"
  std::string_view field;   // "min_hr_bpm"
  std::variant<double BeatOptions::*, int BeatOptions::*> member;
  std::string_view help;
};
inline constexpr BeatRule kBeatRules[] = {
    {"min-hr", "min_hr_bpm", &BeatOptions::min_hr_bpm, "reject beats below this HR, bpm (default 20)"},
    {"max-hr", "max_hr_bpm", &BeatOptions::max_hr_bpm, "reject beats above this HR, bpm (default 250)"},
    {"min-pulse", "min_pulse_mmHg", &BeatOptions::min_pulse_mmHg, "reject beats with SBP-DBP below this, mmHg (default 5)"},
    {"max-pulse", "max_pulse_mmHg", &BeatOptions::max_pulse_mmHg, "reject beats with SBP-DBP above this, mmHg (default 150)"},
    {"min-dbp", "min_pressure_mmHg", &BeatOptions::min_pressure_mmHg, "reject beats with DBP below this, mmHg (default 0)"},
    {"max-sbp", "max_pressure_mmHg", &BeatOptions::max_pressure_mmHg, "reject beats with SBP above this, mmHg (default 300)"},
    {"flat", "flat_s", &BeatOptions::flat_s, "reject beats with a flat stretch this long, s (default 0.5)"},
    {"flat-range", "flat_range_mmHg", &BeatOptions::flat_range_mmHg, "'flat' = pressure range at most this, mmHg (default 0.5)"},
    {"clip-samples", "clip_samples", &BeatOptions::clip_samples,
     "reject beats with this many samples in a row at an ADC limit (default 3)"},
    {"max-dsbp", "max_delta_sbp_mmHg", &BeatOptions::max_delta_sbp_mmHg,
     "reject beat-to-beat SBP jumps above this, mmHg (default 20)"},
    {"max-ddbp", "max_delta_dbp_mmHg", &BeatOptions::max_delta_dbp_mmHg,
     "reject beat-to-beat DBP jumps above this, mmHg (default 20)"},
    {"max-dduration", "max_delta_duration_s", &BeatOptions::max_delta_duration_s,
     "reject beat-to-beat duration changes above this, s (default 0.667)"},
};

// validate()'s message "BeatOptions: <field>=<value> ..." with the field named as the user set it:
// `prefix` + name_of(rule) + "=<value> ...", where name_of gives "--min-hr" or "min_hr"; any other
// message is returned as prefix + message.
template <class NameOf>
std::string beat_rule_message(const std::string& message, const std::string& prefix, NameOf name_of) {
  if (const auto colon = message.find(": "); colon != std::string::npos) {
    const std::string rest = message.substr(colon + 2);
    for (const BeatRule& r : kBeatRules) {
      const std::string f = std::string(r.field) + "=";
      if (rest.rfind(f, 0) == 0) return prefix + name_of(r) + "=" + rest.substr(f.size());
    }
  }
  return prefix + message;
}

// Rejected onset-to-onset intervals per reason (see the rules above); gap = NaN stretches that
// interrupt the waveform (each costs the beat that would span it).
struct BeatRejections {
  std::size_t gap = 0, clipped = 0, flat = 0, pressure = 0, pulse = 0, hr = 0, jump = 0;
  double gap_s = 0.0;  // s of NaN samples between finite runs
};

// Why an onset-to-onset interval was rejected (the first rule above it fails), kAccepted if none:
// the one list of reasons, in rule order (beat_verdict_name gives the names used in files).
enum class BeatVerdict : std::uint8_t { kAccepted = 0, kClipped, kFlat, kPressure, kPulse, kHr, kJump };
inline constexpr std::size_t kBeatVerdicts = 7;
// "accepted", "clipped", "flat", "pressure", "pulse", "hr", "jump".
const char* beat_verdict_name(BeatVerdict v);

// Every onset-to-onset interval the rules judged, accepted or not (for figures and checks): the
// reading it gives and where its extremes lie.
struct BeatInterval {
  double onset_s = 0, end_s = 0;   // s, from sample 0
  double sbp_mmHg = 0, dbp_mmHg = 0;
  double sbp_s = 0, dbp_s = 0;     // s, a sample at the maximum (the last) / minimum (the first)
  BeatVerdict verdict = BeatVerdict::kAccepted;
};

// The vectors onset_s ... hr_bpm have one entry per accepted beat; intervals one per judged interval.
struct BeatSeries {
  std::string source;
  std::vector<double> onset_s;   // s, beat start (from sample 0 = t 0)
  std::vector<double> time_s;    // s, beat end = next onset: the reading's time
  std::vector<double> sbp_mmHg;
  std::vector<double> dbp_mmHg;
  std::vector<double> map_mmHg;
  std::vector<double> hr_bpm;
  std::size_t n_onsets = 0;      // onsets detected (all runs)
  std::size_t n_rejected = 0;    // onset-to-onset intervals rejected by the quality rules (not gaps)
  BeatRejections rejected;       // per reason
  std::vector<BeatInterval> intervals;  // every judged interval in time order (n_rejected + accepted)
};

// p_mmHg: ABP samples at fs_hz (sample k at t = k / fs_hz); NaN/inf = missing. at_limit: empty
// (no clipping rule) or one flag per sample, non-zero where the sample is at an ADC limit.
// Throws cvsid::InputError for bad options or fs_hz, std::invalid_argument for an at_limit of the
// wrong length (the caller's arrays, a programming error); never
// throws for odd waveforms (a flat or noisy signal gives few or no beats).
BeatSeries detect_beats(std::span<const double> p_mmHg, double fs_hz,
                        const BeatOptions& options = {}, std::string source = "",
                        std::span<const std::uint8_t> at_limit = {});

// time_s, sbp, dbp of the beats, for write_bp_readings (a measurements file).
BpReadings to_bp_readings(const BeatSeries& beats);

}  // namespace cvsid::data
