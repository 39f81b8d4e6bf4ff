// Importer for the UCI Heart Disease database in its full 76-attribute format (cleveland.data,
// Janosi, Steinbrunn, Pfisterer, Detrano 1988; UCI ML Repository, CC BY 4.0).
//
// File format: whitespace-separated tokens over several lines; each record is 75 numbers
// followed by the word "name" (attribute 76); -9 = missing. Attributes used (1-based):
//   1 id, 3 age, 4 sex (1 male, 0 female), 10 trestbps (resting SBP, mmHg), 28 proto (1-12, or
//   in the Hungarian file the peak bicycle workload in W),
//   29 thaldur (exercise duration, min), 32 thalach (peak HR, bpm), 33 thalrest (resting HR, bpm),
//   34 tpeakbps, 35 tpeakbpd (peak-exercise SBP/DBP, mmHg), 37 trestbpd (resting DBP, mmHg),
//   58 num (angiographic disease class 0..4, a manifest column).
// A non-text (binary) or empty file is an InputError. A malformed record (wrong number of values,
// a non-numeric token, no closing "name") is skipped with its reason like any other patient.
//
// import_uci_heart writes into out_dir (created if needed):
// The four databases (cleveland.data, hungarian.data, switzerland.data, long-beach-va.data) share
// this layout; the database is UciImportOptions::database or, if empty, the one whose name the
// file name contains (cleveland, hungarian, switzerland, long-beach; otherwise cleveland). It
// sets the id prefix, so ids are unique across databases: Cleveland UCI, Hungarian HUN,
// Switzerland SWI, Long Beach VA VAL.
//   patients.csv           cohort manifest (data/cohort.hpp): patient_id = prefix + 4-digit id,
//                          age, sex M/F, inputs, measurements (names relative to out_dir), site ao,
//                          then the extra columns kUciColumns:
//                            database          cleveland|hungarian|switzerland|long-beach-va
//                            protocol          protocol name (e.g. Bruce, bike 25 W, arm ergometer)
//                            exercise_mode     treadmill (codes 1-6), bicycle (7-11, Hungarian
//                                              workloads), arm ergometer (12)
//                            protocol_assumed  1 if proto was missing and the database's protocol
//                                              was assumed, else 0
//                            peak_load_W       Hungarian: the recorded peak bicycle workload (W);
//                                              empty elsewhere
//                            thaldur           exercise duration (min)
//                            thalach, thalrest peak and resting heart rate (bpm)
//                            num               angiographic class 0-4 (empty if missing)
//   <id>_inputs.csv        time_s,hr_bpm,workload on a dt_s grid:
//                            [0, rest_s]             HR = thalrest, w = 0
//                            [rest_s, t_peak]        w = the protocol's workload relative to the
//                                                    patient's peak (proto, see the table in
//                                                    uci_heart.cpp and data/README.md):
//                                                    a linear ramp 0 -> 1 (Bruce, Kottus, fast
//                                                    Balke, arm ergometer) or the stage's
//                                                    intensity over that of the stage reached at
//                                                    t_peak (McHenry, Balke, Naughton, bicycles);
//                                                    HR = thalrest + (thalach - thalrest) w;
//                                                    t_peak = rest_s + 60 thaldur (rounded to dt_s)
//                            (t_peak, t_peak + recovery_s]  HR = thalrest + (thalach - thalrest)
//                                                    exp(-(t - t_peak)/hr_recovery_tau_s),
//                                                    w = exp(-(t - t_peak)/workload_recovery_tau_s)
//   <id>_measurements.csv  time_s,sbp_mmHg,dbp_mmHg: trestbps/trestbpd at rest_reading_s and
//                          tpeakbps/tpeakbpd at t_peak
//   import_report.csv      patient_id,status,reason: one row per record, status imported|skipped;
//                          reasons read "<file>:<line of the record>: <rule>"; an imported record
//                          may carry a note there (an assumed protocol, a Hungarian workload that
//                          disagrees with thaldur, an impossible num left empty)
// Missing proto (all else present): with missing_proto "assume" (default) the database's protocol
// is assumed (Cleveland Bruce, Hungarian bicycle, Switzerland arm ergometer: the one every record
// of that file with a proto has), protocol_assumed = 1 and a note; Long Beach VA has no default,
// so such a record is skipped; with "skip" every such record is skipped.
// Skipped (never silently): any other used attribute missing; proto not 1-12 (Hungarian: nor a
// workload 13-400 W); impossible values: age
// outside 0-120, sex not 0/1, id not an integer 1-9999 or repeated, HR outside 20-250 bpm,
// thalach <= thalrest, pressures outside (0, 300] mmHg, SBP <= DBP (rest or peak), thaldur
// outside (0, 30] min.
// Every file is written under data/output_files.hpp's rules (the manifest's lock covers out_dir;
// the data file may not be an output; an existing file of another kind needs options.force) and
// all are renamed into place together when complete; when no record can be imported only the
// report is, so the previous import stays as it was.
#pragma once

