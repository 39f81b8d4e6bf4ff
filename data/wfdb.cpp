#include "data/wfdb.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "base/error.hpp"
#include "data/csv.hpp"
#include "data/wfdb_decode.hpp"

namespace cvsid::data {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDefaultGain = 200.0;  // WFDB's DEFGAIN for uncalibrated signals

bool is_ws(char c) { return c == ' ' || c == '\t'; }

struct Token {
  std::string_view text;
  std::size_t pos;  // offset in the line
};

std::vector<Token> tokenize(std::string_view line) {
  std::vector<Token> t;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_ws(line[i])) ++i;
    if (i >= line.size()) break;
    const std::size_t s = i;
    while (i < line.size() && !is_ws(line[i])) ++i;
    t.push_back({line.substr(s, i - s), s});
  }
  return t;
}

template <class Int>
bool parse_int(std::string_view s, Int& out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool parse_double(std::string_view s, double& out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), out, std::chars_format::general);
  return r.ec == std::errc() && r.ptr == s.data() + s.size() && std::isfinite(out);
}

std::string squote(std::string_view s) {
  constexpr std::size_t kMax = 40;
  std::size_t n = std::min(s.size(), kMax);
  while (n > 0 && n < s.size() && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;
  return "'" + std::string(s.substr(0, n)) + (n < s.size() ? "...'" : "'");
}

// Record and segment names double as file-name stems: no path separators, no leading dot.
bool valid_record_name(std::string_view s) {
  if (s.empty() || s.size() > 128 || s.front() == '.') return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-' || c == '.';
  });
}

// Signal files may sit in a subdirectory of the record's directory, never above it.
bool valid_signal_file_name(std::string_view s) {
  if (s.empty() || s.size() > 255 || s.front() == '/' || s.front() == '-') return false;
  std::size_t i = 0;
  while (i <= s.size()) {
    const std::size_t j = std::min(s.find('/', i), s.size());
    const std::string_view part = s.substr(i, j - i);
    if (part.empty() || part == "." || part == "..") return false;
    i = j + 1;
  }
  return true;
}

class HeaderParser {
 public:
  HeaderParser(std::string source, std::string_view context)
      : source_(std::move(source)), context_(context) {}

  [[noreturn]] void fail(std::size_t line, const std::string& what) const {
    fail_at(source_, line, std::string(context_) + what);
  }

