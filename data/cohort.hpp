// Cohort manifests (patients.csv) and the per-patient series they point at.
//
// Manifest (data/README.md): CSV (data/csv.hpp dialect) with the required columns
//   patient_id,age,sex,inputs,measurements,site
// and the optional columns sigma_mmHg, p_ref_column. Any other column is kept as an extra column
// (Cohort::extra_columns, its text per patient in Patient::extra), e.g. a covariate of a
// population fit (numeric_column) or a label such as the database an import came from; a column
// whose name differs from one of the above only in case (Age, Sigma_mmHg) is refused as a typo.
// Rules ("<manifest>:<line>: <rule>", cvsid::InputError):
//   patient_id  non-empty, letters/digits/'_'/'-'/'.', not starting with '.', at most 64 chars
//               (it becomes an HDF5 group name), unique in the manifest ("duplicate patient_id");
//   age         years, 0-120;          sex  M or F;          site  ao or sa;
//   inputs, measurements  non-empty paths, resolved relative to the manifest's directory;
//   sigma_mmHg  (optional; empty cell = absent) measurement noise sd, finite and > 0 mmHg;
//   p_ref_column (optional; empty = absent) which reading of the measurements file is the
//               controller reference P_ref of model C: sbp_mmHg, dbp_mmHg or map_mmHg
//               (MAP = DBP + (SBP - DBP)/3, as docs/model.md model B);
//   at least one patient.
//
// Batch contract: read_cohort() checks only the manifest and opens no patient file, so a bad
// patient file never loses the others. load_patient() then reads one patient's files (each
// failure is an InputError for that patient only); load_patients() does it for all and turns
// each failure into that patient's error message.
//
// Inputs CSV: exactly time_s,hr_bpm,workload; >= 1 row; time_s (s) strictly increasing;
// hr_bpm 20-250 bpm; workload (dimensionless) within [0,1]; no empty cells.
// P_ref CSV:  exactly time_s,p_ref_mmHg; >= 1 row; time_s strictly increasing; 0-300 mmHg.
// Measurements: data/bp_csv.hpp with allow_missing (empty cell = not measured).
#pragma once

#include <cstddef>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "base/names.hpp"
#include "data/bp_csv.hpp"

namespace cvsid::data {
// Where a patient's readings were taken: the aorta or the systemic arteries (docs/model.md);
// the name is the manifest's `site` cell and `--site`'s value.
enum class Site { ao, sa };
}  // namespace cvsid::data
template <>
struct cvsid::Names<cvsid::data::Site> {
  static constexpr std::array<std::pair<data::Site, std::string_view>, 2> all{{{data::Site::ao, "ao"}, {data::Site::sa, "sa"}}};
};
namespace cvsid::data {
// True when s names a Site.
inline bool is_site(std::string_view s) { return from_string<Site>(s).has_value(); }
}  // namespace cvsid::data