#include <cstddef>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "base/names.hpp"

namespace cvsid::data {

// One record as read (values of attributes 1..75; index 0 = attribute 1; -9 kept as -9).
struct UciRecord {
  std::size_t line = 0;          // line where the record starts
  std::vector<double> values;    // 75 values when well-formed
  std::string error;             // non-empty if malformed (then values may be incomplete)
  double attr(int one_based) const { return values.at(static_cast<std::size_t>(one_based - 1)); }
};

// Tokenizes the file into records. InputError for an empty or binary file only.
std::vector<UciRecord> parse_uci_records(std::string_view text, std::string_view source);

// The extra manifest columns an import writes (header comment), in order.
inline constexpr const char* kUciColumns[] = {"database", "protocol", "exercise_mode", "protocol_assumed",
                                              "peak_load_W", "thaldur", "thalach", "thalrest", "num"};

// What the importer does with a record without proto (see above); the name is `--missing-proto`'s value.
enum class MissingProto { assume, skip };
}  // namespace cvsid::data
template <>
struct cvsid::Names<cvsid::data::MissingProto> {
  static constexpr std::array<std::pair<data::MissingProto, std::string_view>, 2> all{
      {{data::MissingProto::assume, "assume"}, {data::MissingProto::skip, "skip"}}};
};
namespace cvsid::data {

struct UciImportOptions {
  double rest_s = 120.0;                  // initial rest (s)
  double recovery_s = 180.0;              // recovery after peak (s)
  double hr_recovery_tau_s = 60.0;        // HR decay time constant in recovery (s)
  double workload_recovery_tau_s = 20.0;  // workload decay time constant in recovery (s)
  double rest_reading_s = 60.0;           // time of the resting reading (s), within [0, rest_s]
  double dt_s = 1.0;                      // grid (s); rest_s, recovery_s multiples of it
  std::string database;                   // cleveland|hungarian|switzerland|long-beach-va; "" = by file name
  MissingProto missing_proto = MissingProto::assume;  // a record without proto (see above)
  bool force = false;                     // replace files in out_dir that are not import outputs of their kind
  void validate() const;                  // cvsid::InputError naming field, value and rule
};

struct UciSkip {
  std::string patient_id;  // "" if the id itself was unusable
  std::string reason;      // "<file>:<line>: <rule>"
};

struct UciImportSummary {
  std::string database;                  // the database the ids were made for
  std::map<std::string, std::size_t> by_protocol;  // imported patients per protocol name
  std::map<std::string, std::size_t> by_mode;      // imported patients per exercise mode
  std::size_t records = 0;
  std::size_t imported = 0;
  std::size_t skipped = 0;
  std::vector<UciSkip> skips;            // one per skipped record, file order
  std::vector<UciSkip> notes;            // imported records with a note (reason = the note), file order
  std::filesystem::path manifest;        // out_dir/patients.csv
  std::filesystem::path report;          // out_dir/import_report.csv
};

// Throws InputError for an unreadable/empty/binary input, an unwritable out_dir, or if no
// record could be imported (the manifest would be empty); otherwise per-record problems are
// skips.
UciImportSummary import_uci_heart(const std::filesystem::path& data_file,
                                  const std::filesystem::path& out_dir,
                                  const UciImportOptions& options = {});

}  // namespace cvsid::data