  WfdbHeader parse(std::string_view text) {
    WfdbHeader h;
    h.source = source_;
    if (text.empty()) fail_file(source_, std::string(context_) + "header file is empty");
    if (const auto off = find_binary_byte(text)) {
      fail(1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + *off, '\n')),
           "header file looks binary (byte at offset " + std::to_string(*off) + ")");
    }
    struct Line {
      std::size_t no;
      std::string_view text;
    };
    std::vector<Line> lines;
    std::size_t no = 0, pos = 0;
    while (pos < text.size()) {
      ++no;
      const std::size_t nl = text.find('\n', pos);
      std::string_view l = text.substr(pos, nl == text.npos ? text.npos : nl - pos);
      pos = nl == text.npos ? text.size() : nl + 1;
      if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
      if (l.find('\r') != l.npos) fail(no, "carriage return inside a line");
      std::size_t f = 0;
      while (f < l.size() && is_ws(l[f])) ++f;
      if (f == l.size()) continue;
      if (l[f] == '#') {
        h.comments.emplace_back(l.substr(f + 1));
        continue;
      }
      lines.push_back({no, l});
    }
    if (lines.empty()) fail_file(source_, std::string(context_) + "header has no record line");

    const std::size_t rec_line = lines[0].no;
    const int nseg = parse_record_line(lines[0].text, rec_line, h);
    std::size_t i = 1;
    if (nseg > 0) {
      for (; i < lines.size() && h.segments.size() < static_cast<std::size_t>(nseg); ++i) {
        h.segments.push_back(parse_segment_line(lines[i].text, lines[i].no, h.segments.empty()));
      }
      if (h.segments.size() < static_cast<std::size_t>(nseg)) {
        fail(rec_line, "header has " + std::to_string(h.segments.size()) +
                           " segment lines, record line says " + std::to_string(nseg));
      }
      if (i < lines.size()) {
        fail(lines[i].no, "unexpected line after the " + std::to_string(nseg) + " segment lines");
      }
      std::int64_t sum = 0;
      for (const auto& s : h.segments) sum += s.n_frames;
      if (h.n_frames != 0 && sum != h.n_frames) {
        fail(rec_line, "segments add up to " + std::to_string(sum) + " samples, record line says " +
                           std::to_string(h.n_frames));
      }
      return h;
    }
    for (; i < lines.size() && h.signals.size() < static_cast<std::size_t>(h.n_signals); ++i) {
      h.signals.push_back(parse_signal_line(lines[i].text, lines[i].no, h.signals.size() + 1));
    }
    if (h.signals.size() < static_cast<std::size_t>(h.n_signals)) {
      fail(rec_line, "header has " + std::to_string(h.signals.size()) +
                         " signal lines, record line says " + std::to_string(h.n_signals));
    }
    if (i < lines.size()) {
      fail(lines[i].no, "unexpected line after the " + std::to_string(h.n_signals) + " signal lines");
    }
    check_files(h);
    return h;
  }

 private:
  int parse_record_line(std::string_view line, std::size_t no, WfdbHeader& h) const {
    const auto t = tokenize(line);
    if (t.size() < 2) fail(no, "record line needs at least a name and a number of signals");
    if (t.size() > 6) fail(no, "record line has text after the base date: " + squote(t[6].text));
    std::string_view name = t[0].text;
    int nseg = 0;
    if (const auto slash = name.find('/'); slash != name.npos) {
      if (!parse_int(name.substr(slash + 1), nseg) || nseg < 1 || nseg > 1'000'000) {
        fail(no, "bad number of segments in " + squote(name) + " (expected name/N, N >= 1)");
      }
      name = name.substr(0, slash);
    }
    if (!valid_record_name(name)) fail(no, "bad record name " + squote(name));
    h.record_name = std::string(name);
    if (!parse_int(t[1].text, h.n_signals) || h.n_signals < 0 || h.n_signals > 100'000) {
      fail(no, "bad number of signals " + squote(t[1].text));
    }
    if (t.size() > 2) {
      // fs[/counter[(base)]]
      std::string_view f = t[2].text;
      std::string_view counter;
      if (const auto s = f.find('/'); s != f.npos) {
        counter = f.substr(s + 1);
        f = f.substr(0, s);
      }
      if (!parse_double(f, h.fs_hz) || !(h.fs_hz > 0.0) || h.fs_hz > 1e9) {
        fail(no, "bad sampling frequency " + squote(t[2].text) + " (expected Hz > 0)");
      }
      if (!counter.empty()) {
        std::string_view cf = counter, base;
        if (const auto p = cf.find('('); p != cf.npos) {
          if (cf.back() != ')') fail(no, "bad counter frequency " + squote(counter));
          base = cf.substr(p + 1, cf.size() - p - 2);
          cf = cf.substr(0, p);
          if (!parse_double(base, h.base_counter)) fail(no, "bad base counter value " + squote(base));
        }
        if (!parse_double(cf, h.counter_hz) || !(h.counter_hz > 0.0)) {
          fail(no, "bad counter frequency " + squote(counter));
        }
      }
    }
    if (t.size() > 3 && (!parse_int(t[3].text, h.n_frames) || h.n_frames < 0)) {
      fail(no, "bad number of samples " + squote(t[3].text));
    }
    if (t.size() > 4) h.base_time = std::string(t[4].text);
    if (t.size() > 5) h.base_date = std::string(t[5].text);
    if (nseg > 0 && h.n_signals < 1) fail(no, "multi-segment record with no signals");
    return nseg;
  }

  WfdbSegmentRef parse_segment_line(std::string_view line, std::size_t no, bool first) const {
    const auto t = tokenize(line);
    if (t.size() != 2) fail(no, "segment line must be 'name number_of_samples'");
    WfdbSegmentRef s;
    s.line = no;
    s.name = std::string(t[0].text);
    if (s.name != "~" && !valid_record_name(s.name)) fail(no, "bad segment name " + squote(s.name));
    if (!parse_int(t[1].text, s.n_frames) || s.n_frames < 0) {
      fail(no, "bad number of samples " + squote(t[1].text) + " for segment " + s.name);
    }
    if (s.n_frames == 0 && s.name == "~") fail(no, "null segment with 0 samples");
    if (s.n_frames == 0 && !first) {
      fail(no, "segment " + s.name + " has 0 samples (only the first, layout, segment may)");
    }
    return s;
  }

  WfdbSignalSpec parse_signal_line(std::string_view line, std::size_t no, std::size_t index) const {
    const std::string sig = "signal " + std::to_string(index) + ": ";
    const auto t = tokenize(line);
    if (t.size() < 2) fail(no, sig + "signal line needs at least a file name and a format");
    WfdbSignalSpec s;
    s.line = no;
    s.file_name = std::string(t[0].text);

    // format[xspf][:skew][+offset]
    {
      std::string_view f = t[1].text;
      auto cut = [&](char c, std::string_view& rest) {
        const auto p = f.find(c);
        if (p == f.npos) return false;
        rest = f.substr(p + 1);
        f = f.substr(0, p);
        return true;
      };
      std::string_view off, skew, spf;
      const bool has_off = cut('+', off);
      const bool has_skew = cut(':', skew);
      const bool has_spf = cut('x', spf);
      if (!parse_int(f, s.format) || s.format < 0) fail(no, sig + "bad format " + squote(t[1].text));
      if (has_spf && (!parse_int(spf, s.samples_per_frame) || s.samples_per_frame < 1 ||
                      s.samples_per_frame > 65536)) {
        fail(no, sig + "bad samples per frame in " + squote(t[1].text) + " (expected 1-65536)");
      }
      if (has_skew && !parse_int(skew, s.skew)) fail(no, sig + "bad skew in " + squote(t[1].text));
      if (has_off && (!parse_int(off, s.byte_offset) || s.byte_offset < 0)) {
        fail(no, sig + "bad byte offset in " + squote(t[1].text));
      }
      if (s.format != 0 && !wfdb_detail::format_info(s.format)) {
        fail(no, sig + "format " + std::to_string(s.format) + " is not supported (supported: " +
                     wfdb_detail::supported_formats() + ", and 0 for null signals)");
      }
      if (s.skew < 0 || s.skew > 1'000'000'000) {
        fail(no, sig + "skew " + std::to_string(s.skew) + " must be within 0-1000000000 frames");
      }
    }
    if (s.format == 0) {
      s.file_name = "~";  // a null signal has no file, whatever the line says
    } else if (!valid_signal_file_name(s.file_name)) {
      fail(no, sig + "bad signal file name " + squote(s.file_name));
    }
    const int format_bits = s.format == 0 ? 12 : wfdb_detail::format_info(s.format)->adc_bits;
    s.adc_resolution = format_bits;

    bool baseline_given = false;
    if (t.size() > 2) {
      // gain[(baseline)][/units]
      std::string_view g = t[2].text, units;
      if (const auto p = g.find('/'); p != g.npos) {
        units = g.substr(p + 1);
        g = g.substr(0, p);
        if (units.empty()) fail(no, sig + "empty units in " + squote(t[2].text));
        s.units = std::string(units);
      }
      if (const auto p = g.find('('); p != g.npos) {
        if (g.back() != ')' || !parse_int(g.substr(p + 1, g.size() - p - 2), s.baseline)) {
          fail(no, sig + "bad baseline in ADC gain " + squote(t[2].text));
        }
        baseline_given = true;
        g = g.substr(0, p);
      }
      if (!parse_double(g, s.gain) || (s.gain != 0.0 && std::abs(s.gain) < 1e-20)) {
        fail(no, sig + "bad ADC gain " + squote(t[2].text));
      }
      s.calibrated = s.gain != 0.0;
      if (!s.calibrated) s.gain = kDefaultGain;
    } else {
      s.gain = kDefaultGain;
    }
    if (t.size() > 3 && (!parse_int(t[3].text, s.adc_resolution) || s.adc_resolution < 0 ||
                         s.adc_resolution > 32)) {
      fail(no, sig + "bad ADC resolution " + squote(t[3].text) + " (bits, 0-32)");
    }
    if (s.adc_resolution == 0) s.adc_resolution = format_bits;
    if (t.size() > 4 && !parse_int(t[4].text, s.adc_zero)) fail(no, sig + "bad ADC zero " + squote(t[4].text));
    s.initial_value = s.adc_zero;
    if (t.size() > 5 && !parse_int(t[5].text, s.initial_value)) {
      fail(no, sig + "bad initial value " + squote(t[5].text));
    }
    if (t.size() > 6) {
      std::int64_t c = 0;
      if (!parse_int(t[6].text, c) || c < -32768 || c > 65535) {
        fail(no, sig + "bad checksum " + squote(t[6].text) + " (16-bit)");
      }
      s.checksum = c;
    }
    if (t.size() > 7 && (!parse_int(t[7].text, s.block_size) || s.block_size < 0)) {
      fail(no, sig + "bad block size " + squote(t[7].text));
    }
    if (t.size() > 8) {
      std::string_view d = line.substr(t[8].pos);
      while (!d.empty() && is_ws(d.back())) d.remove_suffix(1);
      s.description = std::string(d);
    }
    if (!baseline_given) s.baseline = s.adc_zero;
    return s;
  }

  // Signals of one file must be consecutive and share its format (signal(5)); the byte offset is
  // that of the file's first signal.
  void check_files(const WfdbHeader& h) const {
    for (std::size_t i = 0; i < h.signals.size(); ++i) {
      const auto& s = h.signals[i];
      if (s.format == 0) continue;
      if (i > 0 && h.signals[i - 1].file_name == s.file_name) {
        if (h.signals[i - 1].format != s.format) {
          fail(s.line, "signal " + std::to_string(i + 1) + ": format " + std::to_string(s.format) +
                           " differs from format " + std::to_string(h.signals[i - 1].format) +
                           " of the previous signal in the same file " + s.file_name);
        }
        if (wfdb_detail::format_info(s.format)->flac &&
            s.samples_per_frame != h.signals[i - 1].samples_per_frame) {
          fail(s.line, "signal " + std::to_string(i + 1) + ": " + std::to_string(s.samples_per_frame) +
                           " samples per frame, the previous signal of FLAC file " + s.file_name + " has " +
                           std::to_string(h.signals[i - 1].samples_per_frame) +
                           " (a FLAC file needs the same for all its signals)");
        }
        continue;
      }
      for (std::size_t j = 0; j + 1 < i; ++j) {
        if (h.signals[j].file_name == s.file_name) {
          fail(s.line, "signal " + std::to_string(i + 1) + ": signals of file " + s.file_name +
                           " are not consecutive (also signal " + std::to_string(j + 1) + ")");
        }
      }
    }
  }

  std::string source_;
  std::string_view context_;
};

