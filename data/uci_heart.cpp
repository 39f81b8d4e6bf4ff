#include "data/uci_heart.hpp"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <stdexcept>

#include "base/error.hpp"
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
  kThalrest = 33, kTpeakbps = 34, kTpeakbpd = 35, kTrestbpd = 37, kNum = 58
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
// The Hungarian file records no code but the peak bicycle workload in watts (kHungarianBike).
struct ProtocolDef {
  int code;        // UCI code; 0 for the Hungarian bicycle
  const char* name;
  const char* mode;  // exercise mode: treadmill, bicycle or arm ergometer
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
constexpr const char* kTreadmill = "treadmill";
constexpr const char* kBicycle = "bicycle";
constexpr const char* kArm = "arm ergometer";
constexpr ProtocolDef kProtocols[] = {
    {1, "Bruce", kTreadmill, 0, nullptr},           {2, "Kottus", kTreadmill, 0, nullptr},
    {3, "McHenry", kTreadmill, 180, mchenry},       {4, "fast Balke", kTreadmill, 0, nullptr},
    {5, "Balke", kTreadmill, 60, balke},            {6, "Naughton", kTreadmill, 120, naughton},
    {7, "bike 150 kpm/min", kBicycle, 180, bike},   {8, "bike 125 kpm/min", kBicycle, 180, bike},
    {9, "bike 100 kpm/min", kBicycle, 180, bike},   {10, "bike 75 kpm/min", kBicycle, 180, bike},
    {11, "bike 50 kpm/min", kBicycle, 180, bike},   {12, "arm ergometer", kArm, 0, nullptr}};
// Hungarian: `proto` holds the peak bicycle workload in watts (25-200, mostly multiples of 25).
// Measured on hungarian.data: proto = 25 W x ceil(thaldur / 3 min) for 265 of the 283 records
// with both, within one 25 W step for 282, i.e. stages of 25 W every 3 min from 25 W, `proto`
// the load of the stage reached. Watts, not kpm/min: 200 kpm/min (33 W) would not be a peak
// after 22 min. The time course is that of the UCI bicycle codes (increment 25 W).
constexpr ProtocolDef kHungarianBike{0, "bike 25 W", kBicycle, 180, bike};
constexpr double kBikeStepW = 25.0;
constexpr double kMaxBikeW = 400.0;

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
  // The protocol assumed for a record without proto: the one every record of that database
  // that has a proto carries (cleveland.data: all Bruce; hungarian.data: all bicycle workloads;
  // switzerland.data: all code 12). None for Long Beach VA (its file was not examined).
  const ProtocolDef* missing_proto;
};
// Cleveland keeps "UCI": the bundled results and docs name its patients UCI0001...
constexpr Database kDatabases[] = {{"cleveland", "cleveland", "UCI", &kProtocols[0]},
                                   {"hungarian", "hungarian", "HUN", &kHungarianBike},
                                   {"switzerland", "switzerland", "SWI", &kProtocols[11]},
                                   {"long-beach-va", "long-beach", "VAL", nullptr}};

const Database& database_of(const std::string& option, const std::filesystem::path& file) {
  if (!option.empty()) {
    for (const auto& d : kDatabases) {
      if (option == d.name) return d;
    }
    throw InputError("UciImportOptions: database=" + option +
                                " must be cleveland, hungarian, switzerland or long-beach-va");
  }
  std::string f = file.filename().string();
  for (char& c : f) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const auto& d : kDatabases) {
    if (f.find(d.match) != std::string::npos) return d;
  }
  return kDatabases[0];
}

// The protocol of one record: the code, the Hungarian workload or the database's default.
struct ProtocolChoice {
  const ProtocolDef* def = nullptr;  // null: skip with `why`
  bool assumed = false;              // proto was missing, def is the database's default
  double peak_w = std::nan("");      // recorded peak bicycle workload (W), Hungarian only
  std::string why;                   // skip reason, or the note of an imported record
};

