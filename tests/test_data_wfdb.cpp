// WFDB reader and ABP beat detection (data/wfdb.hpp, data/abp_beats.hpp).
//
// Reference data: data/sets/mimic_041 (MIMIC record 041, multi-segment 041s, see its
// PROVENANCE.md). Numbers asserted below and where they come from:
//   - header fields: copied from the .hea text;
//   - first ABP samples 67.9 and 44.25 mmHg: the headers' initial values -242 and -715 adu,
//     (adu + 1600)/20;
//   - decoded values cross-checked with an independent numpy decoder of format 212 written for
//     this test (not part of the repo): its checksums equal every header checksum, one sample of
//     signal I in 041s02 is the invalid code -2048, the ABP 1 s windows have mean max 84.7125
//     and mean min 42.015625 mmHg, and the ABP autocorrelation peaks at lag 78 samples
//     (96.15 bpm), 95.5765 bpm after parabolic refinement;
//   - beat series: measured with this detector (24 beats; mean HR 95.5049, SBP 84.1396,
//     DBP 41.9417, MAP 55.8742), consistent with the independent estimates above and with
//     scipy.signal.find_peaks (mean peak 84.10, HR from troughs 95.49 bpm) and the dataset's
//     description (data/sets/mimic_041/PROVENANCE.md): "about 96 bpm, ABP about 85/41 mmHg".
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <numbers>
#include <numeric>
#include <optional>

#include <sys/wait.h>

#include <FLAC/stream_encoder.h>

#include "tests/test_util.hpp"
#include "base/error.hpp"
#include "data/abp_beats.hpp"
#include "data/csv.hpp"
#include "data/protocols.hpp"
#include "data/wfdb.hpp"
#include "data/wfdb_import.hpp"
#include "results/h5file.hpp"

namespace fs = std::filesystem;
using namespace cvsid::data;
using ::testing::HasSubstr;

namespace {

const fs::path kMimic = fs::path(CVSID_SOURCE_DIR) / "data/sets/mimic_041";

fs::path dir(const std::string& name) {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_data" / "wfdb" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void write(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
}

using test_util::error_of;

// Independent encoders (signal(5)): 16 = little-endian int16; 212 = two 12-bit samples in 3
// bytes, an odd last sample in 2.
std::string encode16(const std::vector<int>& v) {
  std::string b;
  for (int x : v) {
    const auto u = static_cast<std::uint16_t>(static_cast<std::int16_t>(x));
    b += static_cast<char>(u & 0xFF);
    b += static_cast<char>(u >> 8);
  }
  return b;
}
std::string encode212(const std::vector<int>& v) {
  std::string b;
  for (std::size_t i = 0; i < v.size(); i += 2) {
    const unsigned a = static_cast<unsigned>(v[i]) & 0xFFF;
    const unsigned c = i + 1 < v.size() ? static_cast<unsigned>(v[i + 1]) & 0xFFF : 0;
    b += static_cast<char>(a & 0xFF);
    b += static_cast<char>(((a >> 8) & 0x0F) | (((c >> 8) & 0x0F) << 4));
    if (i + 1 < v.size()) b += static_cast<char>(c & 0xFF);
  }
  return b;
}
int checksum(const std::vector<int>& v) {
  const long s = std::accumulate(v.begin(), v.end(), 0L);
  const long m = ((s % 65536) + 65536) % 65536;
  return static_cast<int>(m > 32767 ? m - 65536 : m);
}

double mean(const std::vector<double>& v) {
  return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

}  // namespace

// ---------------------------------------------------------------- real record: header and signals

TEST(DataWfdbMimic, HeaderFields) {
  const auto text = read_file_bytes(kMimic / "041s.hea");
  const WfdbHeader m = parse_wfdb_header(text, "041s.hea");
  EXPECT_TRUE(m.multi_segment());
  EXPECT_EQ(m.record_name, "041s");
  EXPECT_EQ(m.n_signals, 7);
  EXPECT_EQ(m.fs_hz, 125);
  EXPECT_EQ(m.n_frames, 2000);
  EXPECT_EQ(m.base_time, "8:26:04");
  EXPECT_EQ(m.base_date, "26/10/1994");
  ASSERT_EQ(m.segments.size(), 2u);
  EXPECT_EQ(m.segments[0].name, "041s01");
  EXPECT_EQ(m.segments[1].n_frames, 1000);

  const WfdbHeader s = parse_wfdb_header(read_file_bytes(kMimic / "041s01.hea"), "041s01.hea");
  ASSERT_EQ(s.signals.size(), 7u);
  const WfdbSignalSpec& ecg = s.signals[0];  // "041s01.dat 212x4 2000 12 0 168 -2716 0 III"
  EXPECT_EQ(ecg.format, 212);
  EXPECT_EQ(ecg.samples_per_frame, 4);
  EXPECT_EQ(ecg.gain, 2000);
  EXPECT_EQ(ecg.units, "mV");
  EXPECT_EQ(ecg.initial_value, 168);
  EXPECT_EQ(ecg.checksum, -2716);
  EXPECT_EQ(ecg.description, "III");
  const WfdbSignalSpec& abp = s.signals[3];  // "041s01.dat 212 20(-1600)/mmHg 12 0 -242 -18875 0 ABP"
  EXPECT_EQ(abp.file_name, "041s01.dat");
  EXPECT_EQ(abp.samples_per_frame, 1);
  EXPECT_EQ(abp.gain, 20);
  EXPECT_TRUE(abp.calibrated);
  EXPECT_EQ(abp.baseline, -1600);
  EXPECT_EQ(abp.units, "mmHg");
  EXPECT_EQ(abp.adc_resolution, 12);
  EXPECT_EQ(abp.adc_zero, 0);
  EXPECT_EQ(abp.initial_value, -242);
  EXPECT_EQ(abp.checksum, -18875);
  EXPECT_EQ(abp.block_size, 0);
  EXPECT_EQ(abp.description, "ABP");
  EXPECT_EQ(abp.line, 5u);
  ASSERT_EQ(s.comments.size(), 1u);
  EXPECT_EQ(s.comments[0], "Produced by xform from record mimicdb/041/04100001, beginning at s74000");
}

TEST(DataWfdbMimic, SignalsDecodeAndConcatenate) {
  const WfdbRecord r = read_wfdb(kMimic / "041s");  // checksums verified by default
  EXPECT_EQ(r.name, "041s");
  EXPECT_EQ(r.fs_hz, 125);
  EXPECT_EQ(r.n_frames, 2000);
  EXPECT_EQ(r.segment_names, (std::vector<std::string>{"041s01", "041s02"}));
  ASSERT_EQ(r.signals.size(), 7u);
  const std::vector<std::string> names{"III", "I", "V", "ABP", "PAP", "PLETH", "RESP"};
  for (std::size_t i = 0; i < 7; ++i) EXPECT_EQ(r.signals[i].name, names[i]);
  // ECG channels are 212x4: 500 Hz, 8000 samples over the 16 s.
  EXPECT_EQ(r.signals[0].fs_hz, 500);
  EXPECT_EQ(r.signals[0].samples.size(), 8000u);
  EXPECT_DOUBLE_EQ(r.signals[0].samples[0], 168 / 2000.0);  // initial value / gain
  const WfdbSignal* abp = r.find("ABP");
  ASSERT_NE(abp, nullptr);
  EXPECT_EQ(abp->units, "mmHg");
  EXPECT_EQ(abp->fs_hz, 125);
  ASSERT_EQ(abp->samples.size(), 2000u);
  EXPECT_DOUBLE_EQ(abp->samples[0], (-242 + 1600) / 20.0);     // 041s01 initial value
  EXPECT_DOUBLE_EQ(abp->samples[1000], (-715 + 1600) / 20.0);  // 041s02 initial value
  EXPECT_DOUBLE_EQ(r.find("PAP")->samples[1000], (-583 + 1600) / 80.0);
  // The one invalid code (-2048) of signal I in 041s02 becomes NaN; nothing else is NaN.
  for (std::size_t i = 0; i < 7; ++i) {
    const auto& v = r.signals[i].samples;
    const auto nans = std::count_if(v.begin(), v.end(), [](double x) { return std::isnan(x); });
    EXPECT_EQ(nans, i == 1 ? 1 : 0) << names[i];
  }
  // Independent decoder's ABP statistics over the 16 1-s windows (exact: adu/20 sums).
  double smax = 0, smin = 0;
  for (int w = 0; w < 16; ++w) {
    const auto b = abp->samples.begin() + w * 125;
    smax += *std::max_element(b, b + 125);
    smin += *std::min_element(b, b + 125);
  }
  EXPECT_NEAR(smax / 16, 84.7125, 1e-9);
  EXPECT_NEAR(smin / 16, 42.015625, 1e-9);
  EXPECT_NEAR(*std::min_element(abp->samples.begin(), abp->samples.end()), 40.95, 1e-12);
  EXPECT_NEAR(*std::max_element(abp->samples.begin(), abp->samples.end()), 88.35, 1e-12);
}

// ---------------------------------------------------------------- real record: beats

TEST(DataWfdbMimic, BeatsMatchMeasuredAndIndependentEstimates) {
  const WfdbRecord r = read_wfdb(kMimic / "041s.hea");
  const BeatSeries b = record_beats(r);
  // Measured with this detector (see the file comment).
  ASSERT_EQ(b.time_s.size(), 24u);
  EXPECT_EQ(b.n_onsets, 25u);
  EXPECT_EQ(b.n_rejected, 0u);
  EXPECT_NEAR(mean(b.hr_bpm), 95.5049, 1e-3);
  EXPECT_NEAR(mean(b.sbp_mmHg), 84.1396, 1e-3);
  EXPECT_NEAR(mean(b.dbp_mmHg), 41.9417, 1e-3);
  EXPECT_NEAR(mean(b.map_mmHg), 55.8742, 1e-3);
  EXPECT_NEAR(b.onset_s.front(), 0.560, 1e-12);  // the record starts mid-beat: no onset at 0
  for (std::size_t i = 0; i + 1 < b.time_s.size(); ++i) {
    EXPECT_EQ(b.time_s[i], b.onset_s[i + 1]);  // a beat ends where the next begins
  }

  // Independent 1: ABP autocorrelation, dominant lag in 0.3-2 s, parabolic refinement.
  const auto& p = r.find("ABP")->samples;
  const double mu = mean(p);
  auto ac = [&](std::size_t lag) {
    double s = 0;
    for (std::size_t i = 0; i + lag < p.size(); ++i) s += (p[i] - mu) * (p[i + lag] - mu);
    return s;
  };
  std::size_t best = 38;
  for (std::size_t lag = 38; lag <= 250; ++lag) {
    if (ac(lag) > ac(best)) best = lag;
  }
  EXPECT_EQ(best, 78u);  // numpy: lag 78
  const double y0 = ac(best - 1), y1 = ac(best), y2 = ac(best + 1);
  const double hr_ac = 60.0 * 125.0 / (best + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2));
  EXPECT_NEAR(hr_ac, 95.5765, 1e-3);
  EXPECT_NEAR(mean(b.hr_bpm), hr_ac, 0.5);
  // Independent 2: 1 s window max/min (each window holds at least one whole beat at ~96 bpm;
  // the max of a window with two peaks picks the higher, so it reads slightly high).
  EXPECT_NEAR(mean(b.sbp_mmHg), 84.7125, 1.0);
  EXPECT_NEAR(mean(b.dbp_mmHg), 42.015625, 0.3);
  // Per-beat plausibility: every reading passes the BP rules when written and read back.
  const fs::path d = dir("beats");
  write_bp_readings(d / "041s_beats.csv", to_bp_readings(b));
  EXPECT_EQ(read_bp_readings(d / "041s_beats.csv").time_s, b.time_s);
}

