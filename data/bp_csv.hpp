// Blood-pressure readings: `time_s,sbp_mmHg,dbp_mmHg` CSV files (thesis series, cuff and beat
// measurements of a cohort, beats extracted from a waveform).
//
// File format: the CSV dialect of data/csv.hpp with exactly the columns time_s, sbp_mmHg,
// dbp_mmHg (any order). Rules, each reported as "<file>:<line>: <rule>" (cvsid::InputError):
//   - at least one data row;
//   - time_s (s) finite and strictly increasing (a repeat is reported as a duplicate, a decrease
//     as unsorted);
//   - sbp_mmHg, dbp_mmHg (mmHg) finite and within [min_mmHg, max_mmHg] (default 0-300 mmHg);
//   - SBP >= DBP when both are present ("SBP < DBP");
//   - with allow_missing, an empty sbp or dbp cell means "not measured" and is stored as NaN;
//     a row must still carry at least one of the two.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace cvsid::data {

// One series of readings; all vectors have the same length n >= 1. NaN = not measured (only
// with BpReadOptions::allow_missing).
struct BpReadings {
  std::string source;             // file the readings came from (for messages)
  std::vector<double> time_s;     // s, strictly increasing
  std::vector<double> sbp_mmHg;   // mmHg
  std::vector<double> dbp_mmHg;   // mmHg
};

struct BpReadOptions {
  bool allow_missing = false;  // empty sbp/dbp cells allowed (cohort measurement files)
  double min_mmHg = 0.0;       // inclusive plausibility range of a pressure reading
  double max_mmHg = 300.0;
  // Throws cvsid::InputError naming the field, its value and the rule.
  void validate() const;
};

BpReadings read_bp_readings(const std::filesystem::path& path, const BpReadOptions& options = {});
// Same rules on an in-memory file (fuzzing, tests); `source` names it in messages.
BpReadings parse_bp_readings(std::string_view text, std::string source,
                             const BpReadOptions& options = {});

// Writes `r` as time_s,sbp_mmHg,dbp_mmHg (NaN as an empty cell) so that read_bp_readings with
// allow_missing reads back exactly the same numbers. Throws InputError if the file cannot be
// written.
void write_bp_readings(const std::filesystem::path& path, const BpReadings& r);
inline constexpr const char* kBpReadingsColumns = "time_s,sbp_mmHg,dbp_mmHg";  // the header it writes

}  // namespace cvsid::data