ProtocolChoice choose_protocol(double proto, double thaldur, const Database& db, bool skip_missing) {
  ProtocolChoice c;
  if (proto == -9) {
    if (skip_missing || !db.missing_proto) {
      c.why = std::string("missing proto (attribute 28)") +
              (skip_missing ? " (--missing-proto skip)" : "; the " + std::string(db.name) + " database has no default protocol");
      return c;
    }
    c.def = db.missing_proto;
    c.assumed = true;
    c.why = "proto missing (attribute 28): assumed " + std::string(c.def->name) + " (" + c.def->mode +
            "), the protocol of every record of this database that has one";
    return c;
  }
  if (db.missing_proto == &kHungarianBike && proto > 12) {
    if (!(proto <= kMaxBikeW)) {
      c.why = "proto=" + shortest(proto) + " W is outside the bicycle workloads 13-" + shortest(kMaxBikeW) + " W";
      return c;
    }
    c.def = &kHungarianBike;
    c.peak_w = proto;
    const double reached = kBikeStepW * std::ceil(thaldur / 3.0 - 1e-9);
    if (thaldur > 0 && reached != proto) {
      c.why = "proto=" + shortest(proto) + " W but thaldur=" + shortest(thaldur) + " min of 3 min 25 W stages reaches " +
              shortest(reached) + " W; the time course follows thaldur";
    }
    return c;
  }
  c.def = protocol_of(proto);
  if (!c.def) {
    c.why = "protocol proto=" + shortest(proto) + " is not a UCI protocol code (1-12)" +
            (db.missing_proto == &kHungarianBike ? " or a bicycle workload (13-400 W)" : "");
  }
  return c;
}

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

void check_multiple(std::string_view field, double v, double dt) {
  const double n = v / dt;
  if (std::abs(n - std::round(n)) > 1e-9 * std::max(1.0, n)) {
    throw InputError("UciImportOptions: " + std::string(field) + "=" + shortest(v) +
                                " must be a whole number of dt_s=" + shortest(dt));
  }
}

constexpr const char* kReportHeader = "patient_id,status,reason";

struct ReportRow {
  std::string id;
  bool imported = false;
  std::string reason;  // skip reason, or a note on an imported record ("" = none)
};

void write_report(const std::filesystem::path& path, const std::vector<ReportRow>& rows) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  out << kReportHeader << '\n';
  for (const auto& r : rows) {
    out << csv_quote(r.id) << ',' << (r.imported ? "imported" : "skipped") << ',' << csv_quote(r.reason) << '\n';
  }
  out.close();
  if (!out) fail_write(path.string());
}

// Inputs on the grid: rest, the protocol's exercise, exponential recovery (see the header).
InputSeries exercise_inputs(const UciImportOptions& o, const ProtocolDef& proto, double hr0, double hr1, double ramp) {
  InputSeries in;
  const double t_peak = o.rest_s + ramp;
  // Workload during exercise: a ramp, or the stage's intensity over that of the last stage
  // reached (the one holding t_peak), so w = 1 at peak as with the ramp.
  auto stage_at = [&](double t) {
    return static_cast<int>(std::floor((t - o.rest_s) / proto.stage_s * (1.0 - 1e-12)));
  };
  const double peak_intensity = proto.intensity ? proto.intensity(stage_at(t_peak)) : 1.0;
  auto exercise_w = [&](double t) {
    if (!proto.intensity) return (t - o.rest_s) / ramp;
    return proto.intensity(std::max(0, stage_at(t))) / peak_intensity;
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
      w = exercise_w(t);
      hr = hr0 + (hr1 - hr0) * w;
    } else {
      hr = hr0 + (hr1 - hr0) * std::exp(-(t - t_peak) / o.hr_recovery_tau_s);
      w = std::exp(-(t - t_peak) / o.workload_recovery_tau_s);
    }
    in.time_s.push_back(t);
    in.hr_bpm.push_back(hr);
    in.workload.push_back(w);
  }
  return in;
}

// The first plausibility rule a record breaks (header comment), "" if none.
std::string implausible(const UciRecord& r, double ramp) {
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
  rule(ramp > 0, "thaldur=" + shortest(dur) + " min is shorter than one grid step");
  return bad;
}

}  // namespace