TEST(DataWfdbMimic, ChannelErrors) {
  const WfdbRecord r = read_wfdb(kMimic / "041s");
  EXPECT_EQ(error_of([&] { record_beats(r, "ART"); }),
            "record 041s: no signal named ART (signals: III, I, V, ABP, PAP, PLETH, RESP)");
  EXPECT_EQ(error_of([&] { record_beats(r, "PLETH"); }), "record 041s: signal PLETH is in mV, beat detection needs mmHg");
}

TEST(DataWfdbMimic, MissingAndShortSignalFiles) {
  const fs::path d = dir("mimic_broken");
  for (const auto& e : fs::directory_iterator(kMimic)) {
    if (e.path().extension() != ".md") fs::copy_file(e.path(), d / e.path().filename());
  }
  // Short: cut the last 3 bytes (one 12-bit pair): 15998 of the 16000 samples remain.
  const std::string full = read_file_bytes(d / "041s02.dat");
  write(d / "041s02.dat", full.substr(0, full.size() - 3));
  EXPECT_EQ(error_of([&] { read_wfdb(d / "041s"); }),
            (d / "041s02.hea").string() +
                ":2: segment 041s02 of record 041s: signal file 041s02.dat has 15998 samples, header says "
                "16000 (1000 frames x 16 samples)");
  fs::remove(d / "041s01.dat");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "041s"); }),
            (d / "041s01.hea").string() + ":2: segment 041s01 of record 041s: signal file 041s01.dat not found");
  fs::remove(d / "041s01.hea");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "041s"); }),
            (d / "041s.hea").string() + ":2: segment header 041s01.hea not found");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "nosuch"); }), (d / "nosuch.hea").string() + ": WFDB header not found");
}

TEST(DataWfdbMimic, CorruptSampleWarnsChecksum) {
  const fs::path d = dir("mimic_corrupt");
  for (const auto& e : fs::directory_iterator(kMimic)) fs::copy_file(e.path(), d / e.path().filename());
  std::string b = read_file_bytes(d / "041s01.dat");
  // Frame 10, ABP = sample 12 of the 16-sample frame: pair 6, first sample -> byte 3*6 of the frame.
  b[10 * 24 + 18] = static_cast<char>(b[10 * 24 + 18] ^ 0x01);
  write(d / "041s01.dat", b);
  // A mismatch is a warning naming the signal: the record still reads.
  const WfdbRecord r = read_wfdb(d / "041s");
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_THAT(r.warnings[0], HasSubstr("041s01.hea:5: segment 041s01 of record 041s: signal 4 (ABP): checksum "
                                       "mismatch: header says -18875, samples sum to "));
  EXPECT_EQ(r.n_frames, 2000);
  WfdbReadOptions o;
  o.verify_checksums = false;
  EXPECT_TRUE(read_wfdb(d / "041s", o).warnings.empty());
  EXPECT_TRUE(read_wfdb(kMimic / "041s").warnings.empty());
}

// ---------------------------------------------------------------- synthetic records

TEST(DataWfdbSynthetic, Format16WithSamplesPerFrame) {
  const fs::path d = dir("syn16");
  // Two signals in one file, spf 1 and 2: each frame is A, B, B.
  const std::vector<int> a{0, 100, -100, 32767, -32768};
  const std::vector<int> bb{1, 2, 3, 4, 5, 6, 7, 8, 9, -10};
  std::vector<int> file;
  for (int f = 0; f < 5; ++f) {
    file.push_back(a[f]);
    file.push_back(bb[2 * f]);
    file.push_back(bb[2 * f + 1]);
  }
  write(d / "s16.dat", encode16(file));
  write(d / "s16.hea", "# a comment before the record line\r\n"
                       "s16 2 250 5\r\n"
                       "s16.dat 16 10(5)/mmHg 16 0 0 " + std::to_string(checksum(a)) + " 0 arterial pressure\r\n"
                       "s16.dat 16x2 0 16 3 1 " + std::to_string(checksum(bb)) + " 0 B\r\n");
  const WfdbRecord r = read_wfdb(d / "s16");
  ASSERT_EQ(r.signals.size(), 2u);
  EXPECT_EQ(r.signals[0].name, "arterial pressure");  // descriptions keep inner spaces
  EXPECT_EQ(r.signals[0].fs_hz, 250);
  EXPECT_EQ(r.signals[1].fs_hz, 500);
  EXPECT_EQ(r.signals[1].units, "mV");  // default units
  ASSERT_EQ(r.signals[0].samples.size(), 5u);
  EXPECT_EQ(r.signals[0].samples[1], (100 - 5) / 10.0);
  EXPECT_EQ(r.signals[0].samples[3], (32767 - 5) / 10.0);
  EXPECT_TRUE(std::isnan(r.signals[0].samples[4]));  // -32768 = invalid
  ASSERT_EQ(r.signals[1].samples.size(), 10u);
  // Gain 0 = uncalibrated: WFDB's default 200 adu/unit; baseline = ADC zero 3.
  for (int i = 0; i < 10; ++i) EXPECT_EQ(r.signals[1].samples[i], (bb[i] - 3) / 200.0) << i;
}

TEST(DataWfdbSynthetic, Format212OddCountsAndTwoFiles) {
  const fs::path d = dir("syn212");
  // Three 212 signals in one file: a frame has 3 samples, so pairs straddle signals and frames;
  // 5 frames = 15 samples, the last packed in 2 bytes. A second file holds a 16-bit signal.
  const std::vector<std::vector<int>> s{{-2047, -1, 0, 1, 2047}, {5, -5, 1000, -2048, 7}, {300, 301, 302, 303, 304}};
  std::vector<int> file;
  for (int f = 0; f < 5; ++f) {
    for (int k = 0; k < 3; ++k) file.push_back(s[k][f]);
  }
  const std::string b = encode212(file);
  ASSERT_EQ(b.size(), 23u);  // 7 pairs x 3 + 2
  write(d / "a.dat", std::string(4, '\x7f') + b);  // with a 4-byte byte offset
  write(d / "b.dat", encode16({9, 8, 7, 6, 5}));
  std::string hea = "t212 4 100\n";  // no number of samples: from the file sizes
  for (int k = 0; k < 3; ++k) {
    hea += "a.dat 212+4 1(-10)/mmHg 12 0 0 " + std::to_string(checksum(s[k])) + " 0 S" + std::to_string(k) + "\n";
  }
  hea += "b.dat 16 2/mmHg 16 0 9 35 0 T\n";
  write(d / "t212.hea", hea);
  const WfdbRecord r = read_wfdb(d / "t212");
  EXPECT_EQ(r.n_frames, 5);
  for (int k = 0; k < 3; ++k) {
    for (int f = 0; f < 5; ++f) {
      if (s[k][f] == -2048) {
        EXPECT_TRUE(std::isnan(r.signals[k].samples[f]));
      } else {
        EXPECT_EQ(r.signals[k].samples[f], s[k][f] + 10) << k << "," << f;
      }
    }
  }
  EXPECT_EQ(r.find("T")->samples, (std::vector<double>{4.5, 4, 3.5, 3, 2.5}));
}

TEST(DataWfdbSynthetic, MultiSegmentWithNullSegment) {
  const fs::path d = dir("multi");
  auto seg = [&](const std::string& name, const std::vector<int>& v, int gain) {
    write(d / (name + ".dat"), encode16(v));
    write(d / (name + ".hea"), name + " 1 50 " + std::to_string(v.size()) + "\n" + name + ".dat 16 " +
                                   std::to_string(gain) + "/mmHg 16 0 0 " + std::to_string(checksum(v)) +
                                   " 0 ABP\n");
  };
  seg("m_1", {10, 20, 30}, 10);
  seg("m_2", {100, 200}, 100);  // another gain in the next segment: converted per segment
  write(d / "m.hea", "m/3 1 50 7\nm_1 3\n~ 2\nm_2 2\n");
  const WfdbRecord r = read_wfdb(d / "m");
  EXPECT_EQ(r.n_frames, 7);
  EXPECT_EQ(r.segment_names, (std::vector<std::string>{"m_1", "~", "m_2"}));
  const auto& v = r.signals.at(0).samples;
  ASSERT_EQ(v.size(), 7u);
  EXPECT_EQ(v[0], 1);
  EXPECT_EQ(v[2], 3);
  EXPECT_TRUE(std::isnan(v[3]));
  EXPECT_TRUE(std::isnan(v[4]));
  EXPECT_EQ(v[5], 1);
  EXPECT_EQ(v[6], 2);
}

TEST(DataWfdbSynthetic, VariableLayoutMatchesByName) {
  const fs::path d = dir("layout");
  write(d / "v_layout.hea", "v_layout 2 50 0\n~ 0 1/mmHg 16 0 0 0 0 ABP\n~ 0 1/mmHg 16 0 0 0 0 PAP\n");
  write(d / "v_1.dat", encode16({7, 8}));
  write(d / "v_1.hea", "v_1 1 50 2\nv_1.dat 16 1/mmHg 16 0 0 15 0 PAP\n");  // PAP only; checksum 7+8
  write(d / "v_2.dat", encode16({1, 50, 2, 60}));
  write(d / "v_2.hea", "v_2 2 50 2\nv_2.dat 16 1/mmHg\nv_2.dat 16 1/mmHg 16 0 0 110 0 ABP\n");
  // v_2's first signal has no description: not in the layout.
  write(d / "v.hea", "v/3 2 50 4\nv_layout 0\nv_1 2\nv_2 2\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "v"); }),
            (d / "v_2.hea").string() + ":2: segment v_2 of record v: signal '' is not in the layout v_layout");
  write(d / "v_2.hea", "v_2 2 50 2\nv_2.dat 16 1/mmHg 16 0 0 3 0 PAP\nv_2.dat 16 1/mmHg 16 0 0 110 0 ABP\n");
  const WfdbRecord r = read_wfdb(d / "v");
  ASSERT_EQ(r.signals.size(), 2u);
  const auto& abp = r.find("ABP")->samples;
  const auto& pap = r.find("PAP")->samples;
  EXPECT_TRUE(std::isnan(abp[0]) && std::isnan(abp[1]));  // absent from v_1
  EXPECT_EQ(abp[2], 50);
  EXPECT_EQ(abp[3], 60);
  EXPECT_EQ(pap, (std::vector<double>{7, 8, 1, 2}));
}

// ---------------------------------------------------------------- header errors

namespace {

std::string header_error(const std::string& text) {
  return error_of([&] { parse_wfdb_header(text, "r.hea"); });
}

}  // namespace

TEST(DataWfdbHeader, RecordLine) {
  EXPECT_EQ(header_error(""), "r.hea: header file is empty");
  EXPECT_EQ(header_error("# only a comment\n"), "r.hea: header has no record line");
  EXPECT_EQ(header_error("r\n"), "r.hea:1: record line needs at least a name and a number of signals");
  EXPECT_EQ(header_error("r two\n"), "r.hea:1: bad number of signals 'two'");
  EXPECT_EQ(header_error("r 1 -5\n"), "r.hea:1: bad sampling frequency '-5' (expected Hz > 0)");
  EXPECT_EQ(header_error("r 1 125 1e3\n"), "r.hea:1: bad number of samples '1e3'");
  EXPECT_EQ(header_error("r:x 1\n"), "r.hea:1: bad record name 'r:x'");
  EXPECT_EQ(header_error("../r 1\n"), "r.hea:1: bad number of segments in '../r' (expected name/N, N >= 1)");
  EXPECT_EQ(header_error("r/0 1\n"), "r.hea:1: bad number of segments in 'r/0' (expected name/N, N >= 1)");
  EXPECT_EQ(header_error("r 0 125 10 0:0:0 1/1/2000 extra\n"), "r.hea:1: record line has text after the base date: 'extra'");
  EXPECT_EQ(header_error(std::string("r 1\n\x01\x02", 6)), "r.hea:2: header file looks binary (byte at offset 4)");
}

