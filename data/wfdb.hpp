// WFDB (PhysioNet) records: header parsing, signal decoding, multi-segment concatenation.
//
// Supported (header(5) and signal(5) of the WFDB Software Package):
//   record line   name[/nseg] nsig [fs[/counterfreq[(basecounter)]] [nsamp [basetime [basedate]]]]
//                 fs defaults to 250 Hz; nsamp absent or 0 = "from the signal file's size"
//                 (single-segment records only).
//   segment lines (multi-segment records) "name nsamp", exactly nseg of them; name "~" is a
//                 null segment (its samples are NaN); a first segment with nsamp 0 is the layout
//                 segment of a variable-layout record (signals matched to it by description; a
//                 layout signal absent from a segment is NaN over that segment); otherwise the
//                 layout is fixed (every segment has the same signals in order). Segment headers
//                 are read through the same loader and may not be multi-segment.
//   signal lines  file format[xspf][:skew][+offset] [gain[(baseline)][/units] [adcres [adczero
//                 [initval [checksum [blocksize [description...]]]]]]]
//                 formats 8, 16, 24, 32, 61, 80, 160, 212, 310, 311 and FLAC 508, 516, 524
//                 (data/wfdb_decode.hpp has the bit layouts and invalid codes), 0 = null signal;
//                 spf >= 1 samples per frame in any signal (frames are de-interleaved; a FLAC
//                 file needs the same spf for all its signals); skew >= 0 frames (sample f of
//                 the signal is read from frame f + skew of its file; past the end = NaN);
//                 offset = bytes skipped at the start of the file (FLAC: samples per
//                 channel, as wfdb-python reads it); gain 0
//                 or absent = uncalibrated, 200 adu/unit as in WFDB; baseline defaults to
//                 adczero; units default "mV"; adcres defaults to the format's bits; the
//                 checksum (16-bit sum of the signal's samples) is verified when present and a
//                 mismatch is a warning naming the signal (WfdbRecord::warnings); blocksize is
//                 recorded but not used (it only matters for devices).
//   '#' lines are comments (kept in WfdbHeader::comments); blank lines are ignored; CRLF is fine.
// Physical value = (adu - baseline) / gain in the signal's units. The invalid-sample code of
// each format and null segments / null signals become NaN (gaps).
//
// Errors are cvsid::InputError with one line naming the header file and line, the segment and
// the rule, e.g.
//   "rec/041s01.hea:5: segment 041s01 of record 041s: signal 4: bad ADC gain '20(-16'"
//   "rec/041s01.hea:2: signal file 041s01.dat not found"
//   "rec/041s01.hea:2: signal file 041s01.dat has 15000 samples, header says 16000 (1000 frames x 16 samples)"
// A signal file longer than the header says is accepted (WFDB reads nsamp frames of it).
//
// Thread-safety: reentrant; the loader is called from the calling thread only.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "data/abp_beats.hpp"

