// libFuzzer harness for the WFDB reader (header parser, every storage format including FLAC
// through libFLAC, skew, frames, fixed and variable-layout multi-segment records, checksum
// warnings), the ABP beat detector with its quality rules (ADC-limit mask from the record) and
// the smoothed-HR inputs of the cohort import, all from memory.
//
// Input layout: parts separated by "\n--\n":
//   part 0      the header of record "r" (r.hea)
//   part 1      the bytes of every signal file the headers name
//   part 2...   segment headers, handed out in the order the reader asks for them
// The only acceptable failure is cvsid::InputError; anything else escapes to libFuzzer.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "base/error.hpp"
#include "data/abp_beats.hpp"
#include "data/wfdb.hpp"
#include "data/wfdb_import.hpp"

using namespace cvsid::data;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view in(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> parts;
  for (std::size_t pos = 0;;) {
    const std::size_t sep = in.find("\n--\n", pos);
    parts.emplace_back(in.substr(pos, sep == in.npos ? in.npos : sep - pos));
    if (sep == in.npos) break;
    pos = sep + 4;
  }
  try {
    parse_wfdb_header(parts[0], "r.hea");
  } catch (const cvsid::InputError&) {
  }

  std::map<std::string, std::size_t> assigned;  // segment header name -> part
  const WfdbLoader load = [&](const std::string& name) -> std::optional<std::string> {
    if (name == "r.hea") return parts[0];
    if (name.size() < 4 || name.compare(name.size() - 4, 4, ".hea") != 0) {
      if (parts.size() < 2) return std::nullopt;
      return parts[1];
    }
    auto it = assigned.find(name);
    if (it == assigned.end()) it = assigned.emplace(name, 2 + assigned.size()).first;
    if (it->second >= parts.size()) return std::nullopt;
    return parts[it->second];
  };
  WfdbReadOptions opt;
  opt.max_samples_per_signal = 1 << 16;  // keep each execution fast; the guard is tested too
  try {
    const WfdbRecord r = read_wfdb("r", load, opt);
    for (const auto& s : r.signals) {
      if (s.samples.size() != static_cast<std::size_t>(r.n_frames) * static_cast<std::size_t>(s.samples_per_frame)) {
        __builtin_trap();
      }
      BeatSeries b;
      if (s.units == "mmHg") {
        b = record_beats(r, s.name);  // the ADC-limit mask path
      } else {
        b = detect_beats(s.samples, s.fs_hz);
      }
      if (b.time_s.size() != b.sbp_mmHg.size() || b.time_s.size() != b.hr_bpm.size()) __builtin_trap();
      // Every judged interval is listed once, accepted or with its reason (import wfdb --signals).
      if (b.intervals.size() != b.time_s.size() + b.n_rejected) __builtin_trap();
      for (const auto& x : b.intervals) {
        if (!(x.onset_s < x.end_s && x.sbp_s >= x.onset_s && x.sbp_s <= x.end_s && x.dbp_mmHg <= x.sbp_mmHg)) {
          __builtin_trap();
        }
      }
      // Each stretch's calibration gives the digital codes back (round(x * gain + baseline)).
      for (const auto& span : s.adc) {
        const auto end = std::min<std::int64_t>(span.first + span.count, static_cast<std::int64_t>(s.samples.size()));
        for (std::int64_t k = span.first; k < end; ++k) {
          const double x = s.samples[static_cast<std::size_t>(k)];
          if (std::isfinite(x) && std::abs(x * span.gain + static_cast<double>(span.baseline) -
                                           std::round(x * span.gain + static_cast<double>(span.baseline))) > 1e-6 *
                                      std::max(1.0, std::abs(x * span.gain))) {
            __builtin_trap();
          }
        }
      }
      if (!b.time_s.empty()) {
        const InputSeries in = beat_inputs(b, b.time_s.back(), 1.0, 10.0);
        for (double h : in.hr_bpm) {
          if (!(h >= 20.0 && h <= 250.0)) __builtin_trap();  // accepted beats are within 20-250 bpm
        }
      }
    }
  } catch (const cvsid::InputError&) {
  }
  return 0;
}