std::int64_t to_int16_sum(std::int64_t sum) {
  std::int64_t m = ((sum % 65536) + 65536) % 65536;
  return m > 32767 ? m - 65536 : m;
}

// One segment's signals: physical samples plus the spec that produced them.
struct SegmentData {
  WfdbHeader header;
  std::int64_t n_frames = 0;
  std::vector<std::vector<double>> samples;  // per signal, n_frames * spf
  std::vector<std::string> warnings;
};

// Physical values of the lowest and highest valid ADC codes of a signal (its resolution around
// its ADC zero, within the format's range, the invalid code excluded).
std::pair<double, double> adc_limits(const WfdbSignalSpec& s) {
  const int bits = std::clamp(s.adc_resolution, 1, 32);
  const double half = std::ldexp(1.0, bits - 1);
  double lo = static_cast<double>(s.adc_zero) - half, hi = static_cast<double>(s.adc_zero) + half - 1.0;
  if (const auto* f = wfdb_detail::format_info(s.format)) {
    const double fmin = -std::ldexp(1.0, f->adc_bits - 1), fmax = std::ldexp(1.0, f->adc_bits - 1) - 1.0;
    if (!f->differences) {
      lo = std::max(lo, fmin);
      hi = std::min(hi, fmax);
    }
    if (f->invalid && lo <= static_cast<double>(*f->invalid)) lo = static_cast<double>(*f->invalid) + 1.0;
  }
  const double a = (lo - static_cast<double>(s.baseline)) / s.gain, b = (hi - static_cast<double>(s.baseline)) / s.gain;
  return {std::min(a, b), std::max(a, b)};
}

