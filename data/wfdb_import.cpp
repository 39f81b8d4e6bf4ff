#include "data/wfdb_import.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>
#include <system_error>

#include "base/error.hpp"
#include "data/csv.hpp"
#include "data/output_files.hpp"

namespace cvsid::data {

namespace {

[[noreturn]] void bad(std::string_view field, std::string_view value, std::string_view rule) {
  throw InputError("WfdbImportOptions: " + std::string(field) + "=" + std::string(value) + " " + std::string(rule));
}

// Linear interpolation of (t, y) at x; y[0] before, 0 after the end (a protocol is over).
double protocol_workload(const InputSeries& p, double x) {
  if (p.time_s.empty() || x > p.time_s.back()) return 0.0;
  if (x <= p.time_s.front()) return p.workload.front();
  const auto it = std::upper_bound(p.time_s.begin(), p.time_s.end(), x);
  const std::size_t k = static_cast<std::size_t>(it - p.time_s.begin());
  const double t0 = p.time_s[k - 1], t1 = p.time_s[k];
  const double f = (x - t0) / (t1 - t0);
  return p.workload[k - 1] + f * (p.workload[k] - p.workload[k - 1]);
}

}  // namespace

std::vector<std::string> record_files(const std::filesystem::path& record) {
  std::filesystem::path p = record;
  if (p.extension() == ".hea") p.replace_extension();
  const std::string name = p.filename().string();
  const std::filesystem::path dir = p.has_parent_path() ? p.parent_path() : std::filesystem::path(".");
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec))
    if (e.is_regular_file(ec) && e.path().filename().string().rfind(name, 0) == 0) files.push_back(e.path().string());
  return files;
}

namespace {

void write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  out << text;
  out.close();
  if (!out) fail_write(path.string());
}

}  // namespace

void WfdbImportOptions::validate() const {
  if (!(age >= 0.0 && age <= 120.0)) bad("age", shortest(age), "must be within 0-120 years (give --age)");
  if (sex != 'M' && sex != 'F') bad("sex", std::string(sex ? 1 : 0, sex), "must be M or F (give --sex)");
  if (!is_site(site)) bad("site", site, "must be ao or sa");
  if (!(dt_s >= 1e-3 && dt_s <= 60.0)) bad("dt_s", shortest(dt_s), "must be within [0.001, 60] s");
  if (!(std::isfinite(hr_smooth_s) && hr_smooth_s >= dt_s)) {
    bad("hr_smooth_s", shortest(hr_smooth_s), "must be finite and >= dt_s=" + shortest(dt_s));
  }
  beats.validate();
  // The inputs file's HR rule (cohort.hpp) bounds the beats that may enter it.
  if (beats.min_hr_bpm < 20.0) bad("min_hr_bpm", shortest(beats.min_hr_bpm), "must be >= 20 bpm (inputs rule)");
  if (beats.max_hr_bpm > 250.0) bad("max_hr_bpm", shortest(beats.max_hr_bpm), "must be <= 250 bpm (inputs rule)");
  read.validate();
}

InputSeries beat_inputs(const BeatSeries& b, double t_end, double dt, double smooth) {
  InputSeries in;
  const long n = std::max(0L, static_cast<long>(std::ceil(t_end / dt - 1e-9)));
  in.time_s.resize(static_cast<std::size_t>(n + 1));
  in.hr_bpm.assign(in.time_s.size(), std::numeric_limits<double>::quiet_NaN());
  in.workload.assign(in.time_s.size(), 0.0);
  // Moving average over [t - smooth/2, t + smooth/2] with two pointers into the sorted beats.
  std::size_t lo = 0, hi = 0;
  double sum = 0.0;
  // A mean of beats lies within their range; the running sum's rounding must not take it out
  // (a window of 20 bpm beats read 19.999999999996, below the accepted band).
  double hr_min = std::numeric_limits<double>::infinity(), hr_max = -hr_min;
  for (double h : b.hr_bpm) hr_min = std::min(hr_min, h), hr_max = std::max(hr_max, h);
  for (long k = 0; k <= n; ++k) {
    const double t = static_cast<double>(k) * dt;
    in.time_s[static_cast<std::size_t>(k)] = t;
    while (hi < b.time_s.size() && b.time_s[hi] <= t + 0.5 * smooth) sum += b.hr_bpm[hi++];
    while (lo < hi && b.time_s[lo] < t - 0.5 * smooth) sum -= b.hr_bpm[lo++];
    if (hi > lo) {
      // Re-sum small windows exactly rather than carry the running sum's rounding for a day.
      double s = 0.0;
      if ((k & 1023) == 0) {
        for (std::size_t i = lo; i < hi; ++i) s += b.hr_bpm[i];
        sum = s;
      }
      in.hr_bpm[static_cast<std::size_t>(k)] = std::clamp(sum / static_cast<double>(hi - lo), hr_min, hr_max);
    }
  }
  // Fill grid times without beats: linear between neighbours, constant at the ends.
  std::size_t prev = in.hr_bpm.size();
  for (std::size_t k = 0; k < in.hr_bpm.size(); ++k) {
    if (std::isnan(in.hr_bpm[k])) continue;
    if (prev == in.hr_bpm.size()) {
      for (std::size_t j = 0; j < k; ++j) in.hr_bpm[j] = in.hr_bpm[k];
    } else {
      for (std::size_t j = prev + 1; j < k; ++j) {
        const double f = static_cast<double>(j - prev) / static_cast<double>(k - prev);
        in.hr_bpm[j] = in.hr_bpm[prev] + f * (in.hr_bpm[k] - in.hr_bpm[prev]);
      }
    }
    prev = k;
  }
  if (prev == in.hr_bpm.size()) throw InputError(b.source + ": no accepted beat, no heart rate for the inputs");
  for (std::size_t j = prev + 1; j < in.hr_bpm.size(); ++j) in.hr_bpm[j] = in.hr_bpm[prev];
  return in;
}

