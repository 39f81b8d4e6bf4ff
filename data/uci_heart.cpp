#include "data/uci_heart.hpp"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <stdexcept>

#include "core/error.hpp"
#include "data/bp_csv.hpp"
#include "data/cohort.hpp"
#include "data/csv.hpp"
#include "data/output_files.hpp"

namespace cvsid::data {

namespace {

constexpr std::size_t kValues = 75;  // attribute 76 is the terminator word "name"

// Attribute numbers (1-based, as in the UCI documentation).
enum Attr : int {
  kId = 1, kAge = 3, kSex = 4, kTrestbps = 10, kProto = 28, kThaldur = 29, kThalach = 32,
  kThalrest = 33, kTpeakbps = 34, kTpeakbpd = 35, kTrestbpd = 37
};

struct Used {
  int attr;
  const char* name;
};
constexpr Used kUsed[] = {{kId, "id"},           {kAge, "age"},           {kSex, "sex"},
                          {kTrestbps, "trestbps"}, {kProto, "proto"},       {kThaldur, "thaldur"},
                          {kThalach, "thalach"},   {kThalrest, "thalrest"}, {kTpeakbps, "tpeakbps"},
                          {kTpeakbpd, "tpeakbpd"}, {kTrestbpd, "trestbpd"}};

// Exercise protocols by UCI `proto` code (heart-disease.names). Intensity per stage: treadmill
// stages by the ACSM walking equation VO2 = 3.5 + 0.1 v + 1.8 v g (ml/kg/min; v in m/min, g
// grade as a fraction; ACSM's Guidelines for Exercise Testing and Prescription), ergometer
// stages by their work rate. Stage definitions (data/README.md gives the sources):
//   3 McHenry   3 min stages: 2.0 mph 3 %, then 3.3 mph at 6, 9, 12, ... % (+3 % a stage)
//   5 Balke     1 min stages at 3.3 mph: 0 %, 2 %, then +1 % a minute
//   6 Naughton  2 min stages at 2.0 mph: 0 %, then +3.5 % a stage
//   7-11 bicycle, increments of 150/125/100/75/50 kpm/min: 3 min stages at 1, 2, 3, ... x the
//        increment (stage length a project choice: the documentation gives none)
//   1 Bruce, 2 Kottus, 4 fast Balke, 12 arm ergometer: linear ramp 0 -> 1 over the test (the
//        Bruce mapping; for 2 and 4 no stage table could be verified, the arm ergometer's
//        increments are not documented).
struct ProtocolDef {
  int code;
  const char* name;
  double stage_s;  // 0 = linear ramp
  double (*intensity)(int stage);  // stage 0, 1, ... (nullptr for a ramp)
};
constexpr double kMphToMpm = 26.8224;
double acsm_walk(double mph, double grade_pct) {
  const double v = mph * kMphToMpm;
  return 3.5 + 0.1 * v + 1.8 * v * grade_pct / 100.0;
}
double mchenry(int k) { return k == 0 ? acsm_walk(2.0, 3.0) : acsm_walk(3.3, 3.0 + 3.0 * k); }
double balke(int k) { return acsm_walk(3.3, k == 0 ? 0.0 : 1.0 + k); }
double naughton(int k) { return acsm_walk(2.0, 3.5 * k); }
double bike(int k) { return 1.0 + k; }  // multiples of the increment: the increment cancels in w
constexpr ProtocolDef kProtocols[] = {
    {1, "Bruce", 0, nullptr},          {2, "Kottus", 0, nullptr},       {3, "McHenry", 180, mchenry},
    {4, "fast Balke", 0, nullptr},     {5, "Balke", 60, balke},         {6, "Naughton", 120, naughton},
    {7, "bike 150 kpm/min", 180, bike}, {8, "bike 125 kpm/min", 180, bike}, {9, "bike 100 kpm/min", 180, bike},
    {10, "bike 75 kpm/min", 180, bike}, {11, "bike 50 kpm/min", 180, bike}, {12, "arm ergometer", 0, nullptr}};

const ProtocolDef* protocol_of(double code) {
  for (const auto& p : kProtocols) {
    if (code == p.code) return &p;
  }
  return nullptr;
}

struct Database {
  const char* name;    // --database value
  const char* match;   // file-name fragment that selects it
  const char* prefix;  // patient id prefix
};
// Cleveland keeps "UCI": the bundled results and docs name its patients UCI0001...
constexpr Database kDatabases[] = {{"cleveland", "cleveland", "UCI"},
                                   {"hungarian", "hungarian", "HUN"},
                                   {"switzerland", "switzerland", "SWI"},
                                   {"long-beach-va", "long-beach", "VAL"}};

const Database& database_of(const std::string& option, const std::filesystem::path& file) {
  if (!option.empty()) {
    for (const auto& d : kDatabases) {
      if (option == d.name) return d;
    }
    throw std::invalid_argument("UciImportOptions: database=" + option +
                                " must be cleveland, hungarian, switzerland or long-beach-va");
  }
  std::string f = file.filename().string();
  for (char& c : f) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const auto& d : kDatabases) {
    if (f.find(d.match) != std::string::npos) return d;
  }
  return kDatabases[0];
}

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

void check_multiple(std::string_view field, double v, double dt) {
  const double n = v / dt;
  if (std::abs(n - std::round(n)) > 1e-9 * std::max(1.0, n)) {
    throw std::invalid_argument("UciImportOptions: " + std::string(field) + "=" + shortest(v) +
                                " must be a whole number of dt_s=" + shortest(dt));
  }
}

constexpr const char* kReportHeader = "patient_id,status,reason";

void write_report(const std::filesystem::path& path,
                  const std::vector<std::pair<std::string, std::string>>& rows) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  out << kReportHeader << '\n';
  for (const auto& [id, reason] : rows) {
    out << csv_quote(id) << ',' << (reason.empty() ? "imported" : "skipped") << ','
        << csv_quote(reason) << '\n';
  }
  out.close();
  if (!out) fail_write(path.string());
}

}  // namespace

