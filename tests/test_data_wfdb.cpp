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

#include "core/error.hpp"
#include "data/abp_beats.hpp"
#include "data/csv.hpp"
#include "data/wfdb.hpp"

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

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const cvsid::InputError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected cvsid::InputError, got: " << e.what();
    return {};
  }
  ADD_FAILURE() << "expected cvsid::InputError, nothing thrown";
  return {};
}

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

TEST(data_wfdb_mimic, HeaderFields) {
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

TEST(data_wfdb_mimic, SignalsDecodeAndConcatenate) {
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

TEST(data_wfdb_mimic, BeatsMatchMeasuredAndIndependentEstimates) {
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

TEST(data_wfdb_mimic, ChannelErrors) {
  const WfdbRecord r = read_wfdb(kMimic / "041s");
  EXPECT_EQ(error_of([&] { record_beats(r, "ART"); }),
            "record 041s: no signal named ART (signals: III, I, V, ABP, PAP, PLETH, RESP)");
  EXPECT_EQ(error_of([&] { record_beats(r, "PLETH"); }), "record 041s: signal PLETH is in mV, beat detection needs mmHg");
}

TEST(data_wfdb_mimic, MissingAndShortSignalFiles) {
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

TEST(data_wfdb_mimic, CorruptSampleFailsChecksum) {
  const fs::path d = dir("mimic_corrupt");
  for (const auto& e : fs::directory_iterator(kMimic)) fs::copy_file(e.path(), d / e.path().filename());
  std::string b = read_file_bytes(d / "041s01.dat");
  // Frame 10, ABP = sample 12 of the 16-sample frame: pair 6, first sample -> byte 3*6 of the frame.
  b[10 * 24 + 18] = static_cast<char>(b[10 * 24 + 18] ^ 0x01);
  write(d / "041s01.dat", b);
  EXPECT_THAT(error_of([&] { read_wfdb(d / "041s"); }),
              HasSubstr("041s01.hea:5: segment 041s01 of record 041s: signal 4 (ABP): checksum mismatch: "
                        "header says -18875, samples sum to "));
  WfdbReadOptions o;
  o.verify_checksums = false;
  EXPECT_EQ(read_wfdb(d / "041s", o).n_frames, 2000);
}

// ---------------------------------------------------------------- synthetic records

TEST(data_wfdb_synthetic, Format16WithSamplesPerFrame) {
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

TEST(data_wfdb_synthetic, Format212OddCountsAndTwoFiles) {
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

TEST(data_wfdb_synthetic, MultiSegmentWithNullSegment) {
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

TEST(data_wfdb_synthetic, VariableLayoutMatchesByName) {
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

TEST(data_wfdb_header, RecordLine) {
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

TEST(data_wfdb_header, SignalLines) {
  EXPECT_EQ(header_error("r 2 125 10\nr.dat 212\n"), "r.hea:1: header has 1 signal lines, record line says 2");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212\nr.dat 212\n"), "r.hea:3: unexpected line after the 1 signal lines");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 13\n"),
            "r.hea:2: signal 1: format 13 is not supported (supported: 212, 16, and 0 for null signals)");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212x0\n"), "r.hea:2: signal 1: bad samples per frame in '212x0' (expected 1-65536)");
  EXPECT_EQ(header_error("r 1 125 10\nr.dat 212:2\n"), "r.hea:2: signal 1: skew 2 is not supported");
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

TEST(data_wfdb_header, SegmentLinesAndNesting) {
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

TEST(data_wfdb_header, MemoryGuard) {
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

TEST(data_wfdb_memory, LoaderReadsTheSameAsFiles) {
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

TEST(data_beats, AnalyticPulseTrain) {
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

TEST(data_beats, GapsSplitRunsAndFlatSignalsGiveNoBeats) {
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
  EXPECT_THROW(detect_beats(flat, 0), std::invalid_argument);
  BeatOptions o;
  o.threshold_fraction = 0;
  EXPECT_THROW(detect_beats(flat, 125, o), std::invalid_argument);
}