TEST(DataWfdbHeader, SignalLines) {
  EXPECT_EQ(header_error("r 2 125 10\nr.dat 212\n"), "r.hea:1: header has 1 signal lines, record line says 2");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212\nr.dat 212\n"), "r.hea:3: unexpected line after the 1 signal lines");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 13\n"),
            "r.hea:2: signal 1: format 13 is not supported (supported: 8, 16, 24, 32, 61, 80, 160, 212, 310, 311, "
            "508, 516, 524, and 0 for null signals)");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212x0\n"), "r.hea:2: signal 1: bad samples per frame in '212x0' (expected 1-65536)");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212:-2\n"), "r.hea:2: signal 1: skew -2 must be within 0-1000000000 frames");
  EXPECT_EQ(header_error("r 2 125 10\nr.flac 516x2\nr.flac 516\n"),
            "r.hea:3: signal 2: 1 samples per frame, the previous signal of FLAC file r.flac has 2 (a FLAC file "
            "needs the same for all its signals)");
  EXPECT_EQ(header_error("r 2 125 10\nr.dat 16 200/mV\nr.dat 16 abc/mV\n"), "r.hea:3: signal 2: bad ADC gain 'abc/mV'");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 16 20(x)/mmHg\n"), "r.hea:2: signal 1: bad baseline in ADC gain '20(x)/mmHg'");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 16 20/\n"), "r.hea:2: signal 1: empty units in '20/'");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 16 20 99\n"), "r.hea:2: signal 1: bad ADC resolution '99' (bits, 0-32)");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 16 20 16 0 0 70000\n"), "r.hea:2: signal 1: bad checksum '70000' (16-bit)");
  EXPECT_EQ(header_error("r 1 125 10\n../x.dat 16\n"), "r.hea:2: signal 1: bad signal file name '../x.dat'");
  EXPECT_EQ(header_error("r 2 125 10\na.dat 16\na.dat 212\n"),
            "r.hea:3: signal 2: format 212 differs from format 16 of the previous signal in the same file a.dat");
  EXPECT_EQ(header_error("r 3 125 10\na.dat 16\nb.dat 16\na.dat 16\n"),
            "r.hea:4: signal 3: signals of file a.dat are not consecutive (also signal 1)");
}

TEST(DataWfdbHeader, SegmentLinesAndNesting) {
  EXPECT_EQ(header_error("m/2 1 125 10\ns1 5\n"), "r.hea:1: header has 1 segment lines, record line says 2");
  EXPECT_EQ(header_error("m/2 1 125 10\ns1 5\ns2 6\n"), "r.hea:1: segments add up to 11 samples, record line says 10");
  EXPECT_EQ(header_error("m/2 1 125\ns1 5\ns2 0\n"), "r.hea:3: segment s2 has 0 samples (only the first, layout, segment may)");
  EXPECT_EQ(header_error("m/1 1 125\ns/1 5\n"), "r.hea:2: bad segment name 's/1'");

  const fs::path d = dir("nesting");
  write(d / "m.hea", "m/1 1 125 5\nm 5\n");  // the segment is the record itself
  EXPECT_EQ(error_of([&] { read_wfdb(d / "m"); }),
            (d / "m.hea").string() + ":1: segment m of record m: a segment may not itself be multi-segment");
  write(d / "n.hea", "n/1 1 125 5\nn_1 5\n");
  write(d / "n_1.hea", "n_1 1 250 5\nn_1.dat 16 1/mmHg bad\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "n"); }),
            (d / "n_1.hea").string() + ":2: segment n_1 of record n: signal 1: bad ADC resolution 'bad' (bits, 0-32)");
  write(d / "n_1.hea", "n_1 1 250 5\nn_1.dat 16 1/mmHg\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "n"); }),
            (d / "n_1.hea").string() + ":1: segment n_1 of record n: sampling frequency 250 Hz differs from the record's 125 Hz");
  write(d / "n_1.hea", "n_1 1 125 6\nn_1.dat 16 1/mmHg\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "n"); }),
            (d / "n_1.hea").string() + ":1: segment n_1 of record n: segment header says 6 samples, the record's segment list says 5");
  write(d / "w.hea", "other 1 125 5\nw.dat 16\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "w"); }),
            (d / "w.hea").string() + ":1: record line names record 'other', expected 'w' (the header's file name)");
}

TEST(DataWfdbHeader, MemoryGuard) {
  const fs::path d = dir("guard");
  write(d / "g.hea", "g 1 125 1000000000\ng.dat 16\n");
  write(d / "g.dat", encode16({1, 2}));
  WfdbReadOptions o;
  o.max_samples_per_signal = 1000;
  // Checked before anything is decoded or allocated.
  EXPECT_EQ(error_of([&] { read_wfdb(d / "g", o); }),
            (d / "g.hea").string() + ":2: 1000000000 frames x 1 samples exceed max_samples_per_signal=1000");
  write(d / "h.hea", "h/1 1 125\n~ 1000000000000\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "h", o); }),
            (d / "h.hea").string() + ":2: record exceeds max_samples_per_signal=1000 frames");
}

// ---------------------------------------------------------------- in-memory loader

TEST(DataWfdbMemory, LoaderReadsTheSameAsFiles) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::directory_iterator(kMimic)) files[e.path().filename().string()] = read_file_bytes(e.path());
  const WfdbLoader load = [&](const std::string& name) -> std::optional<std::string> {
    const auto it = files.find(name);
    if (it == files.end()) return std::nullopt;
    return it->second;
  };
  const WfdbRecord m = read_wfdb("041s", load);
  const WfdbRecord f = read_wfdb(kMimic / "041s");
  ASSERT_EQ(m.signals.size(), f.signals.size());
  EXPECT_EQ(m.find("ABP")->samples, f.find("ABP")->samples);
  files.erase("041s02.dat");
  EXPECT_EQ(error_of([&] { read_wfdb("041s", load, {}, "mem"); }),
            "mem/041s02.hea:2: segment 041s02 of record 041s: signal file 041s02.dat not found");
}

// ---------------------------------------------------------------- beat detector on analytic waveforms

namespace {

// ABP-like pulse: rises as a quarter sine to SBP in 0.12 s, decays exponentially (tau 0.25 s),
// rescaled to reach DBP exactly at the end of the beat.
std::vector<double> pulse_train(double fs, double hr, double sbp, double dbp, double seconds) {
  const double T = 60.0 / hr, tr = 0.12, tau = 0.25;
  const double e_end = std::exp(-(T - tr) / tau);
  std::vector<double> p(static_cast<std::size_t>(seconds * fs));
  for (std::size_t k = 0; k < p.size(); ++k) {
    const double t = static_cast<double>(k) / fs + 0.3;  // start in diastole
    const double ph = std::fmod(t, T);
    const double shape = ph < tr ? std::sin(std::numbers::pi / 2 * ph / tr)
                                 : (std::exp(-(ph - tr) / tau) - e_end) / (1 - e_end);
    p[k] = dbp + (sbp - dbp) * shape;
  }
  return p;
}

}  // namespace

TEST(DataBeats, AnalyticPulseTrain) {
  const auto p = pulse_train(125, 72, 120, 80, 60);
  const BeatSeries b = detect_beats(p, 125);
  // 60 s at 72 bpm: 72 onsets minus the partial ends.
  EXPECT_GE(b.time_s.size(), 70u);
  EXPECT_LE(b.time_s.size(), 71u);
  EXPECT_NEAR(mean(b.hr_bpm), 72, 0.05);
  for (std::size_t i = 0; i < b.time_s.size(); ++i) {
    // The peak is a cusp (sine rise, exponential fall): samples 8 ms apart miss it by at most
    // ~0.165 mmHg, where the rise-side deficit 40 (1 - cos) equals the fall-side 40 (1 - exp).
    EXPECT_NEAR(b.sbp_mmHg[i], 120, 0.2) << i;
    EXPECT_NEAR(b.dbp_mmHg[i], 80, 0.5) << i;
    EXPECT_NEAR(b.hr_bpm[i], 72, 0.7) << i;       // 104 or 105 samples a beat
  }
  EXPECT_EQ(b.n_rejected, 0u);
}

TEST(DataBeats, GapsSplitRunsAndFlatSignalsGiveNoBeats) {
  auto p = pulse_train(250, 90, 140, 70, 30);
  for (std::size_t k = 2500; k < 3000; ++k) p[k] = std::nan("");  // 2 s gap from 10 s
  const BeatSeries b = detect_beats(p, 250);
  for (std::size_t i = 0; i < b.time_s.size(); ++i) {
    EXPECT_FALSE(b.onset_s[i] < 12.0 && b.time_s[i] > 10.0) << "beat spans the gap at " << b.onset_s[i];
  }
  EXPECT_NEAR(mean(b.hr_bpm), 90, 0.1);
  EXPECT_GE(b.time_s.size(), 38u);  // 45 beats in 30 s, minus the gap's and the run ends'
  const std::vector<double> flat(5000, 93.0);
  EXPECT_EQ(detect_beats(flat, 125).time_s.size(), 0u);
  EXPECT_EQ(detect_beats(std::vector<double>{}, 125).time_s.size(), 0u);
  EXPECT_THROW(detect_beats(flat, 0), cvsid::InputError);
  BeatOptions o;
  o.threshold_fraction = 0;
  EXPECT_THROW(detect_beats(flat, 125, o), cvsid::InputError);
}

// ---------------------------------------------------------------- every storage format, bit-exact

