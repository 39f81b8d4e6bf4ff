#include "cli/wfdb_signals.hpp"

#include "base/error.hpp"
#include "base/format.hpp"

namespace cvsid::cli {

namespace {

results::RecordBeats beat_table(const data::WfdbRecord& r, const data::BeatSeries& b, const std::string& channel) {
  results::RecordBeats t;
  t.channel = channel;
  for (std::size_t k = 0; k < r.signals.size(); ++k) {
    if (&r.signals[k] == r.find(channel)) t.signal = static_cast<std::int64_t>(k);
  }
  for (const auto& x : b.intervals) {
    t.onset_s.push_back(x.onset_s);
    t.end_s.push_back(x.end_s);
    t.sbp_mmHg.push_back(x.sbp_mmHg);
    t.dbp_mmHg.push_back(x.dbp_mmHg);
    t.sbp_s.push_back(x.sbp_s);
    t.dbp_s.push_back(x.dbp_s);
    t.verdict.push_back(static_cast<std::int64_t>(x.verdict));
  }
  for (std::size_t v = 0; v < data::kBeatVerdicts; ++v) {
    t.verdict_names.emplace_back(data::beat_verdict_name(static_cast<data::BeatVerdict>(v)));
  }
  t.n_onsets = static_cast<std::int64_t>(b.n_onsets);
  t.gaps = static_cast<std::int64_t>(b.rejected.gap);
  t.gap_s = b.rejected.gap_s;
  return t;
}

}  // namespace

std::string signals_channel(const data::WfdbRecord& r, const std::string& channel) {
  if (!channel.empty()) return data::pressure_channel(r, channel).name;
  try {
    const data::WfdbSignal& s = data::pressure_channel(r);
    return s.units == "mmHg" ? s.name : "";
  } catch (const InputError&) {
    return "";
  }
}

results::RecordTable record_table(const data::WfdbRecord& r, const data::BeatSeries* beats, const std::string& channel) {
  results::RecordTable t;
  t.name = r.name;
  t.base_time = r.base_time;
  t.base_date = r.base_date;
  t.fs_hz = r.fs_hz;
  t.n_frames = r.n_frames;
  t.comments = r.comments;
  for (const auto& s : r.signals) {
    results::RecordSignal o{s.name, s.units, s.fs_hz, s.samples_per_frame, s.gain, s.calibrated, s.baseline,
                            s.format, s.samples, {}};
    for (const auto& a : s.adc) o.stretches.push_back({a.first, a.count, a.gain, a.baseline, a.format});
    t.signals.push_back(std::move(o));
  }
  for (const auto& s : r.segments) t.segments.push_back({s.name, s.first_frame, s.n_frames});
  if (beats) t.beats = beat_table(r, *beats, channel);
  return t;
}

std::string record_config(const std::string& record, const std::string& channel, const data::BeatOptions& o) {
  std::string c = "record = " + record + "\nchannel = " + channel + "\n";
  const std::pair<const char*, double> rules[] = {
      {"min_hr_bpm", o.min_hr_bpm},         {"max_hr_bpm", o.max_hr_bpm},
      {"min_pulse_mmHg", o.min_pulse_mmHg}, {"max_pulse_mmHg", o.max_pulse_mmHg},
      {"min_pressure_mmHg", o.min_pressure_mmHg}, {"max_pressure_mmHg", o.max_pressure_mmHg},
      {"flat_s", o.flat_s},                 {"flat_range_mmHg", o.flat_range_mmHg},
      {"clip_samples", static_cast<double>(o.clip_samples)}, {"max_delta_sbp_mmHg", o.max_delta_sbp_mmHg},
      {"max_delta_dbp_mmHg", o.max_delta_dbp_mmHg}, {"max_delta_duration_s", o.max_delta_duration_s}};
  for (const auto& [k, v] : rules) c += std::string(k) + " = " + shortest(v) + "\n";
  return c;
}

}  // namespace cvsid::cli