WfdbImportResult import_wfdb_to_cohort(const std::filesystem::path& record, const std::filesystem::path& dir,
                                       const WfdbImportOptions& o, const InputSeries* protocol) {
  o.validate();
  return import_wfdb_to_cohort(read_wfdb(record, o.read), record, dir, o, protocol);
}

WfdbImportResult import_wfdb_to_cohort(const WfdbRecord& rec, const std::filesystem::path& record,
                                       const std::filesystem::path& dir, const WfdbImportOptions& o,
                                       const InputSeries* protocol) {
  o.validate();
  if (protocol && !o.workload_channel.empty()) {
    throw InputError("WfdbImportOptions: workload_channel=" + o.workload_channel +
                     " and a protocol are exclusive (one workload source)");
  }
  WfdbImportResult res;
  res.warnings = rec.warnings;
  const WfdbSignal& sig = pressure_channel(rec, o.channel);
  res.channel = sig.name;
  res.patient_id = o.patient_id.empty() ? rec.name : o.patient_id;
  res.beats = record_beats(rec, sig.name, o.beats);
  const BeatSeries& b = res.beats;
  if (b.time_s.empty()) {
    throw InputError("record " + rec.name + " " + sig.name + ": no beat passed the quality rules (" +
                     std::to_string(b.n_onsets) + " onsets, " + std::to_string(b.n_rejected) + " intervals rejected)");
  }

  InputSeries in = beat_inputs(b, b.time_s.back(), o.dt_s, o.hr_smooth_s);
  in.source = res.patient_id;
  if (protocol) {
    for (std::size_t k = 0; k < in.time_s.size(); ++k) in.workload[k] = protocol_workload(*protocol, in.time_s[k]);
  } else if (!o.workload_channel.empty()) {
    const WfdbSignal* w = rec.find(o.workload_channel);
    if (!w) throw InputError("record " + rec.name + ": no signal named " + o.workload_channel + " (workload)");
    double last = 0.0;
    for (std::size_t k = 0; k < in.time_s.size(); ++k) {
      const auto i = static_cast<std::size_t>(std::llround(in.time_s[k] * w->fs_hz));
      const double v = i < w->samples.size() ? w->samples[i] : std::numeric_limits<double>::quiet_NaN();
      if (std::isnan(v)) {
        in.workload[k] = last;
        continue;
      }
      if (!(v >= 0.0 && v <= 1.0)) {
        throw InputError("record " + rec.name + ": workload signal " + w->name + " is " + shortest(v) +
                         " at t=" + shortest(in.time_s[k]) + " s, outside [0,1]");
      }
      in.workload[k] = last = v;
    }
  }

  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) fail_file(dir.string(), "cannot create output directory (" + ec.message() + ")");
  res.manifest = dir / "patients.csv";
  OutputFiles files(record_files(record), o.force);
  const std::filesystem::path manifest_tmp = files.stage(res.manifest, kManifestColumns, true);  // locked before it is read

  // The manifest first (validated, id free), so that a refused import writes nothing.
  std::string text;
  std::vector<std::string> header{"patient_id", "age", "sex", "inputs", "measurements", "site"};
  const bool exists = std::filesystem::exists(res.manifest, ec);
  if (exists) {
    text = read_file_bytes(res.manifest);
    const Cohort c = parse_cohort(text, res.manifest.string(), dir);
    for (const auto& p : c.patients) {
      if (p.id == res.patient_id) {
        fail_at(res.manifest.string(), p.line,
                "patient_id " + res.patient_id + " is already in the manifest (choose another with --patient-id)");
      }
    }
    res.manifest_rows = c.patients.size();
    header = parse_csv(text, res.manifest.string()).header();
    if (!text.empty() && text.back() != '\n') text += '\n';
  } else {
    for (std::size_t k = 0; k < header.size(); ++k) text += (k ? "," : "") + header[k];
    text += '\n';
  }
  Patient p;
  p.id = res.patient_id;
  p.age = o.age;
  p.sex = o.sex;
  p.site = o.site;
  p.inputs_path = res.patient_id + "_inputs.csv";
  p.measurements_path = res.patient_id + "_measurements.csv";
  std::string row;
  for (std::size_t k = 0; k < header.size(); ++k) {
    const std::string& h = header[k];
    std::string cell;
    if (h == "patient_id") cell = p.id;
    else if (h == "age") cell = shortest(p.age);
    else if (h == "sex") cell = std::string(1, p.sex);
    else if (h == "inputs") cell = csv_quote(p.inputs_path.string());
    else if (h == "measurements") cell = csv_quote(p.measurements_path.string());
    else if (h == "site") cell = p.site;
    row += (k ? "," : "") + cell;  // optional columns (sigma_mmHg, p_ref_column) stay empty = absent
  }
  text += row + '\n';
  // The new manifest must parse (e.g. an id the manifest rules refuse) before anything is written.
  res.manifest_rows = parse_cohort(text, res.manifest.string(), dir).patients.size();

  res.inputs = dir / p.inputs_path;
  res.measurements = dir / p.measurements_path;
  write_inputs(files.stage(res.inputs, kInputsColumns), in);
  write_bp_readings(files.stage(res.measurements, kBpReadingsColumns), to_bp_readings(b));
  write_text(manifest_tmp, text);
  files.commit();  // the manifest last: its new row never points at missing files
  return res;
}

}  // namespace cvsid::data