namespace {

// Independent encoders of signal(5)'s formats, written from the specification for this test
// (file-order samples -> bytes). Format 8 takes the first differences (computed by the caller).
void put16le(std::string& b, std::uint32_t u) {
  b += static_cast<char>(u & 0xFF);
  b += static_cast<char>((u >> 8) & 0xFF);
}
std::string encode_format(int format, const std::vector<int>& v) {
  std::string b;
  switch (format) {
    case 8:
      for (int x : v) b += static_cast<char>(static_cast<std::int8_t>(x));
      break;
    case 80:
      for (int x : v) b += static_cast<char>(static_cast<std::uint8_t>(x + 128));
      break;
    case 16: return encode16(v);
    case 61:
      for (int x : v) {
        const auto u = static_cast<std::uint16_t>(static_cast<std::int16_t>(x));
        b += static_cast<char>(u >> 8);
        b += static_cast<char>(u & 0xFF);
      }
      break;
    case 160:
      for (int x : v) put16le(b, static_cast<std::uint32_t>(x + 32768));
      break;
    case 24:
      for (int x : v) {
        const auto u = static_cast<std::uint32_t>(x);
        b += static_cast<char>(u & 0xFF);
        b += static_cast<char>((u >> 8) & 0xFF);
        b += static_cast<char>((u >> 16) & 0xFF);
      }
      break;
    case 32:
      for (int x : v) {
        const auto u = static_cast<std::uint32_t>(x);
        for (int k = 0; k < 4; ++k) b += static_cast<char>((u >> (8 * k)) & 0xFF);
      }
      break;
    case 212: return encode212(v);
    case 310:  // words w0 = s0 << 1 | (s2 & 0x1F) << 11, w1 = s1 << 1 | (s2 >> 5) << 11
      for (std::size_t i = 0; i < v.size(); i += 3) {
        const std::uint32_t a = static_cast<std::uint32_t>(v[i]) & 0x3FF;
        const std::uint32_t c = i + 1 < v.size() ? static_cast<std::uint32_t>(v[i + 1]) & 0x3FF : 0;
        const std::uint32_t e = i + 2 < v.size() ? static_cast<std::uint32_t>(v[i + 2]) & 0x3FF : 0;
        put16le(b, (a << 1) | ((e & 0x1F) << 11));
        if (i + 1 < v.size()) put16le(b, (c << 1) | ((e >> 5) << 11));
      }
      break;
    case 311:  // one 32-bit little-endian word: bits 0-9, 10-19, 20-29
      for (std::size_t i = 0; i < v.size(); i += 3) {
        std::uint32_t w = static_cast<std::uint32_t>(v[i]) & 0x3FF;
        if (i + 1 < v.size()) w |= (static_cast<std::uint32_t>(v[i + 1]) & 0x3FF) << 10;
        if (i + 2 < v.size()) w |= (static_cast<std::uint32_t>(v[i + 2]) & 0x3FF) << 20;
        const std::size_t nbytes = i + 2 < v.size() ? 4 : (i + 1 < v.size() ? 3 : 2);
        for (std::size_t k = 0; k < nbytes; ++k) b += static_cast<char>((w >> (8 * k)) & 0xFF);
      }
      break;
    default: ADD_FAILURE() << "no encoder for format " << format;
  }
  return b;
}

// FLAC through libFLAC's encoder (the reader uses only its decoder): channels = signals.
FLAC__StreamEncoderWriteStatus flac_write(const FLAC__StreamEncoder*, const FLAC__byte buffer[], size_t bytes,
                                          uint32_t, uint32_t, void* client) {
  static_cast<std::string*>(client)->append(reinterpret_cast<const char*>(buffer), bytes);
  return FLAC__STREAM_ENCODER_WRITE_STATUS_OK;
}
std::string encode_flac(int bits, const std::vector<std::vector<int>>& channels) {
  std::string out;
  FLAC__StreamEncoder* e = FLAC__stream_encoder_new();
  EXPECT_NE(e, nullptr);
  FLAC__stream_encoder_set_channels(e, static_cast<uint32_t>(channels.size()));
  FLAC__stream_encoder_set_bits_per_sample(e, static_cast<uint32_t>(bits));
  FLAC__stream_encoder_set_sample_rate(e, 1000);
  FLAC__stream_encoder_set_compression_level(e, 5);
  FLAC__stream_encoder_set_blocksize(e, 64);  // several FLAC frames even for short signals
  EXPECT_EQ(FLAC__stream_encoder_init_stream(e, flac_write, nullptr, nullptr, nullptr, &out),
            FLAC__STREAM_ENCODER_INIT_STATUS_OK);
  const std::size_t n = channels[0].size();
  std::vector<FLAC__int32> inter;
  for (std::size_t i = 0; i < n; ++i) {
    for (const auto& c : channels) inter.push_back(c[i]);
  }
  EXPECT_TRUE(FLAC__stream_encoder_process_interleaved(e, inter.data(), static_cast<uint32_t>(n)));
  EXPECT_TRUE(FLAC__stream_encoder_finish(e));
  FLAC__stream_encoder_delete(e);
  return out;
}

// "f<format>", built with append: GCC 12 gives a false -Wrestrict warning for "f" + std::string.
std::string fname(int format) { return std::string("f").append(std::to_string(format)); }

struct FormatCase {
  int format;
  int bits;                       // sample range is [-2^(bits-1), 2^(bits-1) - 1]
  std::optional<int> invalid;
};
const std::vector<FormatCase> kFormatCases{
    {8, 8, std::nullopt}, {16, 16, -32768},    {24, 24, -(1 << 23)}, {32, 32, INT32_MIN}, {61, 16, -32768},
    {80, 8, -128},        {160, 16, -32768},   {212, 12, -2048},     {310, 10, -512},     {311, 10, -512},
    {508, 8, -128},       {516, 16, -32768},   {524, 24, -(1 << 23)}};

// Deterministic pseudo-random samples (64-bit LCG, Knuth's MMIX constants).
struct Lcg {
  std::uint64_t s;
  std::int64_t next(std::int64_t lo, std::int64_t hi) {  // uniform-ish in [lo, hi]
    s = s * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + static_cast<std::int64_t>((s >> 11) % static_cast<std::uint64_t>(hi - lo + 1));
  }
};

int checksum64(const std::vector<std::int64_t>& v) {
  std::int64_t s = 0;
  for (auto x : v) s += x;
  const std::int64_t m = ((s % 65536) + 65536) % 65536;
  return static_cast<int>(m > 32767 ? m - 65536 : m);
}

// One record of three signals in one file, after an offset (5 bytes; FLAC: 3 samples per
// channel): A (spf 1, gain 20, baseline -1600, mmHg), B (spf 2,
// uncalibrated gain 0 -> 200, baseline = ADC zero 3), C (spf 1, skew 2, gain 100, no baseline ->
// ADC zero 7). FLAC files need equal spf: there all three have spf 2. The file holds
// `file_frames` frames; the header says `frames`. Returns, per signal, the expected ADC values
// of the record (nullopt = NaN expected).
struct Built {
  std::vector<std::vector<std::optional<std::int64_t>>> expect;
  std::vector<std::int64_t> header_checksum;
};
Built build_record(const fs::path& d, const FormatCase& fc, int frames, int file_frames, int checksum_bias = 0) {
  const bool flac = fc.format > 500;
  const std::vector<int> spf{flac ? 2 : 1, 2, flac ? 2 : 1};
  const std::vector<int> skew{0, 0, 2};
  const std::int64_t lo = fc.bits == 32 ? INT32_MIN : -(std::int64_t{1} << (fc.bits - 1));
  const std::int64_t hi = fc.bits == 32 ? INT32_MAX : (std::int64_t{1} << (fc.bits - 1)) - 1;
  const std::int64_t init = 10;  // format 8: initial value of every signal
  Lcg rng{static_cast<std::uint64_t>(fc.format) * 7919u + static_cast<std::uint64_t>(frames)};
  // File-level sequences per signal (file_frames * spf samples each).
  std::vector<std::vector<std::int64_t>> file(3);
  for (int k = 0; k < 3; ++k) {
    std::int64_t prev = init;
    for (int i = 0; i < file_frames * spf[k]; ++i) {
      std::int64_t v;
      if (fc.format == 8) {  // a random walk whose steps fit in a byte
        v = std::clamp<std::int64_t>(prev + rng.next(-127, 127), lo + 1, hi);
        prev = v;
      } else {
        v = rng.next(lo + 1, hi);  // everything but the invalid code...
      }
      file[k].push_back(v);
    }
  }
  if (fc.invalid) file[0][3] = *fc.invalid;  // ...which appears once, in A
  if (fc.format != 8) {                      // the extremes in B (format 8: steps of a byte only)
    file[1][1] = hi;
    file[1][2] = lo + 1;
  }
  // Format 8 stores per-signal first differences.
  std::vector<std::vector<std::int64_t>> stored = file;
  if (fc.format == 8) {
    for (int k = 0; k < 3; ++k) {
      std::int64_t prev = init;
      for (auto& x : stored[k]) {
        const std::int64_t dlt = x - prev;
        prev = x;
        x = dlt;
      }
    }
  }
  std::string bytes;
  if (flac) {
    // "+3": a FLAC offset counts samples per channel; 3 leading samples to be skipped.
    std::vector<std::vector<int>> ch(3, std::vector<int>{7, -7, 77});
    for (int k = 0; k < 3; ++k) ch[k].insert(ch[k].end(), stored[k].begin(), stored[k].end());
    bytes = encode_flac(fc.bits, ch);
  } else {
    std::vector<int> order;
    for (int f = 0; f < file_frames; ++f) {
      for (int k = 0; k < 3; ++k) {
        for (int m = 0; m < spf[k]; ++m) order.push_back(static_cast<int>(stored[k][f * spf[k] + m]));
      }
    }
    bytes = std::string(5, '\x55') + encode_format(fc.format, order);  // 5-byte byte offset
  }
  const std::string file_name = fname(fc.format) + (flac ? ".flac" : ".dat");
  write(d / file_name, bytes);

  Built out;
  out.expect.resize(3);
  for (int k = 0; k < 3; ++k) {
    std::vector<std::int64_t> sig;
    for (int i = 0; i < frames * spf[k]; ++i) {
      const int src = i + skew[k] * spf[k];
      if (src < file_frames * spf[k]) {
        const std::int64_t v = file[k][static_cast<std::size_t>(src)];
        sig.push_back(v);
        out.expect[k].push_back(fc.invalid && v == *fc.invalid ? std::nullopt : std::optional(v));
      } else {
        out.expect[k].push_back(std::nullopt);  // skewed past the end of the file
      }
    }
    out.header_checksum.push_back(checksum64(sig) + (k == 1 ? checksum_bias : 0));
  }
  const std::string off = flac ? "+3" : "+5";
  const std::string f = std::to_string(fc.format);
  const std::string rec = fname(fc.format);
  std::string hea = rec + " 3 250 " + std::to_string(frames) + "\n";
  hea += file_name + " " + f + (spf[0] > 1 ? "x2" : "") + off + " 20(-1600)/mmHg " + std::to_string(fc.bits) +
         " 0 " + std::to_string(init) + " " + std::to_string(out.header_checksum[0]) + " 0 A\n";
  hea += file_name + " " + f + "x2 0 0 3 " + std::to_string(init) + " " + std::to_string(out.header_checksum[1]) +
         " 0 B\n";
  hea += file_name + " " + f + (spf[2] > 1 ? "x2" : "") + ":2 100/mV 0 7 " + std::to_string(init) + " " +
         std::to_string(out.header_checksum[2]) + " 0 C\n";
  write(d / (rec + ".hea"), hea);
  return out;
}

void expect_signals(const WfdbRecord& r, const Built& b, int format) {
  const std::vector<double> gain{20, 200, 100}, base{-1600, 3, 7};
  ASSERT_EQ(r.signals.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    const auto& v = r.signals[k].samples;
    ASSERT_EQ(v.size(), b.expect[k].size()) << "format " << format << " signal " << k;
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (!b.expect[k][i]) {
        EXPECT_TRUE(std::isnan(v[i])) << "format " << format << " signal " << k << " sample " << i;
      } else {
        // Bit-exact: the same single division the definition gives.
        EXPECT_EQ(v[i], (static_cast<double>(*b.expect[k][i]) - base[k]) / gain[k])
            << "format " << format << " signal " << k << " sample " << i;
      }
    }
  }
}

}  // namespace

TEST(DataWfdbFormats, EveryFormatRoundTripsWithSpfSkewAndOffset) {
  for (const auto& fc : kFormatCases) {
    const fs::path d = dir("fmt" + std::to_string(fc.format));
    // 41 frames read, 43 in the file: the skewed signal C is complete; odd sample counts leave
    // partial groups at the end of 212/310/311 files.
    const Built b = build_record(d, fc, 41, 43);
    const WfdbRecord r = read_wfdb(d / (fname(fc.format)));
    EXPECT_TRUE(r.warnings.empty()) << fc.format << ": " << (r.warnings.empty() ? "" : r.warnings[0]);
    EXPECT_EQ(r.n_frames, 41);
    expect_signals(r, b, fc.format);
    EXPECT_EQ(r.signals[1].fs_hz, 500);
    EXPECT_EQ(r.signals[2].units, "mV");
    // ADC limits: B's extremes are the lowest/highest valid codes of the format.
    ASSERT_EQ(r.signals[1].adc.size(), 1u);
    // B: ADC zero 3, the format's resolution: codes 3 -/+ 2^(bits-1) within the format's valid
    // codes (the invalid one excluded), over the gain 200 around the baseline 3.
    const double half = std::ldexp(1.0, fc.bits - 1);
    const double fmt_lo = fc.format == 8 ? 3 - half : -half + 1, fmt_hi = fc.format == 8 ? 3 + half - 1 : half - 1;
    EXPECT_EQ(r.signals[1].adc[0].low, (std::max(3 - half, fmt_lo) - 3) / 200) << fc.format;
    EXPECT_EQ(r.signals[1].adc[0].high, (std::min(3 + half - 1, fmt_hi) - 3) / 200) << fc.format;
  }
}

