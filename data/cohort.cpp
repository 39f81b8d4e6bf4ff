#include "data/cohort.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <stdexcept>

#include "base/error.hpp"
#include "base/limits.hpp"
#include "data/csv.hpp"

namespace cvsid::data {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Patient ids become HDF5 group names (/fit/traces/<id>) and file-name stems, so '/' and
// leading dots are ruled out here rather than failing later in results/.
bool valid_id(std::string_view id) {
  if (id.empty() || id.size() > 64 || id.front() == '.') return false;
  for (char c : id) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-' || c == '.';
    if (!ok) return false;
  }
  return true;
}

std::filesystem::path resolve(const std::filesystem::path& base, std::string_view cell) {
  std::filesystem::path p{std::string(cell)};
  if (p.is_absolute() || base.empty()) return p.lexically_normal();
  return (base / p).lexically_normal();
}

}  // namespace

Cohort parse_cohort(std::string_view text, std::string source,
                    const std::filesystem::path& base_dir) {
  const CsvTable t = parse_csv(text, std::move(source));
  static constexpr std::array<CsvColumn, 8> kSpec{{{"patient_id"},
                                                  {"age"},
                                                  {"sex"},
                                                  {"inputs"},
                                                  {"measurements"},
                                                  {"site"},
                                                  {"sigma_mmHg", false},
                                                  {"p_ref_column", false}}};
  std::vector<std::size_t> extra;
  const auto col = t.match_columns(kSpec, &extra);
  if (t.row_count() == 0) t.fail_file("no patients (manifest has a header but no rows)");

  Cohort c;
  c.source = t.source();
  for (std::size_t k : extra) c.extra_columns.push_back(t.header()[k]);
  std::map<std::string, std::size_t, std::less<>> seen;  // id -> line
  for (std::size_t r = 0; r < t.row_count(); ++r) {
    Patient p;
    p.line = t.line(r);
    p.id = std::string(t.cell(r, *col[0]));
    if (p.id.empty()) t.fail(r, "empty patient_id");
    if (!valid_id(p.id)) {
      t.fail(r, "patient_id='" + p.id +
                    "' may contain only letters, digits, '_', '-', '.' (not first), at most 64");
    }
    if (const auto it = seen.find(p.id); it != seen.end()) {
      t.fail(r, "duplicate patient_id " + p.id + " (also at line " + std::to_string(it->second) + ")");
    }
    seen.emplace(p.id, p.line);

    p.age = t.number_in(r, *col[1], 0.0, 120.0, "0-120 years");
    const std::string_view sex = t.cell(r, *col[2]);
    if (sex != "M" && sex != "F") t.fail(r, "sex='" + std::string(sex) + "' must be M or F");
    p.sex = sex.front();
    for (int k : {3, 4}) {
      if (t.cell(r, *col[k]).empty()) t.fail(r, "empty " + std::string(kSpec[k].name) + " path");
    }
    p.inputs_path = resolve(base_dir, t.cell(r, *col[3]));
    p.measurements_path = resolve(base_dir, t.cell(r, *col[4]));
    p.site = std::string(t.cell(r, *col[5]));
    if (!is_site(p.site)) t.fail(r, "site='" + p.site + "' must be ao or sa");

    p.sigma_mmHg = kNaN;
    if (col[6] && !t.cell(r, *col[6]).empty()) {
      p.sigma_mmHg = t.number(r, *col[6]);
      if (!limits::plausible_sigma(p.sigma_mmHg)) {
        t.fail(r, "sigma_mmHg=" + std::string(t.cell(r, *col[6])) + " " + limits::kSigmaRule);
      }
    }
    if (col[7]) {
      p.p_ref_column = std::string(t.cell(r, *col[7]));
      if (!p.p_ref_column.empty() && p.p_ref_column != "sbp_mmHg" &&
          p.p_ref_column != "dbp_mmHg" && p.p_ref_column != "map_mmHg") {
        t.fail(r, "p_ref_column='" + p.p_ref_column + "' must be sbp_mmHg, dbp_mmHg or map_mmHg");
      }
    }
    for (std::size_t k : extra) p.extra.emplace_back(t.cell(r, k));
    c.patients.push_back(std::move(p));
  }
  return c;
}