namespace cvsid::data {

struct WfdbSignalSpec {
  std::string file_name;
  int format = 0;                 // see the list above; 0 = null signal
  int samples_per_frame = 1;      // >= 1
  int skew = 0;                   // >= 0 frames
  std::int64_t byte_offset = 0;   // bytes skipped at the start of the signal file
  double gain = 200.0;            // adu per physical unit (> 0)
  bool calibrated = false;        // false if the header gave no gain or gain 0
  std::int64_t baseline = 0;      // adu that maps to physical 0
  std::string units = "mV";
  int adc_resolution = 0;         // bits (defaults to the format's bits)
  std::int64_t adc_zero = 0;
  std::int64_t initial_value = 0;
  std::optional<std::int64_t> checksum;  // 16-bit signed sum of all samples, if given
  std::int64_t block_size = 0;
  std::string description;        // signal name, e.g. "ABP"
  std::size_t line = 0;           // header line (1-based)
};

struct WfdbSegmentRef {
  std::string name;               // "~" = null segment
  std::int64_t n_frames = 0;      // 0 only for the layout segment
  std::size_t line = 0;
};

struct WfdbHeader {
  std::string source;                  // header name used in messages
  std::string record_name;
  int n_signals = 0;
  double fs_hz = 250.0;                // frames per second
  double counter_hz = 0.0;             // 0 if absent
  double base_counter = 0.0;
  std::int64_t n_frames = 0;           // 0 = not given
  std::string base_time, base_date;    // as written ("" if absent)
  std::vector<WfdbSegmentRef> segments;  // non-empty iff multi-segment
  std::vector<WfdbSignalSpec> signals;   // empty for multi-segment records
  std::vector<std::string> comments;     // '#' lines without the '#'
  bool multi_segment() const noexcept { return !segments.empty(); }
};

// Parses a header from memory. `source` names it in messages; `context` (e.g. "segment 041s01 of
// record 041s: ") is inserted after "<source>:<line>: ".
WfdbHeader parse_wfdb_header(std::string_view text, std::string source,
                             std::string_view context = "");

// The physical values of a signal's ADC limits over a stretch of its samples (one per segment
// that carries the signal): adc zero -/+ 2^(adcres-1), excluding the invalid code.
// It also carries that stretch's calibration: physical = (adu - baseline) / gain, so
// llround(physical * gain + baseline) gives back the stored digital value.
struct WfdbAdcSpan {
  std::int64_t first = 0;         // first sample
  std::int64_t count = 0;         // samples
  double low = 0.0, high = 0.0;   // physical values of the lowest and highest valid ADC codes
  double gain = 200.0;            // adu per unit of this stretch (WfdbSignalSpec::gain)
  std::int64_t baseline = 0;
  int format = 0;
};

struct WfdbSignal {
  std::string name;               // description, e.g. "ABP"
  std::string units;              // e.g. "mmHg"
  double fs_hz = 0.0;             // record fs * samples_per_frame
  int samples_per_frame = 1;
  std::vector<double> samples;    // physical units, n_frames * samples_per_frame; NaN = invalid/null
  std::vector<WfdbAdcSpan> adc;   // ascending, non-overlapping; samples outside any span are NaN
  // Calibration of the header's signal line (multi-segment: the layout's; the segments' own are
  // in adc): gain (200 if uncalibrated), baseline, format (0 = null signal).
  double gain = 200.0;
  bool calibrated = false;
  std::int64_t baseline = 0;
  int format = 0;
};

struct WfdbSegmentSpan {
  std::string name;               // "~" = null segment
  std::int64_t first_frame = 0, n_frames = 0;
};

struct WfdbRecord {
  std::string name;
  double fs_hz = 0.0;             // frame frequency
  std::int64_t n_frames = 0;
  std::vector<WfdbSignal> signals;
  std::string base_time, base_date;        // from the (master) record line, as written ("" if absent)
  std::vector<std::string> segment_names;  // multi-segment only, in order ("~" for null)
  std::vector<WfdbSegmentSpan> segments;   // multi-segment only: the same, with their frames (layout: 0)
  std::vector<std::string> comments;       // from the (master) header
  std::vector<std::string> warnings;       // checksum mismatches etc., one line each
  // The signal whose description equals `name`, or nullptr.
  const WfdbSignal* find(std::string_view name) const;
};

// Returns the bytes of a file of the record (header or signal file, by its name in the header),
// or nullopt if there is no such file.
using WfdbLoader = std::function<std::optional<std::string>(const std::string& file_name)>;

struct WfdbReadOptions {
  std::int64_t max_samples_per_signal = 200'000'000;  // refuse larger records (memory guard)
  bool verify_checksums = true;
  void validate() const;  // cvsid::InputError naming field, value and rule
};

// Reads record `record_name` (without ".hea") through `load`. `display_dir` is prefixed to file
// names in messages ("" for none).
WfdbRecord read_wfdb(std::string_view record_name, const WfdbLoader& load,
                     const WfdbReadOptions& options = {}, std::string_view display_dir = "");
// Reads a record from disk: `record_path` is "dir/name" or "dir/name.hea"; signal files and
// segment headers are looked up in the same directory.
WfdbRecord read_wfdb(const std::filesystem::path& record_path, const WfdbReadOptions& options = {});

// The arterial-pressure channel names tried, in order, when none is given: ABP, ART, AOBP, BP,
// IABP, AO, FAP, UAP, RAD (case-insensitive exact match of the signal description).
const std::vector<std::string>& default_pressure_channels();

// The signal named `channel` (exact), or with channel "" the first default pressure channel
// present. InputError naming the record's signals if there is none.
const WfdbSignal& pressure_channel(const WfdbRecord& record, std::string_view channel = "");

// Beat detection (data/abp_beats.hpp) on pressure_channel(record, channel), with the ADC limits
// of the record for the clipping rule. InputError if there is no such signal or its units are
// not mmHg.
BeatSeries record_beats(const WfdbRecord& record, std::string_view channel = "",
                        const BeatOptions& options = {});

}  // namespace cvsid::data
