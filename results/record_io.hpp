// Writes a decoded recording (a WFDB record read by data/wfdb.hpp, reaching results/ as this
// plain table) as the /record group of docs/schema.md:
//   /record                       attributes name, fs_hz, n_frames, n_signals, base_time and
//                                 base_date (when the header gives them); comments (strings)
//   /record/signals/<k>           float64 (n_frames x spf) in physical units, NaN = invalid or no
//                                 data; attributes name, units, fs_hz, samples_per_frame, gain,
//                                 baseline, calibrated (0/1), format
//   /record/calibration/<k>/...   one row per stretch coded with one calibration (a segment):
//                                 first_sample, count (int64), gain (float64), baseline, format
//   /record/segments/...          multi-segment records: name, first_frame, n_frames
//   /record/beats/...             when a pressure channel was analysed: one row per judged
//                                 onset-to-onset interval (data/abp_beats.hpp)
#pragma once
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "results/h5file.hpp"

namespace cvsid::results {

struct RecordStretch {           // samples [first, first + count) of one signal, one calibration
  std::int64_t first = 0, count = 0;
  double gain = 200.0;
  std::int64_t baseline = 0;
  int format = 0;
};

struct RecordSignal {
  std::string name, units;
  double fs_hz = 0.0;
  int samples_per_frame = 1;
  double gain = 200.0;
  bool calibrated = false;
  std::int64_t baseline = 0;
  int format = 0;
  std::span<const double> samples;   // borrowed: the caller keeps them alive until written
  std::vector<RecordStretch> stretches;
};

struct RecordSegment {
  std::string name;                  // "~" = null segment
  std::int64_t first_frame = 0, n_frames = 0;
};

struct RecordBeats {
  std::string channel;               // signal name
  std::int64_t signal = 0;           // its k
  std::vector<double> onset_s, end_s, sbp_mmHg, dbp_mmHg, sbp_s, dbp_s;
  std::vector<std::int64_t> verdict;  // index into verdict_names (0 = accepted)
  std::vector<std::string> verdict_names;
  std::int64_t n_onsets = 0, gaps = 0;
  double gap_s = 0.0;
};

struct RecordTable {
  std::string name, base_time, base_date;
  double fs_hz = 0.0;
  std::int64_t n_frames = 0;
  std::vector<std::string> comments;
  std::vector<RecordSignal> signals;
  std::vector<RecordSegment> segments;  // empty for single-segment records
  std::optional<RecordBeats> beats;
};

void write_record(File& f, const RecordTable& r);

}  // namespace cvsid::results