namespace cvsid::data {

struct Patient {
  std::string id;
  double age = 0.0;                         // years
  char sex = 'M';                           // 'M' or 'F'
  std::filesystem::path inputs_path;        // resolved against the manifest's directory
  std::filesystem::path measurements_path;  // resolved against the manifest's directory
  std::string site = "ao";                  // "ao" or "sa": where the readings were taken
  double sigma_mmHg = std::numeric_limits<double>::quiet_NaN();  // noise sd (mmHg); NaN if absent
  std::string p_ref_column;                 // "" if absent, else sbp_mmHg|dbp_mmHg|map_mmHg
  std::vector<std::string> extra;           // cells of Cohort::extra_columns (trimmed text, "" = empty)
  std::size_t line = 0;                     // manifest line (1-based), for messages
};

struct Cohort {
  std::string source;                       // manifest path as given
  std::vector<Patient> patients;            // manifest order, >= 1
  std::vector<std::string> extra_columns;   // names of the extra columns, header order
};

// The values of extra column `name`, one per patient in manifest order; NaN for an empty cell.
// InputError "<manifest>: column '<name>' is not in the manifest (extra columns: ...)" or
// "<manifest>:<line>: column <name>='<text>' is not a number (<why>)", `why` saying what needed it.
std::vector<double> numeric_column(const Cohort& cohort, std::string_view name, std::string_view why);

// Heart-rate / workload input series (model D inputs; piecewise linear in t between samples).
struct InputSeries {
  std::string source;            // file or protocol name
  std::vector<double> time_s;    // s, strictly increasing
  std::vector<double> hr_bpm;    // bpm, 20-250
  std::vector<double> workload;  // dimensionless, [0,1]
};

// Controller reference pressure (model C P_ref), piecewise linear in t.
struct PrefSeries {
  std::string source;
  std::vector<double> time_s;      // s, strictly increasing
  std::vector<double> p_ref_mmHg;  // mmHg, 0-300
};

// Manifest-level validation only (see above). Throws InputError.
Cohort read_cohort(const std::filesystem::path& manifest_path);
// Throws InputError "<manifest>:<line>: <column>=<path>: outside the manifest's folder ..." for
// the first patient file that does not lie under the manifest's directory (after resolving
// "..", symbolic links included): a manifest handed over by someone else must not make a run read,
// hash and report on any file of the machine. `opt_in` names the flag that allows it.
void require_files_inside(const Cohort& c, const std::filesystem::path& manifest_path, const std::string& opt_in);
// In-memory manifest; relative patient paths are resolved against base_dir.
Cohort parse_cohort(std::string_view text, std::string source,
                    const std::filesystem::path& base_dir);

InputSeries read_inputs(const std::filesystem::path& path);
InputSeries parse_inputs(std::string_view text, std::string source);
PrefSeries read_pref(const std::filesystem::path& path);
PrefSeries parse_pref(std::string_view text, std::string source);

// P_ref from a patient's readings per Patient::p_ref_column; rows where the chosen reading is
// not measured are left out. InputError if the column name is unknown or nothing is left.
PrefSeries pref_from_readings(const BpReadings& readings, std::string_view p_ref_column);

struct PatientData {
  InputSeries inputs;
  BpReadings measurements;  // read with allow_missing
};

// Reads one patient's inputs and measurements and cross-checks them: every measurement time
// must lie within the inputs' time span (the model cannot be driven outside it). Throws
// InputError "patient <id> (<manifest>:<line>): <file>:<line>: <rule>".
PatientData load_patient(const Patient& patient, std::string_view manifest_source = "");
// The cross-check load_patient makes, for series read otherwise (e.g. in memory): every
// measurement time within the inputs' span. Throws InputError "<measurements>: <rule>".
void check_patient_data(const PatientData& d);

struct PatientLoad {
  std::optional<PatientData> data;  // set on success
  std::string error;                // the one-line InputError message on failure
  bool ok() const noexcept { return data.has_value(); }
};
// load_patient for every patient, in manifest order; never throws InputError.
std::vector<PatientLoad> load_patients(const Cohort& cohort);

// Writers for importers (UCI heart, protocols): numbers in shortest round-trip form. Paths in
// the manifest are written as given in each Patient (callers pass names relative to the
// manifest). Throw InputError if a file cannot be written.
// The header lines write_inputs and write_cohort write (the kinds of an import's outputs).
inline constexpr const char* kInputsColumns = "time_s,hr_bpm,workload";
inline constexpr const char* kManifestColumns = "patient_id,age,sex,inputs,measurements,site";
void write_inputs(const std::filesystem::path& path, const InputSeries& s);
// extra_columns: names written after the others, each patient's cells from Patient::extra (which
// must have one per name; quoted as needed).
void write_cohort(const std::filesystem::path& path, const std::vector<Patient>& patients,
                  const std::vector<std::string>& extra_columns = {});

}  // namespace cvsid::data
