// From a WFDB record to a fittable cohort row: beats of the arterial-pressure channel
// (data/wfdb.hpp, data/abp_beats.hpp), an inputs file and a manifest row (data/cohort.hpp).
//
// import_wfdb_to_cohort(record, dir, options) writes into dir (created if needed):
//   <id>_measurements.csv  time_s,sbp_mmHg,dbp_mmHg: one reading per accepted beat (its end);
//   <id>_inputs.csv        time_s,hr_bpm,workload on a dt_s grid from 0 to the last beat
//                          (rounded up to the grid): hr_bpm = mean HR of the accepted beats
//                          whose reading time lies within +-hr_smooth_s/2 of the grid time;
//                          grid times without such a beat are linearly interpolated between
//                          the nearest ones that have one (held constant before the first and
//                          after the last); workload 0, or sampled from a record signal
//                          (workload_channel, values within [0,1], NaN holds the previous
//                          value), or from a protocol's series (interpolated; 0 after its end);
//   patients.csv           the manifest; created with one row, or the row appended to an
//                          existing manifest (validated first; a patient_id already present is
//                          an InputError and nothing is written).
// All three are written under data/output_files.hpp's rules: the manifest's lock is taken before
// it is read (two imports into one directory cannot lose each other's rows), no output may be a
// file of the record, an existing file of another kind needs options.force, and the files are
// renamed into place together when all are written, so a failed or interrupted import leaves
// the directory as it was (never a row pointing at missing files).
// Paths in the manifest are relative to dir. patient_id defaults to the record name.
// Errors: InputError (bad record, no pressure channel, no accepted beat, bad manifest);
// cvsid::InputError for bad options (naming field, value and rule).
#pragma once

#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "data/abp_beats.hpp"
#include "data/cohort.hpp"
#include "data/wfdb.hpp"

namespace cvsid::data {

struct WfdbImportOptions {
  std::string channel;           // "" = the default arterial-pressure names (default_pressure_channels)
  std::string patient_id;        // "" = the record name
  double age = std::numeric_limits<double>::quiet_NaN();  // years, 0-120 (required)
  char sex = 0;                  // 'M' or 'F' (required)
  std::string site = "ao";       // ao or sa
  double dt_s = 1.0;             // inputs grid (s), within [0.001, 60]
  double hr_smooth_s = 10.0;     // HR moving-average window (s), >= dt_s
  std::string workload_channel;  // "" = none
  BeatOptions beats;
  WfdbReadOptions read;
  bool force = false;            // replace files in dir that are not import outputs of their kind
  void validate() const;
};

struct WfdbImportResult {
  std::string patient_id;
  std::string channel;                 // the signal used
  BeatSeries beats;
  std::vector<std::string> warnings;   // from the reader (checksums)
  std::filesystem::path manifest, inputs, measurements;
  std::size_t manifest_rows = 0;       // rows in the manifest after the import
};

// Smoothed HR on the grid described above (workload 0). t_end: last grid time (>= 0).
InputSeries beat_inputs(const BeatSeries& beats, double t_end, double dt_s, double hr_smooth_s);

// The files of record `record` ("dir/name" or "dir/name.hea"): every regular file in its
// directory whose name starts with the record's name (header, signal files, segments): the
// inputs no import output may be.
std::vector<std::string> record_files(const std::filesystem::path& record);

// `protocol`: optional workload source (nullptr = none; exclusive with workload_channel).
WfdbImportResult import_wfdb_to_cohort(const std::filesystem::path& record, const std::filesystem::path& dir,
                                       const WfdbImportOptions& options, const InputSeries* protocol = nullptr);
// The same for a record already read from `record` (its files are the inputs no output may be).
WfdbImportResult import_wfdb_to_cohort(const WfdbRecord& rec, const std::filesystem::path& record,
                                       const std::filesystem::path& dir, const WfdbImportOptions& options,
                                       const InputSeries* protocol = nullptr);

}  // namespace cvsid::data
