#include "results/record_io.hpp"

#include <stdexcept>

#include "results/schema.hpp"

namespace cvsid::results {

namespace {

template <class T, class F>
std::vector<T> column(const std::vector<RecordStretch>& rows, F get) {
  std::vector<T> v;
  v.reserve(rows.size());
  for (const auto& r : rows) v.push_back(static_cast<T>(get(r)));
  return v;
}

void write_beats(File& f, const RecordBeats& b) {
  const std::string g = std::string(schema::kRecord) + "/beats";
  const std::size_t n = b.onset_s.size();
  for (const auto* v : {&b.end_s, &b.sbp_mmHg, &b.dbp_mmHg, &b.sbp_s, &b.dbp_s}) {
    if (v->size() != n) throw std::invalid_argument("write_record: beat columns differ in length");
  }
  if (b.verdict.size() != n) throw std::invalid_argument("write_record: beat verdicts differ in length");
  f.create_group(g);
  f.write_attr_string(g, "channel", b.channel);
  f.write_attr_int(g, "signal", b.signal);
  f.write_attr_int(g, "n_onsets", b.n_onsets);
  f.write_attr_int(g, "gaps", b.gaps);
  f.write_attr_double(g, "gap_s", b.gap_s);
  f.write_doubles(g + "/onset_s", b.onset_s);
  f.write_doubles(g + "/end_s", b.end_s);
  f.write_doubles(g + "/sbp_mmHg", b.sbp_mmHg);
  f.write_doubles(g + "/dbp_mmHg", b.dbp_mmHg);
  f.write_doubles(g + "/sbp_s", b.sbp_s);
  f.write_doubles(g + "/dbp_s", b.dbp_s);
  f.write_ints(g + "/verdict", b.verdict);
  f.write_strings(g + "/verdict_names", b.verdict_names);
}

}  // namespace

void write_record(File& f, const RecordTable& r) {
  const std::string g(schema::kRecord);
  f.create_group(g);
  f.write_attr_string(g, "name", r.name);
  f.write_attr_double(g, "fs_hz", r.fs_hz);
  f.write_attr_int(g, "n_frames", r.n_frames);
  f.write_attr_int(g, "n_signals", static_cast<std::int64_t>(r.signals.size()));
  if (!r.base_time.empty()) f.write_attr_string(g, "base_time", r.base_time);
  if (!r.base_date.empty()) f.write_attr_string(g, "base_date", r.base_date);
  if (!r.comments.empty()) f.write_strings(g + "/comments", r.comments);
  f.create_group(g + "/signals");
  for (std::size_t k = 0; k < r.signals.size(); ++k) {
    const RecordSignal& s = r.signals[k];
    const std::string d = g + "/signals/" + std::to_string(k);
    f.write_doubles_view(d, s.samples);
    f.write_attr_string(d, "name", s.name);
    f.write_attr_string(d, "units", s.units);
    f.write_attr_double(d, "fs_hz", s.fs_hz);
    f.write_attr_int(d, "samples_per_frame", s.samples_per_frame);
    f.write_attr_double(d, "gain", s.gain);
    f.write_attr_int(d, "baseline", s.baseline);
    f.write_attr_int(d, "calibrated", s.calibrated ? 1 : 0);
    f.write_attr_int(d, "format", s.format);
    const std::string c = g + "/calibration/" + std::to_string(k);
    const auto& rows = s.stretches;
    f.write_ints(c + "/first_sample", column<std::int64_t>(rows, [](const auto& x) { return x.first; }));
    f.write_ints(c + "/count", column<std::int64_t>(rows, [](const auto& x) { return x.count; }));
    f.write_doubles(c + "/gain", column<double>(rows, [](const auto& x) { return x.gain; }));
    f.write_ints(c + "/baseline", column<std::int64_t>(rows, [](const auto& x) { return x.baseline; }));
    f.write_ints(c + "/format", column<std::int64_t>(rows, [](const auto& x) { return x.format; }));
  }
  if (!r.segments.empty()) {
    std::vector<std::string> names;
    std::vector<std::int64_t> first, count;
    for (const auto& s : r.segments) names.push_back(s.name), first.push_back(s.first_frame), count.push_back(s.n_frames);
    f.write_strings(g + "/segments/name", names);
    f.write_ints(g + "/segments/first_frame", first);
    f.write_ints(g + "/segments/n_frames", count);
  }
  if (r.beats) write_beats(f, *r.beats);
}

}  // namespace cvsid::results