TEST(DataWfdbFormats, SkewPastTheEndIsAGapAndChecksumMismatchWarns) {
  for (const auto& fc : kFormatCases) {
    const fs::path d = dir("fmtend" + std::to_string(fc.format));
    // The file has exactly the header's 30 frames: C's last 2 samples lie past its end.
    const Built b = build_record(d, fc, 30, 30, /*checksum_bias=*/1);
    const WfdbRecord r = read_wfdb(d / (fname(fc.format)));
    expect_signals(r, b, fc.format);
    const std::size_t nc = r.signals[2].samples.size();
    EXPECT_TRUE(std::isnan(r.signals[2].samples[nc - 1]) && std::isnan(r.signals[2].samples[nc - 2])) << fc.format;
    ASSERT_EQ(r.warnings.size(), 1u) << fc.format;
    EXPECT_EQ(r.warnings[0], (d / (fname(fc.format) + ".hea")).string() +
                                 ":3: signal 2 (B): checksum mismatch: header says " +
                                 std::to_string(b.header_checksum[1]) + ", samples sum to " +
                                 std::to_string(b.header_checksum[1] - 1) +
                                 " (corrupt or misaligned signal file " + fname(fc.format) +
                                 (fc.format > 500 ? ".flac" : ".dat") + "?)");
  }
}

TEST(DataWfdbFormats, ShortAndCorruptFiles) {
  const fs::path d = dir("fmtbad");
  build_record(d, {24, 24, -(1 << 23)}, 41, 43);
  const std::string full = read_file_bytes(d / "f24.dat");
  write(d / "f24.dat", full.substr(0, 5 + 3 * (4 * 40 + 3)));  // 40 whole frames + 3 samples
  EXPECT_EQ(error_of([&] { read_wfdb(d / "f24"); }),
            (d / "f24.hea").string() + ":2: signal file f24.dat has 163 samples, header says 164 (41 frames x 4 samples)");
  build_record(d, {516, 16, -32768}, 41, 43);
  std::string fl = read_file_bytes(d / "f516.flac");
  std::string riff = fl;
  riff.replace(0, 4, "RIFF");
  write(d / "f516.flac", riff);
  EXPECT_EQ(error_of([&] { read_wfdb(d / "f516"); }),
            (d / "f516.hea").string() + ":2: signal file f516.flac: not a FLAC stream (no 'fLaC' signature)");
  fl[fl.size() / 2] = static_cast<char>(fl[fl.size() / 2] ^ 0x5A);  // a corrupt frame
  write(d / "f516.flac", fl);
  EXPECT_THAT(error_of([&] { read_wfdb(d / "f516"); }), HasSubstr("f516.hea:2: signal file f516.flac: FLAC decoding error: "));
  // A FLAC file with the wrong number of channels for the header.
  write(d / "f516.flac", encode_flac(16, {{1, 2, 3, 4}}));
  EXPECT_EQ(error_of([&] { read_wfdb(d / "f516"); }),
            (d / "f516.hea").string() + ":2: signal file f516.flac: FLAC stream has 1 channels, the header has 3 signals in this file");
  // The memory guard applies before a FLAC stream is decoded.
  build_record(d, {516, 16, -32768}, 41, 43);
  WfdbReadOptions small;
  small.max_samples_per_signal = 50;
  EXPECT_EQ(error_of([&] { read_wfdb(d / "f516", small); }),
            (d / "f516.hea").string() + ":2: 41 frames x 2 samples exceed max_samples_per_signal=50");
  // More bits than the format allows.
  build_record(d, {508, 8, -128}, 10, 12);
  write(d / "f508.flac", encode_flac(16, {std::vector<int>(24, 1), std::vector<int>(24, 2), std::vector<int>(24, 3)}));
  EXPECT_EQ(error_of([&] { read_wfdb(d / "f508"); }),
            (d / "f508.hea").string() + ":2: signal file f508.flac: FLAC stream has 16-bit samples, format allows at most 8");
}

TEST(DataWfdbFormats, VariableLayoutAcrossFormatsWithAbsentSignalsAndNullSegments) {
  const fs::path d = dir("mixed");
  // Layout: ABP, PAP, ECG. Segment 1 (format 80): ABP and ECG; null segment; segment 2 (FLAC
  // 516): PAP only; segment 3 (311): all three, another ABP gain.
  write(d / "x_layout.hea", "x_layout 3 125 0\n~ 0 1/mmHg 16 0 0 0 0 ABP\n~ 0 1/mmHg 16 0 0 0 0 PAP\n"
                            "~ 0x2 100/mV 16 0 0 0 0 ECG\n");
  const std::vector<int> abp1{10, 20, 30}, ecg1{-5, 5, 0, 1, 2, 3};  // ECG spf 2
  std::vector<int> o1;
  for (int f = 0; f < 3; ++f) o1.insert(o1.end(), {abp1[f], ecg1[2 * f], ecg1[2 * f + 1]});
  write(d / "x_1.dat", encode_format(80, o1));
  write(d / "x_1.hea", "x_1 2 125 3\nx_1.dat 80 2/mmHg 8 0 0 " + std::to_string(checksum(abp1)) +
                           " 0 ABP\nx_1.dat 80x2 100/mV 8 0 0 " + std::to_string(checksum(ecg1)) + " 0 ECG\n");
  const std::vector<int> pap2{100, -32768, 300, 400};
  write(d / "x_2.flac", encode_flac(16, {pap2}));
  write(d / "x_2.hea", "x_2 1 125 4\nx_2.flac 516 10/mmHg 16 0 0 " + std::to_string(checksum(pap2)) + " 0 PAP\n");
  const std::vector<int> abp3{500, 511}, pap3{-1, 1}, ecg3{7, 8, 9, -511};
  std::vector<int> o3;
  for (int f = 0; f < 2; ++f) o3.insert(o3.end(), {abp3[f], pap3[f], ecg3[2 * f], ecg3[2 * f + 1]});
  write(d / "x_3.dat", encode_format(311, o3));
  write(d / "x_3.hea", "x_3 3 125 2\nx_3.dat 311 5/mmHg\nx_3.dat 311 1/mmHg\nx_3.dat 311x2 100/mV\n"
                       "# no descriptions: not matchable\n");
  write(d / "x.hea", "x/5 3 125 11\nx_layout 0\nx_1 3\n~ 2\nx_2 4\nx_3 2\n");
  EXPECT_EQ(error_of([&] { read_wfdb(d / "x"); }),
            (d / "x_3.hea").string() + ":2: segment x_3 of record x: signal '' is not in the layout x_layout");
  write(d / "x_3.hea", "x_3 3 125 2\nx_3.dat 311 5/mmHg 10 0 0 0 0 ABP\nx_3.dat 311 1/mmHg 10 0 0 0 0 PAP\n"
                       "x_3.dat 311x2 100/mV 10 0 0 0 0 ECG\n");
  const WfdbRecord r = read_wfdb(d / "x");
  const double n = std::nan("");
  auto same = [](const std::vector<double>& a, const std::vector<double>& b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (!(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])))) return false;
    }
    return true;
  };
  EXPECT_EQ(r.n_frames, 11);
  EXPECT_TRUE(same(r.find("ABP")->samples, {5, 10, 15, n, n, n, n, n, n, 100, 102.2}));
  EXPECT_TRUE(same(r.find("PAP")->samples, {n, n, n, n, n, 10, n, 30, 40, -1, 1}));
  const std::vector<double> ecg{-0.05, 0.05, 0, 0.01, 0.02, 0.03, n, n, n, n, n, n, n, n, n, n, n, n, 0.07, 0.08, 0.09, -5.11};
  EXPECT_TRUE(same(r.find("ECG")->samples, ecg));
  // x_3's header checksums are all 0: ABP sums to 1011 and ECG to -487 (warnings), PAP to 0.
  ASSERT_EQ(r.warnings.size(), 2u);
  EXPECT_THAT(r.warnings[0], HasSubstr("x_3.hea:2: segment x_3 of record x: signal 1 (ABP): checksum mismatch: "
                                       "header says 0, samples sum to 1011"));
  EXPECT_THAT(r.warnings[1], HasSubstr("signal 3 (ECG): checksum mismatch: header says 0, samples sum to -487"));
  // ADC spans: one per segment carrying the signal.
  ASSERT_EQ(r.find("ABP")->adc.size(), 2u);
  EXPECT_EQ(r.find("ABP")->adc[1].first, 9);
  EXPECT_EQ(r.find("ABP")->adc[1].high, 511 / 5.0);
}

TEST(DataWfdbFormats, DefaultPressureChannel) {
  const fs::path d = dir("chan");
  write(d / "c.dat", encode16({1, 2, 3, 4}));
  write(d / "c.hea", "c 2 125 2\nc.dat 16 1/mV 16 0 0 0 0 II\nc.dat 16 1/mmHg 16 0 0 0 0 Art\n");
  const WfdbRecord r = read_wfdb(d / "c");
  EXPECT_EQ(pressure_channel(r).name, "Art");  // ART, any case
  EXPECT_EQ(pressure_channel(r, "II").name, "II");
  write(d / "c.hea", "c 2 125 2\nc.dat 16 1/mV 16 0 0 0 0 II\nc.dat 16 1/mmHg 16 0 0 0 0 CVP\n");
  EXPECT_EQ(error_of([&] { pressure_channel(read_wfdb(d / "c")); }),
            "record c: no arterial pressure signal (tried ABP, ART, AOBP, BP, IABP, AO, FAP, UAP, RAD; choose one "
            "with --channel; signals: II, CVP)");
}

// ---------------------------------------------------------------- beat quality rules