void add_adc_span(WfdbSignal& out, const WfdbSignalSpec& s, std::int64_t first, std::int64_t count) {
  if (s.format == 0 || count == 0) return;
  const auto [lo, hi] = adc_limits(s);
  out.adc.push_back({first, count, lo, hi, s.gain, s.baseline, s.format});
}

WfdbSignal signal_of(const WfdbSignalSpec& s, double fs_hz, std::vector<double> samples) {
  WfdbSignal out;
  out.name = s.description;
  out.units = s.units;
  out.fs_hz = fs_hz * s.samples_per_frame;
  out.samples_per_frame = s.samples_per_frame;
  out.samples = std::move(samples);
  out.gain = s.gain;
  out.calibrated = s.calibrated;
  out.baseline = s.baseline;
  out.format = s.format;
  return out;
}

// The record-line fields of a (master) header.
WfdbRecord record_of(const WfdbHeader& h) {
  WfdbRecord r;
  r.name = h.record_name;
  r.fs_hz = h.fs_hz;
  r.comments = h.comments;
  r.base_time = h.base_time;
  r.base_date = h.base_date;
  return r;
}

class Reader {
 public:
  Reader(const WfdbLoader& load, const WfdbReadOptions& o, std::string_view display_dir)
      : load_(load), opt_(o), dir_(display_dir) {}

  std::string shown(const std::string& file) const {
    return dir_.empty() ? file : dir_ + "/" + file;
  }

  WfdbRecord read(std::string_view record_name) {
    if (!valid_record_name(record_name)) {
      throw InputError("bad WFDB record name " + squote(record_name));
    }
    const std::string hea = std::string(record_name) + ".hea";
    const auto text = load_(hea);
    if (!text) fail_file(shown(hea), "WFDB header not found");
    WfdbHeader h = parse_wfdb_header(*text, shown(hea));
    if (h.record_name != record_name) {
      fail_at(h.source, 1, "record line names record '" + h.record_name + "', expected '" +
                               std::string(record_name) + "' (the header's file name)");
    }
    return h.multi_segment() ? read_multi(h) : read_single_record(h);
  }