void UciImportOptions::validate() const {
  auto pos = [](std::string_view f, double v) {
    if (!(std::isfinite(v) && v > 0.0)) {
      throw InputError("UciImportOptions: " + std::string(f) + "=" + shortest(v) +
                                  " must be finite and > 0");
    }
  };
  pos("rest_s", rest_s);
  pos("recovery_s", recovery_s);
  pos("hr_recovery_tau_s", hr_recovery_tau_s);
  pos("workload_recovery_tau_s", workload_recovery_tau_s);
  pos("dt_s", dt_s);
  if (!(rest_reading_s >= 0.0 && rest_reading_s <= rest_s)) {
    throw InputError("UciImportOptions: rest_reading_s=" + shortest(rest_reading_s) +
                                " must be within [0, rest_s=" + shortest(rest_s) + "]");
  }
  // Bounds keep the grid size sane (a day of rest or recovery at 1 ms is 8.6e7 samples).
  for (const auto& [f, v] : std::initializer_list<std::pair<const char*, double>>{{"rest_s", rest_s}, {"recovery_s", recovery_s}}) {
    if (v > 86400.0) {
      throw InputError("UciImportOptions: " + std::string(f) + "=" + shortest(v) + " must be <= 86400 s");
    }
  }
  if (dt_s < 1e-3) {
    throw InputError("UciImportOptions: dt_s=" + shortest(dt_s) + " must be >= 0.001 s");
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
  std::vector<ReportRow> report;
  std::map<long, std::size_t> seen;  // id -> line

  for (const UciRecord& r : recs) {
    std::string id;
    auto skip = [&](const std::string& why) {
      const std::string reason = src + ":" + std::to_string(r.line) + ": " + why;
      sum.skips.push_back({id, reason});
      report.push_back({id, false, reason});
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

    // A missing proto alone has a rule of its own (choose_protocol); with others it is listed.
    std::string missing;
    bool other_missing = false;
    for (const auto& u : kUsed) {
      if (r.attr(u.attr) == -9) {
        missing += (missing.empty() ? "" : ", ") + std::string(u.name) + " (attribute " + std::to_string(u.attr) + ")";
        other_missing = other_missing || u.attr != kProto;
      }
    }
    if (other_missing) {
      skip("missing " + missing);
      continue;
    }
    const ProtocolChoice proto = choose_protocol(r.attr(kProto), r.attr(kThaldur), db, o.missing_proto == MissingProto::skip);
    if (!proto.def) {
      skip(proto.why);
      continue;
    }
    const double ramp = std::round(60.0 * r.attr(kThaldur) / o.dt_s) * o.dt_s;
    if (const std::string bad = implausible(r, ramp); !bad.empty()) {
      skip(bad);
      continue;
    }
    const double hr0 = r.attr(kThalrest), hr1 = r.attr(kThalach);
    InputSeries in = exercise_inputs(o, *proto.def, hr0, hr1, ramp);
    in.source = id;
    BpReadings m;
    m.time_s = {o.rest_reading_s, o.rest_s + ramp};
    m.sbp_mmHg = {r.attr(kTrestbps), r.attr(kTpeakbps)};
    m.dbp_mmHg = {r.attr(kTrestbpd), r.attr(kTpeakbpd)};

    Patient p;
    p.id = id;
    p.age = r.attr(kAge);
    p.sex = r.attr(kSex) == 1 ? 'M' : 'F';
    p.inputs_path = id + "_inputs.csv";
    p.measurements_path = id + "_measurements.csv";
    p.site = "ao";
    p.line = r.line;
    // num is not needed for the fit: a missing or impossible class leaves its cell empty.
    const double num = r.attr(kNum);
    const bool num_ok = num >= 0 && num <= 4 && num == std::floor(num);
    std::string note = proto.why;
    if (num != -9 && !num_ok) note += (note.empty() ? "" : "; ") + ("num=" + shortest(num) + " is not a class 0-4: left empty");
    p.extra = {db.name,
               proto.def->name,
               proto.def->mode,
               proto.assumed ? "1" : "0",
               std::isnan(proto.peak_w) ? std::string() : shortest(proto.peak_w),
               shortest(r.attr(kThaldur)),
               shortest(hr1),
               shortest(hr0),
               num_ok ? shortest(num) : std::string()};
    ++sum.by_protocol[proto.def->name];
    ++sum.by_mode[proto.def->mode];
    write_inputs(files.stage(out_dir / p.inputs_path, kInputsColumns), in);
    write_bp_readings(files.stage(out_dir / p.measurements_path, kBpReadingsColumns), m);
    patients.push_back(std::move(p));
    if (!note.empty()) {
      note = src + ":" + std::to_string(r.line) + ": " + note;
      sum.notes.push_back({id, note});
    }
    report.push_back({id, true, note});
  }
  sum.imported = patients.size();
  sum.skipped = sum.skips.size();
  write_report(report_tmp, report);
  if (patients.empty()) {
    files.commit_one(sum.report);  // the reasons; the previous manifest and patient files stay
    fail_file(src, "no record could be imported (" + std::to_string(sum.skipped) + " skipped; see " +
                       sum.report.string() + ")");
  }
  write_cohort(manifest_tmp, patients, {std::begin(kUciColumns), std::end(kUciColumns)});
  files.commit();
  return sum;
}

}  // namespace cvsid::data