TEST(DataBeats, QualityRulesRejectAndCountByReason) {
  const double fs = 125;
  const auto clean = pulse_train(fs, 72, 120, 80, 60);
  const BeatSeries ref = detect_beats(clean, fs);
  ASSERT_EQ(ref.n_rejected, 0u);
  const std::size_t n = ref.time_s.size();

  // Threshold rules on the clean train (every beat 120/80 at 72 bpm) by moving the limits.
  auto all_rejected = [&](auto set, std::size_t BeatRejections::*field) {
    BeatOptions o;
    set(o);
    const BeatSeries b = detect_beats(clean, fs, o);
    EXPECT_EQ(b.time_s.size(), 0u);
    EXPECT_EQ(b.rejected.*field, n);
    EXPECT_EQ(b.n_rejected, n);
  };
  all_rejected([](BeatOptions& o) { o.max_pressure_mmHg = 119; }, &BeatRejections::pressure);
  all_rejected([](BeatOptions& o) { o.min_pressure_mmHg = 81; }, &BeatRejections::pressure);
  all_rejected([](BeatOptions& o) { o.max_pulse_mmHg = 39; }, &BeatRejections::pulse);
  all_rejected([](BeatOptions& o) { o.min_pulse_mmHg = 41; }, &BeatRejections::pulse);
  all_rejected([](BeatOptions& o) { o.max_hr_bpm = 70; }, &BeatRejections::hr);
  all_rejected([](BeatOptions& o) { o.flat_range_mmHg = 50; }, &BeatRejections::flat);

  // Clipping: 3 flagged samples in a row inside one beat reject it; 2 do not.
  const auto mid = static_cast<std::size_t>(ref.onset_s[10] * fs) + 10;
  std::vector<std::uint8_t> lim(clean.size(), 0);
  lim[mid] = lim[mid + 1] = 1;
  EXPECT_EQ(detect_beats(clean, fs, {}, "", lim).rejected.clipped, 0u);
  lim[mid + 2] = 1;
  const BeatSeries c = detect_beats(clean, fs, {}, "", lim);
  EXPECT_EQ(c.rejected.clipped, 1u);
  EXPECT_EQ(c.time_s.size(), n - 1);
  EXPECT_THROW(detect_beats(clean, fs, {}, "", std::vector<std::uint8_t>(3, 0)), std::invalid_argument);

  // A flat line: 1.5 s held at the pressure of its first sample, starting in beat 20. The interval
  // that holds it is flat; the next one differs from it in duration by more than 2/3 s (jump).
  auto flat = clean;
  const auto f0 = static_cast<std::size_t>(ref.onset_s[20] * fs) + 30;
  for (std::size_t k = f0; k < f0 + static_cast<std::size_t>(1.5 * fs); ++k) flat[k] = flat[f0];
  const BeatSeries fb = detect_beats(flat, fs);
  EXPECT_EQ(fb.rejected.flat, 1u);
  EXPECT_EQ(fb.rejected.jump, 1u);
  EXPECT_EQ(fb.n_rejected, 2u);

  // A jump: one beat's pulse 1.75 x higher (SBP 150, +30 mmHg > 20): it and the one after
  // (back down by 30) are rejected by the beat-to-beat rule, nothing else.
  auto jump = clean;
  const auto j0 = static_cast<std::size_t>(ref.onset_s[30] * fs), j1 = static_cast<std::size_t>(ref.onset_s[31] * fs);
  for (std::size_t k = j0; k < j1; ++k) jump[k] = 80 + 1.75 * (jump[k] - 80);
  const BeatSeries jb = detect_beats(jump, fs);
  EXPECT_EQ(jb.rejected.jump, 2u);
  EXPECT_EQ(jb.n_rejected, 2u);

  // Gaps: two NaN stretches inside the waveform, one at its start (not between runs).
  auto gappy = clean;
  for (std::size_t k = 0; k < 50; ++k) gappy[k] = std::nan("");
  for (std::size_t k = 1000; k < 1250; ++k) gappy[k] = std::nan("");
  for (std::size_t k = 4000; k < 4125; ++k) gappy[k] = std::nan("");
  const BeatSeries gb = detect_beats(gappy, fs);
  EXPECT_EQ(gb.rejected.gap, 2u);
  EXPECT_DOUBLE_EQ(gb.rejected.gap_s, 3.0);

  BeatOptions bad;
  bad.clip_samples = 0;
  EXPECT_THROW(bad.validate(), cvsid::InputError);
  bad = {};
  bad.max_pulse_mmHg = 4;
  EXPECT_THROW(bad.validate(), cvsid::InputError);
}

TEST(DataBeats, MimicRecordPassesTheQualityRules) {
  const BeatSeries b = record_beats(read_wfdb(kMimic / "041s"));  // ABP by default
  EXPECT_EQ(b.time_s.size(), 24u);
  EXPECT_EQ(b.n_rejected, 0u);
  EXPECT_EQ(b.rejected.gap, 0u);
}

// ---------------------------------------------------------------- record -> cohort

TEST(DataWfdbImport, BeatInputsSmoothAndFillGaps) {
  BeatSeries b;
  b.source = "t";
  // Beats at 1..4 s with HR 60, 62, 64, 66, then none until 10 s (HR 80).
  b.time_s = {1, 2, 3, 4, 10};
  b.hr_bpm = {60, 62, 64, 66, 80};
  const InputSeries in = beat_inputs(b, 10.2, 1.0, 2.0);  // window +-1 s
  ASSERT_EQ(in.time_s.size(), 12u);                       // 0..11: rounded up to the grid
  EXPECT_EQ(in.time_s.back(), 11);
  EXPECT_EQ(in.hr_bpm[0], 60);              // beats within [-1, 1]: 60
  EXPECT_EQ(in.hr_bpm[1], (60 + 62) / 2.0);  // [0, 2]
  EXPECT_EQ(in.hr_bpm[2], (60 + 62 + 64) / 3.0);
  EXPECT_EQ(in.hr_bpm[5], 66);               // [4, 6]
  // 6..8 have no beat within 1 s: linear between t=5 (66) and t=9 (80).
  EXPECT_DOUBLE_EQ(in.hr_bpm[7], 66 + (80 - 66) * 2.0 / 4.0);
  EXPECT_EQ(in.hr_bpm[11], 80);              // held after the last
  for (double w : in.workload) EXPECT_EQ(w, 0);
  BeatSeries none;
  none.source = "n";
  EXPECT_EQ(error_of([&] { beat_inputs(none, 5, 1, 2); }), "n: no accepted beat, no heart rate for the inputs");
}

TEST(DataWfdbImport, MimicRecordToCohortAppendsRows) {
  const fs::path d = dir("cohort");
  WfdbImportOptions o;
  o.age = 70;
  o.sex = 'M';
  const WfdbImportResult r = import_wfdb_to_cohort(kMimic / "041s", d, o);
  EXPECT_EQ(r.patient_id, "041s");
  EXPECT_EQ(r.channel, "ABP");
  EXPECT_EQ(r.manifest_rows, 1u);
  EXPECT_EQ(r.beats.time_s.size(), 24u);
  o.patient_id = "041s_rest";
  const InputSeries rest = rest_protocol();
  EXPECT_EQ(import_wfdb_to_cohort(kMimic / "041s", d, o, &rest).manifest_rows, 2u);
  // A patient_id already present: refused, and nothing is written.
  const auto before = fs::last_write_time(d / "patients.csv");
  EXPECT_EQ(error_of([&] { import_wfdb_to_cohort(kMimic / "041s", d, o); }),
            (d / "patients.csv").string() + ":3: patient_id 041s_rest is already in the manifest (choose another with "
                                            "--patient-id)");
  EXPECT_EQ(fs::last_write_time(d / "patients.csv"), before);
  EXPECT_FALSE(fs::exists(d / "patients.csv.part"));

  const Cohort c = read_cohort(d / "patients.csv");
  ASSERT_EQ(c.patients.size(), 2u);
  EXPECT_EQ(c.patients[0].id, "041s");
  EXPECT_EQ(c.patients[0].age, 70);
  EXPECT_EQ(c.patients[0].inputs_path, d / "041s_inputs.csv");
  const auto loads = load_patients(c);
  for (const auto& l : loads) ASSERT_TRUE(l.ok()) << l.error;
  const PatientData& p = *loads[0].data;
  // Measurements = the accepted beats; inputs from 0 to the last beat (16 s record).
  EXPECT_EQ(p.measurements.time_s, r.beats.time_s);
  EXPECT_EQ(p.measurements.sbp_mmHg, r.beats.sbp_mmHg);
  EXPECT_EQ(p.inputs.time_s.front(), 0);
  EXPECT_EQ(p.inputs.time_s.back(), std::ceil(r.beats.time_s.back()));
  // HR: the beats' 95.50 bpm mean, smoothed over 10 s: every grid value within the beats' range.
  const auto [lo, hi] = std::minmax_element(r.beats.hr_bpm.begin(), r.beats.hr_bpm.end());
  for (double h : p.inputs.hr_bpm) {
    EXPECT_GE(h, *lo);
    EXPECT_LE(h, *hi);
  }
  for (double w : p.inputs.workload) EXPECT_EQ(w, 0);
  // The second row's workload comes from the rest protocol (w 0 for its 5 min).
  for (double w : loads[1].data->inputs.workload) EXPECT_EQ(w, 0);

  WfdbImportOptions bad = o;
  bad.sex = 'X';
  EXPECT_THROW(import_wfdb_to_cohort(kMimic / "041s", d, bad), cvsid::InputError);
  bad = o;
  bad.patient_id = "new";
  bad.channel = "PLETH";
  EXPECT_EQ(error_of([&] { import_wfdb_to_cohort(kMimic / "041s", d, bad); }),
            "record 041s: signal PLETH is in mV, beat detection needs mmHg");
}

// ---------------------------------------------------------------- through the executable

namespace {

struct ExeRun {
  int status;
  std::string err;
};
ExeRun cvsid_run(const fs::path& d, const std::string& args) {
  static int calls = 0;
  const fs::path err = d / ("stderr_" + std::to_string(++calls) + ".txt");
  const std::string cmd = std::string("'") + CVSID_EXE + "' " + args + " >/dev/null 2>'" + err.string() + "'";
  const int w = std::system(cmd.c_str());
  return {WIFEXITED(w) ? WEXITSTATUS(w) : -1, read_file_bytes(err)};
}

}  // namespace

TEST(DataWfdbImport, CommandLineImportsAppendsAndReportsReasons) {
  const fs::path d = dir("cli");
  const std::string rec = "'" + (kMimic / "041s").string() + "' ";
  const std::string cohort = "--cohort-dir '" + (d / "c").string() + "' ";
  ExeRun r = cvsid_run(d, "import wfdb " + rec + cohort + "--age 70 --sex M");
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("channel ABP: 24 beats of 25 onsets; rejected 0: clipped 0, flat 0, pressure 0, pulse 0, "
                               "hr 0, jump 0; gaps 0 (0.0 s)"));
  // Tighter rules from the command line: HR above 96 bpm rejected (the record's beats are ~95.5).
  r = cvsid_run(d, "import wfdb " + rec + cohort + "--age 70 --sex F --patient-id b --max-hr 96 --protocol rest");
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("(2 rows)"));
  const BeatSeries all = record_beats(read_wfdb(kMimic / "041s"));
  const auto over = static_cast<std::size_t>(
      std::count_if(all.hr_bpm.begin(), all.hr_bpm.end(), [](double h) { return h > 96; }));
  ASSERT_GT(over, 0u);
  EXPECT_THAT(r.err, HasSubstr("rejected " + std::to_string(over) + ": clipped 0, flat 0, pressure 0, pulse 0, hr " +
                               std::to_string(over)));
  EXPECT_EQ(read_cohort(d / "c" / "patients.csv").patients.size(), 2u);
  // Bad input: one line, exit 2.
  for (const std::string& args : {"import wfdb " + rec + cohort + "--age 70 --sex M",  // duplicate id
                                  "import wfdb " + rec + cohort + "--age 70 --sex X --patient-id x",
                                  "import wfdb " + rec + cohort + "--sex M --patient-id x",
                                  "import wfdb " + rec + "--out '" + (d / "o.csv").string() + "' --clip-samples 0",
                                  "import wfdb " + rec + "--channel PAPX --out '" + (d / "o.csv").string() + "'",
                                  "import wfdb " + rec}) {
    r = cvsid_run(d, args);
    EXPECT_EQ(r.status, 2) << args << "\n" << r.err;
    EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
  }
  EXPECT_EQ(read_cohort(d / "c" / "patients.csv").patients.size(), 2u);
}

// ---------------------------------------------------------------- beats: every judged interval