void UciImportOptions::validate() const {
  auto pos = [](std::string_view f, double v) {
    if (!(std::isfinite(v) && v > 0.0)) {
      throw std::invalid_argument("UciImportOptions: " + std::string(f) + "=" + shortest(v) +
                                  " must be finite and > 0");
    }
  };
  pos("rest_s", rest_s);
  pos("recovery_s", recovery_s);
  pos("hr_recovery_tau_s", hr_recovery_tau_s);
  pos("workload_recovery_tau_s", workload_recovery_tau_s);
  pos("dt_s", dt_s);
  if (!(rest_reading_s >= 0.0 && rest_reading_s <= rest_s)) {
    throw std::invalid_argument("UciImportOptions: rest_reading_s=" + shortest(rest_reading_s) +
                                " must be within [0, rest_s=" + shortest(rest_s) + "]");
  }
  // Bounds keep the grid size sane (a day of rest or recovery at 1 ms is 8.6e7 samples).
  for (const auto& [f, v] : std::initializer_list<std::pair<const char*, double>>{{"rest_s", rest_s}, {"recovery_s", recovery_s}}) {
    if (v > 86400.0) {
      throw std::invalid_argument("UciImportOptions: " + std::string(f) + "=" + shortest(v) + " must be <= 86400 s");
    }
  }
  if (dt_s < 1e-3) {
    throw std::invalid_argument("UciImportOptions: dt_s=" + shortest(dt_s) + " must be >= 0.001 s");
  }
  check_multiple("rest_s", rest_s, dt_s);
  check_multiple("recovery_s", recovery_s, dt_s);
}

std::vector<UciRecord> parse_uci_records(std::string_view text, std::string_view source) {
  if (text.empty()) fail_file(source, "file is empty");
  if (const auto off = find_binary_byte(text)) {
    fail_at(source, 1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + *off, '\n')),
            "file looks binary (byte at offset " + std::to_string(*off) + ")");
  }
  // The 14-attribute processed files (processed.*.data) are comma-separated: refuse them with
  // the reason rather than as 0 importable records.
  if (const auto nl = text.find('\n'); text.substr(0, nl).find(',') != std::string_view::npos) {
    fail_at(source, 1, "comma-separated: this is the 14-attribute processed format, which has no exercise "
                       "blood pressure or protocol; import the 76-attribute file (e.g. hungarian.data)");
  }
  std::vector<UciRecord> recs;
  UciRecord cur;
  bool open = false;
  std::size_t line = 1, i = 0;
  while (i < text.size()) {
    if (is_space(text[i])) {
      if (text[i] == '\n') ++line;
      ++i;
      continue;
    }
    const std::size_t s = i;
    while (i < text.size() && !is_space(text[i])) ++i;
    const std::string_view tok = text.substr(s, i - s);
    if (!open) {
      cur = UciRecord{};
      cur.line = line;
      open = true;
    }
    if (tok == "name") {
      if (cur.error.empty() && cur.values.size() != kValues) {
        cur.error = "record has " + std::to_string(cur.values.size()) + " values before 'name', expected " +
                    std::to_string(kValues);
      }
      recs.push_back(std::move(cur));
      open = false;
      continue;
    }
    double v = 0.0;
    const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (cur.error.empty() && (r.ec != std::errc() || r.ptr != tok.data() + tok.size() || !std::isfinite(v))) {
      cur.error = "value '" + std::string(tok.substr(0, 40)) + "' (attribute " +
                  std::to_string(cur.values.size() + 1) + ", line " + std::to_string(line) +
                  ") is not a number";
    }
    cur.values.push_back(v);
  }
  if (open) {
    cur.error = "record ends without 'name' (file truncated?)";
    recs.push_back(std::move(cur));
  }
  if (recs.empty()) fail_file(source, "no records (file has only blank space)");
  return recs;
}

