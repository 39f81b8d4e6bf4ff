// cvsid._cvsid.read_wfdb: a WFDB record decoded by the reader behind `cvsid import wfdb`, as the
// nested dict that cvsid.readers builds from a signals file's /record group (one source for the
// content: cli/wfdb_signals.hpp's table, which the executable writes).
#include <algorithm>
#include <filesystem>
#include <type_traits>
#include <variant>

#include "base/error.hpp"
#include "cli/wfdb_signals.hpp"
#include "data/abp_beats.hpp"
#include "data/wfdb.hpp"
#include "python/src/bindings.hpp"

namespace cvsid::py {

namespace {

template <class T>
pb::array_t<T> numbers(std::span<const T> v) {
  pb::array_t<T> a(static_cast<pb::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}
template <class T>
pb::array_t<T> numbers(const std::vector<T>& v) {
  return numbers(std::span<const T>(v));
}

pb::dict signal_dict(const results::RecordSignal& s) {
  pb::dict d;
  d["name"] = s.name, d["units"] = s.units, d["fs_hz"] = s.fs_hz, d["samples_per_frame"] = s.samples_per_frame;
  d["gain"] = s.gain, d["baseline"] = s.baseline, d["calibrated"] = s.calibrated ? 1 : 0, d["format"] = s.format;
  d["samples"] = numbers(s.samples);
  std::vector<std::int64_t> first, count, base, fmt;
  std::vector<double> gain;
  for (const auto& x : s.stretches) {
    first.push_back(x.first), count.push_back(x.count), gain.push_back(x.gain), base.push_back(x.baseline);
    fmt.push_back(x.format);
  }
  pb::dict c;
  c["first_sample"] = numbers(first), c["count"] = numbers(count), c["gain"] = numbers(gain);
  c["baseline"] = numbers(base), c["format"] = numbers(fmt);
  d["calibration"] = c;
  return d;
}

pb::object beats_dict(const std::optional<results::RecordBeats>& b) {
  if (!b) return pb::none();
  pb::dict d;
  d["channel"] = b->channel, d["signal"] = b->signal, d["n_onsets"] = b->n_onsets, d["gaps"] = b->gaps;
  d["gap_s"] = b->gap_s;
  d["onset_s"] = numbers(b->onset_s), d["end_s"] = numbers(b->end_s), d["sbp_mmHg"] = numbers(b->sbp_mmHg);
  d["dbp_mmHg"] = numbers(b->dbp_mmHg), d["sbp_s"] = numbers(b->sbp_s), d["dbp_s"] = numbers(b->dbp_s);
  d["verdict"] = numbers(b->verdict), d["verdict_names"] = b->verdict_names;
  return d;
}

pb::dict record_dict(const results::RecordTable& t, const std::vector<std::string>& warnings) {
  pb::dict attrs;
  attrs["name"] = t.name, attrs["fs_hz"] = t.fs_hz, attrs["n_frames"] = t.n_frames;
  attrs["n_signals"] = static_cast<std::int64_t>(t.signals.size());
  if (!t.base_time.empty()) attrs["base_time"] = t.base_time;
  if (!t.base_date.empty()) attrs["base_date"] = t.base_date;
  pb::list signals;
  for (const auto& s : t.signals) signals.append(signal_dict(s));
  pb::object segments = pb::none();
  if (!t.segments.empty()) {
    std::vector<std::string> names;
    std::vector<std::int64_t> first, count;
    for (const auto& s : t.segments) names.push_back(s.name), first.push_back(s.first_frame), count.push_back(s.n_frames);
    pb::dict sd;
    sd["name"] = names, sd["first_frame"] = numbers(first), sd["n_frames"] = numbers(count);
    segments = sd;
  }
  pb::dict d;
  d["attrs"] = attrs, d["comments"] = t.comments, d["signals"] = signals, d["segments"] = segments;
  d["beats"] = beats_dict(t.beats), d["warnings"] = warnings;
  return d;
}

// quality={"min_hr": 30, ...}: the beat-quality rules of `cvsid import wfdb` (data::kBeatRules),
// each keyword the option with '_' for '-'; a rule violation names the keyword.
data::BeatOptions beat_options(const pb::dict& quality) {
  data::BeatOptions o;
  const auto keyword = [](const data::BeatRule& r) {
    std::string k(r.option);
    std::replace(k.begin(), k.end(), '-', '_');
    return k;
  };
  for (const auto& [key, value] : quality) {
    const std::string k = pb::str(key);
    const data::BeatRule* rule = nullptr;
    for (const data::BeatRule& r : data::kBeatRules)
      if (keyword(r) == k) rule = &r;
    if (!rule) {
      std::string known;
      for (const data::BeatRule& r : data::kBeatRules) known += (known.empty() ? "" : ", ") + keyword(r);
      throw InputError("read_wfdb: quality " + k + ": not a beat-quality rule (rules: " + known + ")");
    }
    std::visit(
        [&](auto member) {
          using T = std::remove_reference_t<decltype(o.*member)>;
          try {
            o.*member = value.cast<T>();
          } catch (const pb::cast_error&) {
            throw InputError("read_wfdb: quality " + k + "=" + std::string(pb::str(value)) + ": must be a number");
          }
        },
        rule->member);
  }
  try {
    o.validate();
  } catch (const InputError& e) {
    throw InputError(data::beat_rule_message(e.what(), "read_wfdb: quality ", keyword));
  }
  return o;
}

}  // namespace

void add_wfdb(pb::module_& m) {
  m.def(
      "read_wfdb",
      [](const std::string& record, const std::string& channel, bool beats, bool verify_checksums,
         const pb::dict& quality) {
        const data::BeatOptions bo = beat_options(quality);
        data::WfdbReadOptions ro;
        ro.verify_checksums = verify_checksums;
        data::WfdbRecord rec;
        data::BeatSeries b;
        std::string ch;
        {
          pb::gil_scoped_release free;
          rec = data::read_wfdb(std::filesystem::path(record), ro);
          if (beats) ch = cli::signals_channel(rec, channel);
          if (!ch.empty()) b = data::record_beats(rec, ch, bo);
        }
        return record_dict(cli::record_table(rec, ch.empty() ? nullptr : &b, ch), rec.warnings);
      },
      pb::arg("record"), pb::arg("channel") = "", pb::arg("beats") = true, pb::arg("verify_checksums") = true,
      pb::arg("quality") = pb::dict(),
      "A WFDB record decoded (physical units, NaN = no data) with the beats of its pressure channel, as a dict; "
      "cvsid.read_wfdb wraps it");
}

}  // namespace cvsid::py