TEST(DataBeats, IntervalsListEveryJudgedBeatWithItsVerdict) {
  const double fs = 125;
  auto p = pulse_train(fs, 72, 120, 80, 60);
  const BeatSeries ref = detect_beats(p, fs);
  // A flat stretch in beat 20 and a 1.75x pulse in beat 30 (see QualityRulesRejectAndCountByReason).
  const auto f0 = static_cast<std::size_t>(ref.onset_s[20] * fs) + 30;
  for (std::size_t k = f0; k < f0 + static_cast<std::size_t>(1.5 * fs); ++k) p[k] = p[f0];
  const auto j0 = static_cast<std::size_t>(ref.onset_s[30] * fs), j1 = static_cast<std::size_t>(ref.onset_s[31] * fs);
  for (std::size_t k = j0; k < j1; ++k) p[k] = 80 + 1.75 * (p[k] - 80);
  const BeatSeries b = detect_beats(p, fs);
  ASSERT_EQ(b.intervals.size(), b.time_s.size() + b.n_rejected);
  std::map<std::string, std::size_t> count;
  std::size_t acc = 0;
  for (std::size_t i = 0; i < b.intervals.size(); ++i) {
    const BeatInterval& x = b.intervals[i];
    ++count[beat_verdict_name(x.verdict)];
    if (i > 0) {
      EXPECT_EQ(x.onset_s, b.intervals[i - 1].end_s);  // one run: consecutive intervals
    }
    // The marks lie in the closed window and on the samples that give SBP and DBP.
    EXPECT_GE(x.sbp_s, x.onset_s);
    EXPECT_LE(x.sbp_s, x.end_s);
    EXPECT_EQ(p[static_cast<std::size_t>(std::llround(x.sbp_s * fs))], x.sbp_mmHg);
    EXPECT_EQ(p[static_cast<std::size_t>(std::llround(x.dbp_s * fs))], x.dbp_mmHg);
    if (x.verdict == BeatVerdict::kAccepted) {
      EXPECT_EQ(x.onset_s, b.onset_s[acc]);
      EXPECT_EQ(x.end_s, b.time_s[acc]);
      EXPECT_EQ(x.sbp_mmHg, b.sbp_mmHg[acc]);
      EXPECT_EQ(x.dbp_mmHg, b.dbp_mmHg[acc]);
      ++acc;
    }
  }
  EXPECT_EQ(acc, b.time_s.size());
  EXPECT_EQ(count["flat"], b.rejected.flat);
  EXPECT_EQ(count["jump"], b.rejected.jump);
  EXPECT_EQ(count["flat"] + count["jump"], b.n_rejected);
  EXPECT_EQ(count["flat"], 1u);
  EXPECT_EQ(count["jump"], 3u);  // after the flat one (duration) and both sides of the high pulse
  EXPECT_STREQ(beat_verdict_name(BeatVerdict::kClipped), "clipped");
  EXPECT_STREQ(beat_verdict_name(BeatVerdict::kHr), "hr");
}

// ---------------------------------------------------------------- import wfdb --signals (/record)

namespace {

namespace res = cvsid::results;

// Quoted for the shell (append: GCC 12's false -Wrestrict on "'" + std::string).
std::string q(const fs::path& p) { return std::string("'").append(p.string()).append("'"); }

// The expected content of one signal dataset: digital values (nullopt = NaN) with the stretch
// calibration each lies in, from the test's own encoders.
struct Expected {
  std::vector<std::optional<std::int64_t>> adu;
  std::vector<double> gain;
  std::vector<std::int64_t> base;
};

// /record/signals/<k> against `e`: the dataset's physical values give back the digital codes
// exactly (round(x * gain + baseline), with the stretch's calibration from /record/calibration/<k>)
// and equal (adu - baseline) / gain to 1e-12; NaN exactly where no valid code is.
void expect_dataset(const res::File& f, std::size_t k, const Expected& e, const std::string& what) {
  const std::string d = "/record/signals/" + std::to_string(k), c = "/record/calibration/" + std::to_string(k);
  const auto x = f.read_doubles(d).data;
  ASSERT_EQ(x.size(), e.adu.size()) << what;
  const auto first = f.read_ints(c + "/first_sample").data, count = f.read_ints(c + "/count").data;
  const auto gain = f.read_doubles(c + "/gain").data;
  const auto base = f.read_ints(c + "/baseline").data;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (!e.adu[i]) {
      EXPECT_TRUE(std::isnan(x[i])) << what << " sample " << i;
      continue;
    }
    std::size_t s = 0;
    while (s < first.size() && !(static_cast<std::int64_t>(i) >= first[s] && static_cast<std::int64_t>(i) < first[s] + count[s])) ++s;
    ASSERT_LT(s, first.size()) << what << " sample " << i << " lies in no calibration stretch";
    EXPECT_EQ(gain[s], e.gain[i]) << what << " sample " << i;
    EXPECT_EQ(base[s], e.base[i]) << what << " sample " << i;
    EXPECT_EQ(std::llround(x[i] * gain[s] + static_cast<double>(base[s])), *e.adu[i]) << what << " sample " << i;
    EXPECT_NEAR(x[i], (static_cast<double>(*e.adu[i]) - static_cast<double>(e.base[i])) / e.gain[i], 1e-12)
        << what << " sample " << i;
  }
}

Expected expected_of(const std::vector<std::optional<std::int64_t>>& adu, double gain, std::int64_t base) {
  return {adu, std::vector<double>(adu.size(), gain), std::vector<std::int64_t>(adu.size(), base)};
}

void append(Expected& e, const std::vector<std::optional<std::int64_t>>& adu, double gain, std::int64_t base) {
  e.adu.insert(e.adu.end(), adu.begin(), adu.end());
  e.gain.insert(e.gain.end(), adu.size(), gain);
  e.base.insert(e.base.end(), adu.size(), base);
}

std::vector<std::optional<std::int64_t>> codes(const std::vector<int>& v, std::optional<int> invalid = std::nullopt) {
  std::vector<std::optional<std::int64_t>> out;
  for (int x : v) out.push_back(invalid && x == *invalid ? std::nullopt : std::optional<std::int64_t>(x));
  return out;
}

}  // namespace

TEST(DataWfdbSignals, EveryFormatRoundTripsIntoTheSignalsFile) {
  const std::vector<double> gain{20, 200, 100};
  const std::vector<std::int64_t> base{-1600, 3, 7};
  for (const auto& fc : kFormatCases) {
    const fs::path d = dir("sig" + std::to_string(fc.format));
    const Built b = build_record(d, fc, 41, 43);  // spf 2, skew 2, byte offsets, the invalid code once
    const fs::path out = d / "signals.h5";
    const ExeRun r = cvsid_run(d, "import wfdb " + q(d / fname(fc.format)) + " --signals " + q(out));
    ASSERT_EQ(r.status, 0) << fc.format << ": " << r.err;
    // A, B, C carry no arterial pressure name: the signals alone, said so.
    EXPECT_THAT(r.err, HasSubstr("no arterial pressure channel in mmHg: signals only"));
    EXPECT_THAT(r.err, HasSubstr("3 signals of record " + fname(fc.format) + " -> " + out.string()));
    const res::File f = res::File::open(out.string(), res::Mode::ReadOnly);
    EXPECT_EQ(f.read_attr_string("/record", "name"), fname(fc.format));
    EXPECT_EQ(f.read_attr_double("/record", "fs_hz"), 250);
    EXPECT_EQ(f.read_attr_int("/record", "n_frames"), 41);
    EXPECT_EQ(f.read_attr_int("/record", "n_signals"), 3);
    EXPECT_FALSE(f.exists("/record/beats"));
    EXPECT_FALSE(f.exists("/record/segments"));
    const bool flac = fc.format > 500;
    for (std::size_t k = 0; k < 3; ++k) {
      const std::string ds = "/record/signals/" + std::to_string(k);
      EXPECT_EQ(f.read_attr_string(ds, "name"), std::string(1, static_cast<char>('A' + k)));
      EXPECT_EQ(f.read_attr_string(ds, "units"), k == 0 ? "mmHg" : "mV");  // B has no units: mV
      const int spf = (k == 1 || flac) ? 2 : 1;
      EXPECT_EQ(f.read_attr_int(ds, "samples_per_frame"), spf);
      EXPECT_EQ(f.read_attr_double(ds, "fs_hz"), 250.0 * spf);
      EXPECT_EQ(f.read_attr_double(ds, "gain"), gain[k]);
      EXPECT_EQ(f.read_attr_int(ds, "baseline"), base[k]);
      EXPECT_EQ(f.read_attr_int(ds, "calibrated"), k == 1 ? 0 : 1);
      EXPECT_EQ(f.read_attr_int(ds, "format"), fc.format);
      EXPECT_EQ(f.read_ints("/record/calibration/" + std::to_string(k) + "/format").data,
                std::vector<std::int64_t>{fc.format});
      expect_dataset(f, k, expected_of(b.expect[k], gain[k], base[k]),
                     "format " + std::to_string(fc.format) + " signal " + std::to_string(k));
    }
  }
}