UciImportSummary import_uci_heart(const std::filesystem::path& data_file,
                                  const std::filesystem::path& out_dir,
                                  const UciImportOptions& o) {
  o.validate();
  const std::string src = data_file.string();
  const auto recs = parse_uci_records(read_file_bytes(data_file), src);

  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) fail_file(out_dir.string(), "cannot create output directory (" + ec.message() + ")");

  const Database& db = database_of(o.database, data_file);
  UciImportSummary sum;
  sum.database = db.name;
  sum.records = recs.size();
  sum.manifest = out_dir / "patients.csv";
  sum.report = out_dir / "import_report.csv";
  // Every file goes through `files` (data/output_files.hpp): the manifest's lock covers the
  // directory, and nothing replaces a previous import's file until all are written.
  OutputFiles files({src}, o.force);
  const std::filesystem::path manifest_tmp = files.stage(sum.manifest, kManifestColumns, true);
  const std::filesystem::path report_tmp = files.stage(sum.report, kReportHeader);
  std::vector<Patient> patients;
  std::vector<std::pair<std::string, std::string>> report;  // (id, reason or "")
  std::map<long, std::size_t> seen;                         // id -> line

  for (const UciRecord& r : recs) {
    std::string id;
    auto skip = [&](const std::string& why) {
      const std::string reason = src + ":" + std::to_string(r.line) + ": " + why;
      sum.skips.push_back({id, reason});
      report.emplace_back(id, reason);
    };
    // The id first, so that even a malformed record is reported under its patient when possible.
    if (!r.values.empty() && r.values[0] >= 1 && r.values[0] <= 9999 && r.values[0] == std::floor(r.values[0])) {
      char buf[16];
      std::snprintf(buf, sizeof buf, "%s%04ld", db.prefix, static_cast<long>(r.values[0]));
      id = buf;
    }
    if (!r.error.empty()) {
      skip(r.error);
      continue;
    }
    if (id.empty()) {
      skip("id=" + shortest(r.attr(kId)) + " must be an integer 1-9999");
      continue;
    }
    const long nid = static_cast<long>(r.attr(kId));
    if (const auto it = seen.find(nid); it != seen.end()) {
      skip("duplicate id " + std::to_string(nid) + " (also at line " + std::to_string(it->second) + ")");
      continue;
    }
    seen.emplace(nid, r.line);

    std::string missing;
    for (const auto& u : kUsed) {
      if (r.attr(u.attr) == -9) {
        missing += (missing.empty() ? "" : ", ") + std::string(u.name) + " (attribute " + std::to_string(u.attr) + ")";
      }
    }
    if (!missing.empty()) {
      skip("missing " + missing);
      continue;
    }
    const ProtocolDef* proto = protocol_of(r.attr(kProto));
    if (!proto) {
      skip("protocol proto=" + shortest(r.attr(kProto)) + " is not a UCI protocol code (1-12)");
      continue;
    }
    const double age = r.attr(kAge), sex = r.attr(kSex);
    const double rs = r.attr(kTrestbps), rd = r.attr(kTrestbpd);
    const double ps = r.attr(kTpeakbps), pd = r.attr(kTpeakbpd);
    const double hr0 = r.attr(kThalrest), hr1 = r.attr(kThalach), dur = r.attr(kThaldur);
    std::string bad;
    auto rule = [&](bool ok, const std::string& what) {
      if (!ok && bad.empty()) bad = what;
    };
    rule(age >= 0 && age <= 120, "age=" + shortest(age) + " is outside 0-120 years");
    rule(sex == 0 || sex == 1, "sex=" + shortest(sex) + " must be 0 or 1");
    using Named = std::pair<double, const char*>;
    for (const auto& [v, n] : std::initializer_list<Named>{{rs, "trestbps"}, {rd, "trestbpd"}, {ps, "tpeakbps"}, {pd, "tpeakbpd"}}) {
      rule(v > 0 && v <= 300, std::string(n) + "=" + shortest(v) + " is outside (0, 300] mmHg");
    }
    rule(rs > rd, "resting SBP <= DBP (trestbps=" + shortest(rs) + ", trestbpd=" + shortest(rd) + ")");
    rule(ps > pd, "peak SBP <= DBP (tpeakbps=" + shortest(ps) + ", tpeakbpd=" + shortest(pd) + ")");
    rule(hr0 >= 20 && hr0 <= 250, "thalrest=" + shortest(hr0) + " is outside 20-250 bpm");
    rule(hr1 >= 20 && hr1 <= 250, "thalach=" + shortest(hr1) + " is outside 20-250 bpm");
    rule(hr1 > hr0, "peak HR thalach=" + shortest(hr1) + " is not above resting HR thalrest=" + shortest(hr0));
    rule(dur > 0 && dur <= 30, "thaldur=" + shortest(dur) + " is outside (0, 30] min");
    const double ramp = std::round(60.0 * dur / o.dt_s) * o.dt_s;
    rule(ramp > 0, "thaldur=" + shortest(dur) + " min is shorter than one grid step");
    if (!bad.empty()) {
      skip(bad);
      continue;
    }

    // Inputs on the grid: rest, the protocol's exercise, exponential recovery (see the header).
    InputSeries in;
    in.source = id;
    const double t_peak = o.rest_s + ramp;
    // Workload during exercise: a ramp, or the stage's intensity over that of the last stage
    // reached (the one holding t_peak), so w = 1 at peak as with the ramp.
    auto stage_at = [&](double t) {
      return static_cast<int>(std::floor((t - o.rest_s) / proto->stage_s * (1.0 - 1e-12)));
    };
    const double peak_intensity = proto->intensity ? proto->intensity(stage_at(t_peak)) : 1.0;
    auto exercise_w = [&](double t) {
      if (!proto->intensity) return (t - o.rest_s) / ramp;
      return proto->intensity(std::max(0, stage_at(t))) / peak_intensity;
    };
    const double t_end = t_peak + o.recovery_s;
    const long n = std::lround(t_end / o.dt_s);
    for (long k = 0; k <= n; ++k) {
      const double t = (k == n) ? t_end : static_cast<double>(k) * o.dt_s;
      double hr, w;
      if (t <= o.rest_s) {
        hr = hr0;
        w = 0.0;
      } else if (t <= t_peak) {
        const double f = exercise_w(t);
        hr = hr0 + (hr1 - hr0) * f;
        w = f;
      } else {
        hr = hr0 + (hr1 - hr0) * std::exp(-(t - t_peak) / o.hr_recovery_tau_s);
        w = std::exp(-(t - t_peak) / o.workload_recovery_tau_s);
      }
      in.time_s.push_back(t);
      in.hr_bpm.push_back(hr);
      in.workload.push_back(w);
    }
    BpReadings m;
    m.time_s = {o.rest_reading_s, t_peak};
    m.sbp_mmHg = {rs, ps};
    m.dbp_mmHg = {rd, pd};

    Patient p;
    p.id = id;
    p.age = age;
    p.sex = sex == 1 ? 'M' : 'F';
    p.inputs_path = id + "_inputs.csv";
    p.measurements_path = id + "_measurements.csv";
    p.site = "ao";
    p.line = r.line;
    ++sum.by_protocol[proto->name];
    write_inputs(files.stage(out_dir / p.inputs_path, kInputsColumns), in);
    write_bp_readings(files.stage(out_dir / p.measurements_path, kBpReadingsColumns), m);
    patients.push_back(std::move(p));
    report.emplace_back(id, "");
  }
  sum.imported = patients.size();
  sum.skipped = sum.skips.size();
  write_report(report_tmp, report);
  if (patients.empty()) {
    files.commit_one(sum.report);  // the reasons; the previous manifest and patient files stay
    fail_file(src, "no record could be imported (" + std::to_string(sum.skipped) + " skipped; see " +
                       sum.report.string() + ")");
  }
  write_cohort(manifest_tmp, patients);
  files.commit();
  return sum;
}

}  // namespace cvsid::data