 private:
  WfdbRecord read_single_record(const WfdbHeader& h) {
    SegmentData d = read_segment(h, 0, "");
    WfdbRecord r = record_of(h);
    r.n_frames = d.n_frames;
    r.warnings = std::move(d.warnings);
    for (std::size_t i = 0; i < h.signals.size(); ++i) {
      const auto& s = h.signals[i];
      r.signals.push_back(signal_of(s, h.fs_hz, std::move(d.samples[i])));
      add_adc_span(r.signals.back(), s, 0, d.n_frames * s.samples_per_frame);
    }
    return r;
  }

  void check_size(const WfdbHeader& h, std::size_t line, std::int64_t frames, int spf,
                  const std::string& context) const {
    if (frames > opt_.max_samples_per_signal / spf) {
      fail_at(h.source, line, context + std::to_string(frames) + " frames x " + std::to_string(spf) +
                                  " samples exceed max_samples_per_signal=" +
                                  std::to_string(opt_.max_samples_per_signal));
    }
  }

  // Reads the signal files of a single-segment header. expected_frames: from the master's
  // segment list (0 = none).
  SegmentData read_segment(const WfdbHeader& h, std::int64_t expected_frames,
                           const std::string& context) {
    SegmentData d;
    d.header = h;
    std::int64_t frames = h.n_frames;
    if (expected_frames != 0 && frames != 0 && frames != expected_frames) {
      fail_at(h.source, 1, context + "segment header says " + std::to_string(frames) +
                               " samples, the record's segment list says " +
                               std::to_string(expected_frames));
    }
    if (frames == 0) frames = expected_frames;

    // Group signals by file (consecutive, checked by the parser).
    struct Group {
      std::size_t first, count;
      std::int64_t frame_size;  // samples per frame in this file
    };
    std::vector<Group> groups;
    for (std::size_t i = 0; i < h.signals.size(); ++i) {
      if (h.signals[i].format == 0) continue;
      if (!groups.empty() && groups.back().first + groups.back().count == i &&
          h.signals[groups.back().first].file_name == h.signals[i].file_name) {
        ++groups.back().count;
        groups.back().frame_size += h.signals[i].samples_per_frame;
      } else {
        groups.push_back({i, 1, h.signals[i].samples_per_frame});
      }
    }
    std::vector<std::string> bytes(groups.size());
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const auto& s = h.signals[groups[g].first];
      auto b = load_(s.file_name);
      if (!b) fail_at(h.source, s.line, context + "signal file " + s.file_name + " not found");
      bytes[g] = std::move(*b);
    }
    // Whole frames in each file (FLAC files are decoded here, once: their length is only known
    // from the stream).
    if (frames != 0) {
      for (const auto& s : h.signals) check_size(h, s.line, frames, s.samples_per_frame, context);
    }
    std::vector<wfdb_detail::FlacSamples> flac(groups.size());
    const std::int64_t frame_cap = opt_.max_samples_per_signal;  // no signal may exceed it anyway
    auto samples_in_file = [&](std::size_t g) -> std::int64_t {
      const auto& s = h.signals[groups[g].first];
      if (wfdb_detail::format_info(s.format)->flac) return flac[g].frames * groups[g].frame_size;
      const auto size = static_cast<std::int64_t>(bytes[g].size());
      const std::int64_t payload = size > s.byte_offset ? size - s.byte_offset : 0;
      return wfdb_detail::samples_in(s.format, payload);
    };
    auto frames_in = [&](std::size_t g) { return samples_in_file(g) / groups[g].frame_size; };
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const auto& s = h.signals[groups[g].first];
      if (!wfdb_detail::format_info(s.format)->flac) continue;
      int max_skew = 0;
      for (std::size_t k = 0; k < groups[g].count; ++k) max_skew = std::max(max_skew, h.signals[groups[g].first + k].skew);
      // Never more than the memory guard allows (+1 frame, so that exceeding it is reported).
      const std::int64_t cap = frame_cap / s.samples_per_frame + 1;
      const std::int64_t want = frames == 0 ? cap : std::min(cap, frames + max_skew);
      flac[g] = wfdb_detail::decode_flac(bytes[g], s.format, static_cast<int>(groups[g].count), s.samples_per_frame,
                                         want, s.byte_offset);
      if (!flac[g].error.empty()) {
        fail_at(h.source, s.line, context + "signal file " + s.file_name + ": " + flac[g].error);
      }
      std::string().swap(bytes[g]);  // the compressed bytes are no longer needed
    }
    if (frames == 0) {
      // No length anywhere in the headers: the signal files define it (WFDB does the same).
      for (std::size_t g = 0; g < groups.size(); ++g) {
        const std::int64_t f = frames_in(g);
        if (g > 0 && f != frames) {
          fail_at(h.source, h.signals[groups[g].first].line,
                  context + "header gives no number of samples and signal files differ in length (" +
                      h.signals[groups[0].first].file_name + ": " + std::to_string(frames) + " frames, " +
                      h.signals[groups[g].first].file_name + ": " + std::to_string(f) + ")");
        }
        frames = f;
      }
    }
    d.n_frames = frames;
    for (const auto& s : h.signals) check_size(h, s.line, frames, s.samples_per_frame, context);
    d.samples.resize(h.signals.size());
    for (std::size_t i = 0; i < h.signals.size(); ++i) {
      if (h.signals[i].format == 0) {
        d.samples[i].assign(static_cast<std::size_t>(frames * h.signals[i].samples_per_frame), kNaN);
      }
    }

    std::vector<std::int32_t> adu;
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const Group& grp = groups[g];
      const auto& first = h.signals[grp.first];
      const auto* fmt = wfdb_detail::format_info(first.format);
      const std::int64_t have = frames_in(g);
      if (have < frames) {
        const std::int64_t need = frames * grp.frame_size;
        fail_at(h.source, first.line,
                context + "signal file " + first.file_name + " has " + std::to_string(samples_in_file(g)) +
                    " samples, header says " + std::to_string(need) + " (" + std::to_string(frames) +
                    " frames x " + std::to_string(grp.frame_size) + " samples)");
      }
      // Skewed signals read past `frames`: decode what the file has, up to the largest skew.
      int max_skew = 0;
      for (std::size_t k = 0; k < grp.count; ++k) max_skew = std::max(max_skew, h.signals[grp.first + k].skew);
      const std::int64_t avail = std::min(have, frames + max_skew);
      const std::int32_t* src_all;
      if (fmt->flac) {
        src_all = flac[g].file_order.data();
      } else {
        adu.resize(static_cast<std::size_t>(avail * grp.frame_size));
        wfdb_detail::decode_samples(std::string_view(bytes[g]).substr(static_cast<std::size_t>(
                                        std::min<std::int64_t>(first.byte_offset, bytes[g].size()))),
                                    first.format, avail * grp.frame_size, adu.data());
        std::string().swap(bytes[g]);
        src_all = adu.data();
      }
      std::int64_t pos = 0;  // start of this signal within a frame
      for (std::size_t k = 0; k < grp.count; ++k) {
        const std::size_t si = grp.first + k;
        const auto& s = h.signals[si];
        const int spf = s.samples_per_frame;
        auto& out = d.samples[si];
        out.resize(static_cast<std::size_t>(frames * spf));
        const double base = static_cast<double>(s.baseline);
        std::int64_t sum = 0;
        std::int64_t prev = s.initial_value;  // format 8: running value
        std::size_t o = 0;
        const std::int64_t f_end = std::min(frames, avail - s.skew);  // frames with data
        if (fmt->differences) {
          // The differences run through the whole file: the frames before the skew count too.
          for (std::int64_t f = 0; f < std::min<std::int64_t>(s.skew, avail); ++f) {
            for (int m = 0; m < spf; ++m) prev += src_all[f * grp.frame_size + pos + m];
          }
        }
        for (std::int64_t f = 0; f < f_end; ++f) {
          const std::int32_t* src = src_all + (f + s.skew) * grp.frame_size + pos;
          for (int m = 0; m < spf; ++m) {
            std::int64_t v = src[m];
            if (fmt->differences) {
              v += prev;
              prev = v;
            }
            sum += v;
            const double x = static_cast<double>(v) - base;
            out[o++] = (fmt->invalid && v == *fmt->invalid) ? kNaN : x / s.gain;
          }
        }
        for (; o < out.size(); ++o) out[o] = kNaN;  // skewed past the end of the file
        if (opt_.verify_checksums && s.checksum && to_int16_sum(sum) != to_int16_sum(*s.checksum)) {
          d.warnings.push_back(h.source + ":" + std::to_string(s.line) + ": " + context + "signal " +
                               std::to_string(si + 1) + " (" + s.description + "): checksum mismatch: header says " +
                               std::to_string(*s.checksum) + ", samples sum to " +
                               std::to_string(to_int16_sum(sum)) + " (corrupt or misaligned signal file " +
                               s.file_name + "?)");
        }
        pos += spf;
      }
    }
    return d;
  }

  WfdbRecord read_multi(const WfdbHeader& m) {
    WfdbRecord r = record_of(m);

    const bool variable = m.segments.front().n_frames == 0;
    std::vector<SegmentData> segs(m.segments.size());
    std::int64_t total = 0;
    for (std::size_t k = 0; k < m.segments.size(); ++k) {
      const auto& ref = m.segments[k];
      r.segment_names.push_back(ref.name);
      r.segments.push_back({ref.name, total, ref.n_frames});
      if (ref.name == "~") {
        segs[k].n_frames = ref.n_frames;
      } else {
        const std::string ctx = "segment " + ref.name + " of record " + m.record_name + ": ";
        const std::string hea = ref.name + ".hea";
        const auto text = load_(hea);
        if (!text) fail_at(m.source, ref.line, "segment header " + hea + " not found");
        WfdbHeader sh = parse_wfdb_header(*text, shown(hea), ctx);
        if (sh.multi_segment()) fail_at(sh.source, 1, ctx + "a segment may not itself be multi-segment");
        if (sh.record_name != ref.name) {
          fail_at(sh.source, 1, ctx + "record line names '" + sh.record_name + "'");
        }
        if (std::abs(sh.fs_hz - m.fs_hz) > 1e-9 * m.fs_hz) {
          fail_at(sh.source, 1, ctx + "sampling frequency " + shortest(sh.fs_hz) +
                                    " Hz differs from the record's " + shortest(m.fs_hz) + " Hz");
        }
        if (k == 0 && variable) {
          // Layout segment: signal specs only, no samples.
          segs[k].header = std::move(sh);
          if (segs[k].header.signals.size() != static_cast<std::size_t>(m.n_signals)) {
            fail_at(segs[k].header.source, 1, ctx + "layout has " + std::to_string(segs[k].header.signals.size()) +
                                                  " signals, record line says " + std::to_string(m.n_signals));
          }
        } else {
          check_size(m, ref.line, ref.n_frames, 1, "segment " + ref.name + ": ");
          segs[k] = read_segment(sh, ref.n_frames, ctx);
        }
      }
      total += segs[k].n_frames;
      if (total > opt_.max_samples_per_signal) {
        fail_at(m.source, ref.line, "record exceeds max_samples_per_signal=" +
                                        std::to_string(opt_.max_samples_per_signal) + " frames");
      }
    }
    r.n_frames = total;

    // The layout: the layout segment's signals, or those of the first non-null segment.
    std::size_t layout = m.segments.size();
    for (std::size_t k = 0; k < m.segments.size(); ++k) {
      if (m.segments[k].name != "~") {
        layout = k;
        break;
      }
    }
    if (layout == m.segments.size()) fail_at(m.source, 1, "every segment is null: no signal layout");
    const auto& lay = segs[layout].header;
    if (lay.signals.size() != static_cast<std::size_t>(m.n_signals)) {
      fail_at(lay.source, 1, "segment " + lay.record_name + " has " + std::to_string(lay.signals.size()) +
                                 " signals, record " + m.record_name + " says " + std::to_string(m.n_signals));
    }
    for (const auto& s : lay.signals) {
      check_size(m, 1, total, s.samples_per_frame, "");
      r.signals.push_back(
          signal_of(s, m.fs_hz, std::vector<double>(static_cast<std::size_t>(total * s.samples_per_frame), kNaN)));
    }

    std::int64_t frame0 = 0;
    for (std::size_t k = 0; k < m.segments.size(); ++k) {
      auto& sd = segs[k];
      if (m.segments[k].name == "~" || (variable && k == 0)) {
        frame0 += sd.n_frames;
        continue;
      }
      const auto& sh = sd.header;
      const std::string ctx = "segment " + sh.record_name + " of record " + m.record_name + ": ";
      for (auto& w : sd.warnings) r.warnings.push_back(std::move(w));
      if (!variable && sh.signals.size() != lay.signals.size()) {
        fail_at(sh.source, 1, ctx + "has " + std::to_string(sh.signals.size()) + " signals, the layout (" +
                                  lay.record_name + ") has " + std::to_string(lay.signals.size()));
      }
      std::vector<bool> filled(lay.signals.size(), false);
      for (std::size_t i = 0; i < sh.signals.size(); ++i) {
        const auto& s = sh.signals[i];
        std::size_t target = i;
        if (variable) {
          target = lay.signals.size();
          for (std::size_t j = 0; j < lay.signals.size(); ++j) {
            if (lay.signals[j].description == s.description) {
              target = j;
              break;
            }
          }
          if (target == lay.signals.size()) {
            fail_at(sh.source, s.line, ctx + "signal " + squote(s.description) + " is not in the layout " +
                                           lay.record_name);
          }
        } else if (s.description != lay.signals[i].description) {
          fail_at(sh.source, s.line, ctx + "signal " + std::to_string(i + 1) + " is " + squote(s.description) +
                                         ", the layout (" + lay.record_name + ") has " +
                                         squote(lay.signals[i].description));
        }
        if (filled[target]) {
          fail_at(sh.source, s.line, ctx + "signal " + squote(s.description) + " appears twice");
        }
        filled[target] = true;
        const auto& ls = lay.signals[target];
        if (s.samples_per_frame != ls.samples_per_frame) {
          fail_at(sh.source, s.line, ctx + "signal " + squote(s.description) + " has " +
                                         std::to_string(s.samples_per_frame) + " samples per frame, the layout " +
                                         std::to_string(ls.samples_per_frame));
        }
        if (s.units != ls.units) {
          fail_at(sh.source, s.line, ctx + "signal " + squote(s.description) + " is in " + s.units +
                                         ", the layout in " + ls.units);
        }
        auto& dst = r.signals[target].samples;
        const std::size_t at = static_cast<std::size_t>(frame0 * s.samples_per_frame);
        std::copy(sd.samples[i].begin(), sd.samples[i].end(), dst.begin() + static_cast<std::ptrdiff_t>(at));
        std::vector<double>().swap(sd.samples[i]);
        add_adc_span(r.signals[target], s, frame0 * s.samples_per_frame, sd.n_frames * s.samples_per_frame);
      }
      frame0 += sd.n_frames;
    }
    return r;
  }

  const WfdbLoader& load_;
  const WfdbReadOptions& opt_;
  std::string dir_;
};

}  // namespace