TEST(DataWfdbSignals, MultiSegmentFixedAndVariableLayoutsWithNullSegments) {
  const fs::path d = dir("sigmulti");
  // Fixed layout ABP, PAP: segment 1 in format 16 (ABP gain 10, PAP 2), a null segment of 2
  // frames, segment 2 in format 212 with other calibrations (ABP 100(5), PAP 4(-3)).
  const std::vector<int> abp1{1000, 1010, -32768}, pap1{20, 22, 24}, abp2{2000, -2048, 1990, 2047}, pap2{-3, 5, 6, 7};
  std::vector<int> o1, o2;
  for (int i = 0; i < 3; ++i) o1.insert(o1.end(), {abp1[i], pap1[i]});
  for (int i = 0; i < 4; ++i) o2.insert(o2.end(), {abp2[i], pap2[i]});
  write(d / "fx_1.dat", encode_format(16, o1));
  write(d / "fx_1.hea", "fx_1 2 125 3\nfx_1.dat 16 10/mmHg 16 0 0 0 0 ABP\nfx_1.dat 16 2/mmHg 16 0 0 0 0 PAP\n");
  write(d / "fx_2.dat", encode_format(212, o2));
  write(d / "fx_2.hea", "fx_2 2 125 4\nfx_2.dat 212 100(5)/mmHg 12 0 0 0 0 ABP\nfx_2.dat 212 4(-3)/mmHg 12 0 0 0 0 PAP\n");
  write(d / "fx.hea", "fx/3 2 125 9 10:20:30 01/02/2003\nfx_1 3\n~ 2\nfx_2 4\n");
  const std::vector<std::optional<std::int64_t>> null2(2);
  Expected abp = expected_of(codes(abp1, -32768), 10, 0), pap = expected_of(codes(pap1), 2, 0);
  append(abp, null2, 0, 0), append(pap, null2, 0, 0);
  append(abp, codes(abp2, -2048), 100, 5), append(pap, codes(pap2), 4, -3);
  const fs::path out = d / "fx.h5";
  ExeRun r = cvsid_run(d, "import wfdb " + q(d / "fx") + " --signals " + q(out));
  ASSERT_EQ(r.status, 0) << r.err;
  {
    const res::File f = res::File::open(out.string(), res::Mode::ReadOnly);
    EXPECT_EQ(f.read_attr_string("/record", "base_time"), "10:20:30");
    EXPECT_EQ(f.read_attr_string("/record", "base_date"), "01/02/2003");
    EXPECT_EQ(f.read_strings("/record/segments/name"), (std::vector<std::string>{"fx_1", "~", "fx_2"}));
    EXPECT_EQ(f.read_ints("/record/segments/first_frame").data, (std::vector<std::int64_t>{0, 3, 5}));
    EXPECT_EQ(f.read_ints("/record/segments/n_frames").data, (std::vector<std::int64_t>{3, 2, 4}));
    expect_dataset(f, 0, abp, "fixed ABP");
    expect_dataset(f, 1, pap, "fixed PAP");
    EXPECT_EQ(f.read_ints("/record/calibration/0/first_sample").data, (std::vector<std::int64_t>{0, 5}));
    EXPECT_EQ(f.read_ints("/record/calibration/0/format").data, (std::vector<std::int64_t>{16, 212}));
    // The signal's own attributes are the layout's (the first segment's for a fixed layout).
    EXPECT_EQ(f.read_attr_double("/record/signals/0", "gain"), 10);
  }

  // Variable layout ABP, PAP, ECG (spf 2): segment 1 (format 80) has ABP and ECG, then a null
  // segment, segment 2 (format 311) all three with new calibrations, segment 3 (FLAC 516) PAP.
  write(d / "vl_layout.hea", "vl_layout 3 125 0\n~ 0 1/mmHg 16 0 0 0 0 ABP\n~ 0 1/mmHg 16 0 0 0 0 PAP\n"
                             "~ 0x2 100/mV 16 0 0 0 0 ECG\n");
  const std::vector<int> a1{10, -128, 30}, e1{-5, 5, 0, 1, 2, 3};
  std::vector<int> v1;
  for (int i = 0; i < 3; ++i) v1.insert(v1.end(), {a1[i], e1[2 * i], e1[2 * i + 1]});
  write(d / "vl_1.dat", encode_format(80, v1));
  write(d / "vl_1.hea", "vl_1 2 125 3\nvl_1.dat 80 2(-4)/mmHg 8 0 0 0 0 ABP\nvl_1.dat 80x2 100/mV 8 0 0 0 0 ECG\n");
  const std::vector<int> a2{500, 511}, p2{-1, -512}, e2{7, 8, 9, -511};
  std::vector<int> v2;
  for (int i = 0; i < 2; ++i) v2.insert(v2.end(), {a2[i], p2[i], e2[2 * i], e2[2 * i + 1]});
  write(d / "vl_2.dat", encode_format(311, v2));
  write(d / "vl_2.hea", "vl_2 3 125 2\nvl_2.dat 311 5/mmHg 10 0 0 0 0 ABP\nvl_2.dat 311 3(1)/mmHg 10 0 0 0 0 PAP\n"
                        "vl_2.dat 311x2 200/mV 10 0 0 0 0 ECG\n");
  const std::vector<int> p3{100, -32768, 300};
  write(d / "vl_3.flac", encode_flac(16, {p3}));
  write(d / "vl_3.hea", "vl_3 1 125 3\nvl_3.flac 516 10/mmHg 16 0 0 0 0 PAP\n");
  write(d / "vl.hea", "vl/5 3 125 10\nvl_layout 0\nvl_1 3\n~ 2\nvl_2 2\nvl_3 3\n");
  Expected va = expected_of(codes(a1, -128), 2, -4), vp = expected_of(std::vector<std::optional<std::int64_t>>(5), 0, 0);
  Expected ve = expected_of(codes(e1, -128), 100, 0);
  append(va, null2, 0, 0), append(ve, std::vector<std::optional<std::int64_t>>(4), 0, 0);
  append(va, codes(a2, -512), 5, 0), append(vp, codes(p2, -512), 3, 1), append(ve, codes(e2, -512), 200, 0);
  append(va, std::vector<std::optional<std::int64_t>>(3), 0, 0), append(vp, codes(p3, -32768), 10, 0);
  append(ve, std::vector<std::optional<std::int64_t>>(6), 0, 0);
  const fs::path vout = d / "vl.h5";
  r = cvsid_run(d, "import wfdb " + q(d / "vl") + " --signals " + q(vout));
  ASSERT_EQ(r.status, 0) << r.err;
  const res::File f = res::File::open(vout.string(), res::Mode::ReadOnly);
  EXPECT_EQ(f.read_strings("/record/segments/name"), (std::vector<std::string>{"vl_layout", "vl_1", "~", "vl_2", "vl_3"}));
  EXPECT_EQ(f.read_ints("/record/segments/n_frames").data, (std::vector<std::int64_t>{0, 3, 2, 2, 3}));
  expect_dataset(f, 0, va, "variable ABP");
  expect_dataset(f, 1, vp, "variable PAP");
  expect_dataset(f, 2, ve, "variable ECG");
  EXPECT_EQ(f.read_attr_double("/record/signals/2", "fs_hz"), 250);
  EXPECT_EQ(f.read_ints("/record/calibration/1/format").data, (std::vector<std::int64_t>{311, 516}));
  EXPECT_EQ(f.read_ints("/record/calibration/2/first_sample").data, (std::vector<std::int64_t>{0, 10}));
}

TEST(DataWfdbSignals, MimicRecordWithBeatsBesideTheCsv) {
  const fs::path d = dir("sigmimic");
  const fs::path out = d / "041s.h5", csv = d / "beats.csv";
  const ExeRun r = cvsid_run(d, "import wfdb " + q(kMimic / "041s") + " --signals " + q(out) + " --out " + q(csv));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("channel ABP: 24 beats of 25 onsets"));
  const WfdbRecord rec = read_wfdb(kMimic / "041s");
  const BeatSeries beats = record_beats(rec);
  const res::File f = res::File::open(out.string(), res::Mode::ReadOnly);
  EXPECT_EQ(f.read_attr_string("/record", "base_time"), "8:26:04");
  EXPECT_EQ(f.read_attr_string("/record", "base_date"), "26/10/1994");
  EXPECT_EQ(f.read_attr_int("/record", "n_signals"), 7);
  // Every signal equals the reader's, bit for bit (NaN where the reader has NaN).
  for (std::size_t k = 0; k < rec.signals.size(); ++k) {
    const auto x = f.read_doubles("/record/signals/" + std::to_string(k)).data;
    ASSERT_EQ(x.size(), rec.signals[k].samples.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double want = rec.signals[k].samples[i];
      EXPECT_TRUE(x[i] == want || (std::isnan(x[i]) && std::isnan(want))) << k << " " << i;
    }
  }
  // ABP: the header's first samples (initial values -242 and -715 adu, gain 20, baseline -1600).
  const auto abp = f.read_doubles("/record/signals/3").data;
  EXPECT_EQ(abp[0], (-242 + 1600) / 20.0);
  EXPECT_EQ(abp[1000], (-715 + 1600) / 20.0);
  EXPECT_EQ(f.read_attr_double("/record/signals/0", "fs_hz"), 500);  // 212x4
  EXPECT_EQ(f.read_attr_string("/record/beats", "channel"), "ABP");
  EXPECT_EQ(f.read_attr_int("/record/beats", "signal"), 3);
  EXPECT_EQ(f.read_attr_int("/record/beats", "n_onsets"), 25);
  const auto verdict = f.read_ints("/record/beats/verdict").data;
  ASSERT_EQ(verdict.size(), 24u);
  for (auto v : verdict) EXPECT_EQ(v, 0);
  EXPECT_EQ(f.read_strings("/record/beats/verdict_names"),
            (std::vector<std::string>{"accepted", "clipped", "flat", "pressure", "pulse", "hr", "jump"}));
  EXPECT_EQ(f.read_doubles("/record/beats/end_s").data, beats.time_s);
  EXPECT_EQ(f.read_doubles("/record/beats/sbp_mmHg").data, beats.sbp_mmHg);
  EXPECT_EQ(f.read_doubles("/record/beats/dbp_mmHg").data, beats.dbp_mmHg);
  const auto sbp_s = f.read_doubles("/record/beats/sbp_s").data;
  for (std::size_t i = 0; i < sbp_s.size(); ++i) {
    EXPECT_EQ(abp[static_cast<std::size_t>(std::llround(sbp_s[i] * 125))], beats.sbp_mmHg[i]);
  }
  EXPECT_THAT(f.read_root_info().command_line, HasSubstr("--signals"));
  EXPECT_THAT(f.read_root_info().config, HasSubstr("channel = ABP\n"));
  const std::string text = read_file_bytes(csv);  // a comment, the header and the 24 beats
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 26);
}

TEST(DataWfdbSignals, OutputRulesOfEveryCommand) {
  const fs::path d = dir("sigrules");
  for (const auto& e : fs::directory_iterator(kMimic)) fs::copy_file(e.path(), d / e.path().filename());
  const std::string rec = "import wfdb " + q(d / "041s") + " --signals ";
  auto expect_refused = [&](const std::string& args, const std::string& part) {
    const ExeRun r = cvsid_run(d, args);
    EXPECT_EQ(r.status, 2) << args << "\n" << r.err;
    EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
    EXPECT_THAT(r.err, HasSubstr(part));
  };
  // An input of the run (a file of the record) is never an output, --force or not.
  const std::string hea = read_file_bytes(d / "041s.hea");
  expect_refused(rec + q(d / "041s.hea") + " --force", "041s.hea");
  EXPECT_EQ(read_file_bytes(d / "041s.hea"), hea);
  // A file that is not a cvsid results file, and a results file of another command, need --force.
  write(d / "notes.h5", "my notes");
  expect_refused(rec + q(d / "notes.h5"), "notes.h5");
  EXPECT_EQ(read_file_bytes(d / "notes.h5"), "my notes");
  ASSERT_EQ(cvsid_run(d, "simulate --model open-loop --beats 2 --out " + q(d / "sim.h5")).status, 0);
  expect_refused(rec + q(d / "sim.h5"), "without /record");
  EXPECT_EQ(cvsid_run(d, rec + q(d / "sim.h5") + " --force").status, 0);
  EXPECT_TRUE(res::File::open((d / "sim.h5").string(), res::Mode::ReadOnly).exists("/record/signals/3"));
  // A signals file is replaced by the next import; a failed import leaves it as it was.
  ASSERT_EQ(cvsid_run(d, rec + q(d / "s.h5")).status, 0);
  ASSERT_EQ(cvsid_run(d, rec + q(d / "s.h5")).status, 0);
  const std::string before = read_file_bytes(d / "s.h5");
  expect_refused(rec + q(d / "s.h5") + " --channel NOPE", "no signal named NOPE");
  EXPECT_EQ(read_file_bytes(d / "s.h5"), before);
  for (const auto& e : fs::directory_iterator(d)) {
    const std::string n = e.path().filename().string();
    EXPECT_TRUE(n.find(".tmp") == std::string::npos && n.find(".part") == std::string::npos) << "left behind: " << n;
  }
  expect_refused("import wfdb " + q(d / "041s"), "give --out, --cohort-dir, --signals or several");
}

TEST(DataWfdbSignals, BesideACohortFromOneReadOfTheRecord) {
  const fs::path d = dir("sigcohort");
  const std::string args = "import wfdb " + q(kMimic / "041s") + " --signals " + q(d / "s.h5") + " --cohort-dir " +
                           q(d / "c");
  // The cohort's arguments are checked before anything is read or written.
  ExeRun r = cvsid_run(d, args + " --sex M");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, HasSubstr("--age is required with --cohort-dir"));
  EXPECT_FALSE(fs::exists(d / "s.h5"));
  EXPECT_FALSE(fs::exists(d / "c" / "patients.csv"));
  r = cvsid_run(d, args + " --age 70 --sex M --max-hr 96");
  ASSERT_EQ(r.status, 0) << r.err;
  const Cohort c = read_cohort(d / "c" / "patients.csv");
  ASSERT_EQ(c.patients.size(), 1u);
  const PatientData p = *load_patients(c)[0].data;
  // The file's accepted beats are the cohort's measurements; the others carry the hr verdict.
  const res::File f = res::File::open((d / "s.h5").string(), res::Mode::ReadOnly);
  const auto end = f.read_doubles("/record/beats/end_s").data, sbp = f.read_doubles("/record/beats/sbp_mmHg").data;
  const auto verdict = f.read_ints("/record/beats/verdict").data;
  std::vector<double> accepted_end, accepted_sbp;
  std::size_t hr = 0;
  for (std::size_t i = 0; i < end.size(); ++i) {
    if (verdict[i] == 0) accepted_end.push_back(end[i]), accepted_sbp.push_back(sbp[i]);
    hr += verdict[i] == static_cast<std::int64_t>(BeatVerdict::kHr) ? 1 : 0;
  }
  EXPECT_EQ(accepted_end, p.measurements.time_s);
  EXPECT_EQ(accepted_sbp, p.measurements.sbp_mmHg);
  EXPECT_GT(hr, 0u);
  EXPECT_EQ(hr + accepted_end.size(), end.size());
  EXPECT_THAT(f.read_root_info().config, HasSubstr("max_hr_bpm = 96\n"));
}