std::vector<double> numeric_column(const Cohort& cohort, std::string_view name, std::string_view why) {
  const auto it = std::find(cohort.extra_columns.begin(), cohort.extra_columns.end(), name);
  if (it == cohort.extra_columns.end()) {
    std::string known;
    for (const auto& n : cohort.extra_columns) known += (known.empty() ? "" : ", ") + n;
    fail_file(cohort.source, "column '" + std::string(name) + "' is not in the manifest (extra columns: " +
                                 (known.empty() ? "none" : known) + ")");
  }
  const auto k = static_cast<std::size_t>(it - cohort.extra_columns.begin());
  std::vector<double> out;
  out.reserve(cohort.patients.size());
  for (const Patient& p : cohort.patients) {
    const std::string_view cell = p.extra.at(k);
    if (cell.empty()) {
      out.push_back(kNaN);
      continue;
    }
    // The manifest reader's number rule (one leading '+' allowed, finite, the whole cell).
    const std::string_view digits = cell.front() == '+' ? cell.substr(1) : cell;
    double v = kNaN;
    const auto r = std::from_chars(digits.data(), digits.data() + digits.size(), v);
    if (r.ec != std::errc() || r.ptr != digits.data() + digits.size() || !std::isfinite(v)) {
      fail_at(cohort.source, p.line, "column " + std::string(name) + "='" + std::string(cell) +
                                         "' is not a number (" + std::string(why) + ")");
    }
    out.push_back(v);
  }
  return out;
}

Cohort read_cohort(const std::filesystem::path& manifest_path) {
  return parse_cohort(read_file_bytes(manifest_path), manifest_path.string(),
                      manifest_path.parent_path());
}

void require_files_inside(const Cohort& c, const std::filesystem::path& manifest_path, const std::string& opt_in) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path base = fs::weakly_canonical(fs::absolute(manifest_path, ec).parent_path(), ec);
  for (const Patient& p : c.patients)
    for (auto [column, file] : {std::pair{"inputs", &p.inputs_path}, std::pair{"measurements", &p.measurements_path}}) {
      const fs::path real = fs::weakly_canonical(fs::absolute(*file, ec), ec);
      const fs::path rel = real.lexically_relative(base);
      if (rel.empty() || *rel.begin() == "..")
        throw InputError(c.source + ":" + std::to_string(p.line) + ": " + column + "=" + file->string() +
                         ": outside the manifest's folder " + base.string() + " (" + opt_in + " allows it)");
    }
}

InputSeries parse_inputs(std::string_view text, std::string source) {
  const CsvTable t = parse_csv(text, std::move(source));
  static constexpr std::array<CsvColumn, 3> kSpec{{{"time_s"}, {"hr_bpm"}, {"workload"}}};
  const auto col = t.match_columns(kSpec);
  if (t.row_count() == 0) t.fail_file("no data rows (need at least one input sample)");
  InputSeries s;
  s.source = t.source();
  s.hr_bpm.resize(t.row_count());
  s.workload.resize(t.row_count());
  for (std::size_t r = 0; r < t.row_count(); ++r) {
    s.hr_bpm[r] = t.number_in(r, *col[1], 20.0, 250.0, "20-250 bpm");
    s.workload[r] = t.number_in(r, *col[2], 0.0, 1.0, "[0,1]");
  }
  s.time_s = t.increasing_column(*col[0]);
  return s;
}

InputSeries read_inputs(const std::filesystem::path& path) {
  return parse_inputs(read_file_bytes(path), path.string());
}

PrefSeries parse_pref(std::string_view text, std::string source) {
  const CsvTable t = parse_csv(text, std::move(source));
  static constexpr std::array<CsvColumn, 2> kSpec{{{"time_s"}, {"p_ref_mmHg"}}};
  const auto col = t.match_columns(kSpec);
  if (t.row_count() == 0) t.fail_file("no data rows (need at least one P_ref sample)");
  PrefSeries s;
  s.source = t.source();
  s.p_ref_mmHg.resize(t.row_count());
  for (std::size_t r = 0; r < t.row_count(); ++r) {
    s.p_ref_mmHg[r] = t.number_in(r, *col[1], 0.0, 300.0, "0-300 mmHg");
  }
  s.time_s = t.increasing_column(*col[0]);
  return s;
}

PrefSeries read_pref(const std::filesystem::path& path) {
  return parse_pref(read_file_bytes(path), path.string());
}

PrefSeries pref_from_readings(const BpReadings& readings, std::string_view p_ref_column) {
  const bool sbp = p_ref_column == "sbp_mmHg", dbp = p_ref_column == "dbp_mmHg",
             map = p_ref_column == "map_mmHg";
  if (!sbp && !dbp && !map) {
    fail_file(readings.source, "p_ref_column='" + std::string(p_ref_column) +
                                   "' must be sbp_mmHg, dbp_mmHg or map_mmHg");
  }
  PrefSeries p;
  p.source = readings.source + " (" + std::string(p_ref_column) + ")";
  for (std::size_t i = 0; i < readings.time_s.size(); ++i) {
    const double s = readings.sbp_mmHg[i], d = readings.dbp_mmHg[i];
    const double v = sbp ? s : dbp ? d : d + (s - d) / 3.0;
    if (std::isnan(v)) continue;
    p.time_s.push_back(readings.time_s[i]);
    p.p_ref_mmHg.push_back(v);
  }
  if (p.time_s.empty()) {
    fail_file(readings.source, "no row has the readings " + std::string(p_ref_column) + " needs");
  }
  return p;
}