WfdbHeader parse_wfdb_header(std::string_view text, std::string source, std::string_view context) {
  return HeaderParser(std::move(source), context).parse(text);
}

const WfdbSignal* WfdbRecord::find(std::string_view name) const {
  for (const auto& s : signals) {
    if (s.name == name) return &s;
  }
  return nullptr;
}

void WfdbReadOptions::validate() const {
  if (max_samples_per_signal < 1) {
    throw InputError("WfdbReadOptions: max_samples_per_signal=" +
                                std::to_string(max_samples_per_signal) + " must be >= 1");
  }
}

WfdbRecord read_wfdb(std::string_view record_name, const WfdbLoader& load,
                     const WfdbReadOptions& options, std::string_view display_dir) {
  options.validate();
  return Reader(load, options, display_dir).read(record_name);
}

WfdbRecord read_wfdb(const std::filesystem::path& record_path, const WfdbReadOptions& options) {
  std::filesystem::path p = record_path;
  if (p.extension() == ".hea") p.replace_extension();
  const std::filesystem::path dir = p.parent_path();
  const std::string name = p.filename().string();
  WfdbLoader load = [&dir](const std::string& file) -> std::optional<std::string> {
    const std::filesystem::path f = dir.empty() ? std::filesystem::path(file) : dir / file;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(f, ec)) return std::nullopt;
    return read_file_bytes(f);
  };
  return read_wfdb(name, load, options, dir.string());
}

const std::vector<std::string>& default_pressure_channels() {
  static const std::vector<std::string> k{"ABP", "ART", "AOBP", "BP", "IABP", "AO", "FAP", "UAP", "RAD"};
  return k;
}

const WfdbSignal& pressure_channel(const WfdbRecord& record, std::string_view channel) {
  auto names = [&] {
    std::string n;
    for (const auto& x : record.signals) n += (n.empty() ? "" : ", ") + x.name;
    return n;
  };
  if (!channel.empty()) {
    if (const WfdbSignal* s = record.find(channel)) return *s;
    throw InputError("record " + record.name + ": no signal named " + std::string(channel) + " (signals: " +
                     names() + ")");
  }
  auto upper = [](std::string_view v) {
    std::string u(v);
    for (char& c : u) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    return u;
  };
  for (const auto& want : default_pressure_channels()) {
    for (const auto& s : record.signals) {
      if (upper(s.name) == want) return s;
    }
  }
  std::string tried;
  for (const auto& w : default_pressure_channels()) tried += (tried.empty() ? "" : ", ") + w;
  throw InputError("record " + record.name + ": no arterial pressure signal (tried " + tried +
                   "; choose one with --channel; signals: " + names() + ")");
}

BeatSeries record_beats(const WfdbRecord& record, std::string_view channel, const BeatOptions& options) {
  const WfdbSignal& s = pressure_channel(record, channel);
  if (s.units != "mmHg") {
    throw InputError("record " + record.name + ": signal " + s.name + " is in " + s.units +
                     ", beat detection needs mmHg");
  }
  // Samples at (or beyond, after rounding) an ADC limit, for the clipping rule.
  std::vector<std::uint8_t> at_limit(s.samples.size(), 0);
  for (const auto& span : s.adc) {
    const double tol = 1e-9 * std::max(1.0, std::max(std::abs(span.low), std::abs(span.high)));
    const auto end = static_cast<std::size_t>(std::min<std::int64_t>(span.first + span.count,
                                                                     static_cast<std::int64_t>(s.samples.size())));
    for (auto k = static_cast<std::size_t>(span.first); k < end; ++k) {
      const double v = s.samples[k];
      at_limit[k] = (v <= span.low + tol || v >= span.high - tol) ? 1 : 0;
    }
  }
  return detect_beats(s.samples, s.fs_hz, options, "record " + record.name + " " + s.name, at_limit);
}

}  // namespace cvsid::data