void check_patient_data(const PatientData& d) {
  const double t0 = d.inputs.time_s.front(), t1 = d.inputs.time_s.back();
  const auto& tm = d.measurements.time_s;
  // BpReadings keeps no line numbers; its times are strictly increasing, so the time names
  // the row unambiguously.
  if (tm.front() < t0) {
    fail_file(d.measurements.source, "reading at time_s=" + shortest(tm.front()) +
                                         " is before the first input time " + shortest(t0) +
                                         " s of " + d.inputs.source);
  }
  if (tm.back() > t1) {
    fail_file(d.measurements.source, "reading at time_s=" + shortest(tm.back()) +
                                         " is after the last input time " + shortest(t1) +
                                         " s of " + d.inputs.source);
  }
}

PatientData load_patient(const Patient& patient, std::string_view manifest_source) {
  const std::string who = "patient " + patient.id + " (" +
                          (manifest_source.empty() ? std::string("manifest") : std::string(manifest_source)) +
                          ":" + std::to_string(patient.line) + "): ";
  try {
    PatientData d;
    d.inputs = read_inputs(patient.inputs_path);
    BpReadOptions opt;
    opt.allow_missing = true;
    d.measurements = read_bp_readings(patient.measurements_path, opt);
    check_patient_data(d);
    if (!patient.p_ref_column.empty()) pref_from_readings(d.measurements, patient.p_ref_column);
    return d;
  } catch (const InputError& e) {
    throw InputError(who + e.what());
  }
}

std::vector<PatientLoad> load_patients(const Cohort& cohort) {
  std::vector<PatientLoad> out(cohort.patients.size());
  for (std::size_t i = 0; i < cohort.patients.size(); ++i) {
    try {
      out[i].data = load_patient(cohort.patients[i], cohort.source);
    } catch (const InputError& e) {
      out[i].error = e.what();
    }
  }
  return out;
}

void write_inputs(const std::filesystem::path& path, const InputSeries& s) {
  // Columns of unequal length are the caller's bug, not the user's input: std::invalid_argument.
  if (s.hr_bpm.size() != s.time_s.size() || s.workload.size() != s.time_s.size()) {
    throw std::invalid_argument("write_inputs: time_s, hr_bpm, workload differ in length");
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  out << kInputsColumns << '\n';
  for (std::size_t i = 0; i < s.time_s.size(); ++i) {
    out << shortest(s.time_s[i]) << ',' << shortest(s.hr_bpm[i]) << ','
        << shortest(s.workload[i]) << '\n';
  }
  out.close();
  if (!out) fail_write(path.string());
}

void write_cohort(const std::filesystem::path& path, const std::vector<Patient>& patients,
                  const std::vector<std::string>& extra_columns) {
  bool sigma = false, pref = false;
  for (const auto& p : patients) {
    sigma = sigma || !std::isnan(p.sigma_mmHg);
    pref = pref || !p.p_ref_column.empty();
    if (p.extra.size() != extra_columns.size()) {  // the caller's tables disagree: a programming error
      throw std::invalid_argument("write_cohort: patient " + p.id + " has " + std::to_string(p.extra.size()) +
                                  " extra cells for " + std::to_string(extra_columns.size()) + " extra columns");
    }
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  out << kManifestColumns << (sigma ? ",sigma_mmHg" : "")
      << (pref ? ",p_ref_column" : "");
  for (const auto& n : extra_columns) out << ',' << csv_quote(n);
  out << '\n';
  for (const auto& p : patients) {
    out << p.id << ',' << shortest(p.age) << ',' << p.sex << ',' << csv_quote(p.inputs_path.string())
        << ',' << csv_quote(p.measurements_path.string()) << ',' << p.site;
    if (sigma) out << ',' << (std::isnan(p.sigma_mmHg) ? std::string() : shortest(p.sigma_mmHg));
    if (pref) out << ',' << p.p_ref_column;
    for (const auto& cell : p.extra) out << ',' << csv_quote(cell);
    out << '\n';
  }
  out.close();
  if (!out) fail_write(path.string());
}

}  // namespace cvsid::data
