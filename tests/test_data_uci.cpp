// UCI heart importer (data/uci_heart.hpp) on the real Cleveland, Hungarian and Switzerland files
// and on crafted records for every skip reason and protocol rule.
//
// Reference numbers for data/sets/uci_heart/cleveland.data (the UCI file, PROVENANCE.md there):
// 282 records (282 "name" terminators: grep -o -w name | wc -l), all 75 values + "name"; an
// independent Python tokenisation found every record with proto = 1 (Bruce), no -9 in any
// attribute the importer uses, and every record within the importer's plausibility rules, so
// all 282 import and none is skipped. Patient 1's and patient 298's values are checked against
// the raw text of their records, quoted below.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include <sys/wait.h>

#include "tests/test_util.hpp"
#include "base/error.hpp"
#include "data/cohort.hpp"
#include "data/csv.hpp"
#include "data/uci_heart.hpp"

namespace fs = std::filesystem;
using namespace cvsid::data;
using ::testing::HasSubstr;

namespace {

const fs::path kCleveland = fs::path(CVSID_SOURCE_DIR) / "data/sets/uci_heart/cleveland.data";

// The first record of cleveland.data, verbatim (the file has CRLF line ends).
const char* kRecord1 =
    "1 0 63 1 -9 -9 -9\r\n"
    "-9 1 145 1 233 -9 50 20\r\n"
    "1 -9 1 2 2 3 81 0\r\n"
    "0 0 0 0 1 10.5 6 13\r\n"
    "150 60 190 90 145 85 0 0\r\n"
    "2.3 3 -9 172 0 -9 -9 -9\r\n"
    "-9 -9 -9 6 -9 -9 -9 2\r\n"
    "16 81 0 1 1 1 -9 1\r\n"
    "-9 1 -9 1 1 1 1 1\r\n"
    "1 1 -9 -9 name\r\n";
// The last record (id 298), verbatim; the file ends without a line end after it.
const std::string kRecord298 =
    "298 0 47 1 -9 -9 -9\r\n"
    "-9 3 130 1 253 -9 0 0\r\n"
    "0 -9 1 0 5 23 84 0\r\n"
    "0 0 0 0 1 9.5 -9 11\r\n"
    "179 65 170 82 130 80 0 0\r\n"
    "0 1 -9 55 0 -9 -9 -9\r\n"
    "-9 -9 -9 3 -9 -9 -9 5\r\n"
    "24 84 0 1 1 1 -9 1\r\n"
    "-9 1 -9 1 1 1 1 1\r\n"
    "1 1 -9 -9 name";

fs::path out(const std::string& name) {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_data" / "uci" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

using test_util::error_of;

// A record as the file writes it: 10 values a line, then "name" (8 lines a record).
std::string render(const std::vector<double>& v, bool terminate = true) {
  std::ostringstream s;
  for (std::size_t i = 0; i < v.size(); ++i) s << v[i] << ((i % 10 == 9) ? "\n" : " ");
  if (terminate) s << "name\n";
  return s.str();
}

}  // namespace

TEST(DataUci, RealFileCountsAndPatientOne) {
  const std::string raw = read_file_bytes(kCleveland);
  ASSERT_EQ(raw.rfind(kRecord1, 0), 0u) << "record 1 text differs from the file";
  ASSERT_GE(raw.size(), kRecord298.size());
  EXPECT_EQ(raw.substr(raw.size() - kRecord298.size()), kRecord298) << "record 298 text differs from the file";
  const auto recs = parse_uci_records(raw, "cleveland.data");
  ASSERT_EQ(recs.size(), 282u);

  const fs::path d = out("cleveland");
  const UciImportSummary s = import_uci_heart(kCleveland, d);
  EXPECT_EQ(s.records, 282u);
  EXPECT_EQ(s.imported, 282u);
  EXPECT_EQ(s.skipped, 0u);
  EXPECT_TRUE(s.skips.empty());
  EXPECT_EQ(s.manifest, d / "patients.csv");

  // The manifest is a valid cohort and every patient's files pass the readers' rules.
  const Cohort c = read_cohort(s.manifest);
  ASSERT_EQ(c.patients.size(), 282u);
  for (const auto& l : load_patients(c)) ASSERT_TRUE(l.ok()) << l.error;

  // Patient 1 (kRecord1): age 63 (attr 3), sex 1 (attr 4) -> M, trestbps 145 (10), proto 1 (28),
  // thaldur 10.5 min (29), thalach 150 (32), thalrest 60 (33), tpeakbps 190 (34),
  // tpeakbpd 90 (35), trestbpd 85 (37).
  const Patient& p = c.patients[0];
  EXPECT_EQ(p.id, "UCI0001");
  EXPECT_EQ(p.age, 63);
  EXPECT_EQ(p.sex, 'M');
  EXPECT_EQ(p.site, "ao");
  EXPECT_EQ(p.inputs_path, d / "UCI0001_inputs.csv");
  const PatientData pd = load_patient(p);
  // Manifest columns (kUciColumns): thaldur 10.5 (attribute 29), thalach 150 (32), thalrest 60
  // (33), num 0 (attribute 58: the third value of the record's eighth line).
  EXPECT_EQ(p.extra, (std::vector<std::string>{"cleveland", "Bruce", "treadmill", "0", "", "10.5", "150", "60", "0"}));
  EXPECT_EQ(numeric_column(c, "thaldur", "a covariate").front(), 10.5);  // usable as a covariate
  EXPECT_EQ(pd.measurements.time_s, (std::vector<double>{60, 750}));  // peak at 120 s + 10.5 min
  EXPECT_EQ(pd.measurements.sbp_mmHg, (std::vector<double>{145, 190}));
  EXPECT_EQ(pd.measurements.dbp_mmHg, (std::vector<double>{85, 90}));
  const InputSeries& in = pd.inputs;
  ASSERT_EQ(in.time_s.size(), 931u);  // 0..930 s: rest 120, ramp 630, recovery 180
  EXPECT_EQ(in.hr_bpm[0], 60);
  EXPECT_EQ(in.hr_bpm[120], 60);
  EXPECT_EQ(in.workload[120], 0);
  EXPECT_EQ(in.hr_bpm[435], 105);  // half-way up the ramp: (60 + 150) / 2
  EXPECT_EQ(in.workload[435], 0.5);
  EXPECT_EQ(in.hr_bpm[750], 150);
  EXPECT_EQ(in.workload[750], 1);
  EXPECT_NEAR(in.hr_bpm[810], 60 + 90 * std::exp(-1.0), 1e-12);  // recovery, tau 60 s
  EXPECT_NEAR(in.workload[770], std::exp(-1.0), 1e-12);          // tau 20 s

  // Patient 298 (kRecord298): 47, M, 130/80 at rest, 170/82 at peak after 9.5 min, HR 65 -> 179.
  const Patient& q = c.patients.back();
  EXPECT_EQ(q.id, "UCI0298");
  EXPECT_EQ(q.age, 47);
  EXPECT_EQ(q.sex, 'M');
  const PatientData qd = load_patient(q);
  EXPECT_EQ(qd.measurements.time_s, (std::vector<double>{60, 690}));
  EXPECT_EQ(qd.measurements.sbp_mmHg, (std::vector<double>{130, 170}));
  EXPECT_EQ(qd.measurements.dbp_mmHg, (std::vector<double>{80, 82}));
  EXPECT_EQ(qd.inputs.hr_bpm[0], 65);
  EXPECT_EQ(qd.inputs.hr_bpm[690], 179);

  // Sex split of the file (191 men, 91 women; independent count of attribute 4).
  const auto men = std::count_if(c.patients.begin(), c.patients.end(), [](const Patient& x) { return x.sex == 'M'; });
  EXPECT_EQ(men, 191);

  // The report lists every record, all imported.
  const CsvTable rep = read_csv(s.report);
  ASSERT_EQ(rep.row_count(), 282u);
  EXPECT_EQ(rep.header(), (std::vector<std::string>{"patient_id", "status", "reason"}));
  EXPECT_EQ(rep.cell(0, 0), "UCI0001");
  EXPECT_EQ(rep.cell(0, 1), "imported");
  EXPECT_EQ(rep.cell(0, 2), "");
}

TEST(DataUci, EverySkipReasonIsReported) {
  const auto base = parse_uci_records(kRecord1, "r1").at(0).values;
  auto with = [&](double id, std::initializer_list<std::pair<int, double>> changes) {
    auto v = base;
    v[0] = id;
    for (auto [attr, val] : changes) v[attr - 1] = val;
    return v;
  };
  std::string text;
  text += render(with(10, {}));                                 // lines 1-8: imported
  text += render(with(11, {{33, -9}, {35, -9}}));               // 9: missing
  text += render(with(12, {{28, 13}}));                         // 17: not a protocol code
  text += render(with(13, {{32, 50}}));                         // 25: peak HR below rest
  text += render(with(14, {{34, 80}}));                         // 33: peak SBP < DBP
  auto short_rec = with(15, {});
  short_rec.pop_back();
  text += render(short_rec);                                    // 41: 74 values
  std::string bad = render(with(16, {}));
  bad.replace(bad.find("-9"), 2, "x9");                         // attribute 5 on the record's first line
  text += bad;                                                  // 49: non-numeric
  text += render(with(10, {}));                                 // 57: duplicate id
  text += render(with(17, {{3, 150}}));                         // 65: age
  text += render(with(0.5, {}));                                // 73: id not an integer
  text += render(with(18, {}), false);                          // 81: truncated, no "name"
  const fs::path d = out("crafted");
  const fs::path f = d / "crafted.data";
  std::ofstream(f, std::ios::binary) << text;

  const fs::path o = d / "import";
  const UciImportSummary s = import_uci_heart(f, o);
  EXPECT_EQ(s.records, 11u);
  EXPECT_EQ(s.imported, 1u);
  EXPECT_EQ(s.skipped, 10u);
  const std::string F = f.string();
  const std::vector<std::pair<std::string, std::string>> expected{
      {"UCI0011", F + ":9: missing thalrest (attribute 33), tpeakbpd (attribute 35)"},
      {"UCI0012", F + ":17: protocol proto=13 is not a UCI protocol code (1-12)"},
      {"UCI0013", F + ":25: peak HR thalach=50 is not above resting HR thalrest=60"},
      {"UCI0014", F + ":33: peak SBP <= DBP (tpeakbps=80, tpeakbpd=90)"},
      {"UCI0015", F + ":41: record has 74 values before 'name', expected 75"},
      {"UCI0016", F + ":49: value 'x9' (attribute 5, line 49) is not a number"},
      {"UCI0010", F + ":57: duplicate id 10 (also at line 1)"},
      {"UCI0017", F + ":65: age=150 is outside 0-120 years"},
      {"", F + ":73: id=0.5 must be an integer 1-9999"},
      {"UCI0018", F + ":81: record ends without 'name' (file truncated?)"},
  };
  ASSERT_EQ(s.skips.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(s.skips[i].patient_id, expected[i].first) << i;
    EXPECT_EQ(s.skips[i].reason, expected[i].second) << i;
  }
  // The same reasons, in file order, in import_report.csv next to the imported patient.
  const CsvTable rep = read_csv(s.report);
  ASSERT_EQ(rep.row_count(), 11u);
  EXPECT_EQ(rep.cell(0, 0), "UCI0010");
  EXPECT_EQ(rep.cell(0, 1), "imported");
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(rep.cell(i + 1, 0), expected[i].first);
    EXPECT_EQ(rep.cell(i + 1, 1), "skipped");
    EXPECT_EQ(rep.cell(i + 1, 2), expected[i].second);
  }
  const Cohort c = read_cohort(s.manifest);
  ASSERT_EQ(c.patients.size(), 1u);
  EXPECT_EQ(c.patients[0].id, "UCI0010");
  EXPECT_TRUE(load_patient(c.patients[0]).inputs.time_s.size() == 931u);
}

TEST(DataUci, FileLevelErrors) {
  const fs::path d = out("errors");
  std::ofstream(d / "empty.data", std::ios::binary);
  EXPECT_EQ(error_of([&] { import_uci_heart(d / "empty.data", d / "o1"); }), (d / "empty.data").string() + ": file is empty");
  std::ofstream(d / "bin.data", std::ios::binary) << std::string("\x1f\x8b\x08\x00", 4);  // gzip
  EXPECT_EQ(error_of([&] { import_uci_heart(d / "bin.data", d / "o2"); }),
            (d / "bin.data").string() + ":1: file looks binary (byte at offset 0)");
  EXPECT_EQ(error_of([&] { import_uci_heart(d / "none.data", d / "o3"); }),
            (d / "none.data").string() + ": cannot open file (not found)");
  // Nothing importable: the report is still written, and the error points at it.
  auto v = parse_uci_records(kRecord1, "r1").at(0).values;
  v[27] = 0;  // proto: not a code
  std::ofstream(d / "none_ok.data", std::ios::binary) << render(v);
  EXPECT_EQ(error_of([&] { import_uci_heart(d / "none_ok.data", d / "o4"); }),
            (d / "none_ok.data").string() + ": no record could be imported (1 skipped; see " +
                (d / "o4" / "import_report.csv").string() + ")");
  EXPECT_TRUE(fs::exists(d / "o4" / "import_report.csv"));
  // The 14-attribute processed layout: 14 comma-separated values, ? = missing.
  std::ofstream(d / "processed.hungarian.data", std::ios::binary) << "28,1,2,130,132,0,2,185,0,0,?,?,?,0\n";
  EXPECT_EQ(error_of([&] { import_uci_heart(d / "processed.hungarian.data", d / "o5"); }),
            (d / "processed.hungarian.data").string() +
                ":1: comma-separated: this is the 14-attribute processed format, which has no exercise blood "
                "pressure or protocol; import the 76-attribute file (e.g. hungarian.data)");
  EXPECT_FALSE(fs::exists(d / "o4" / "patients.csv"));
}

TEST(DataUci, OptionsValidate) {
  UciImportOptions o;
  o.rest_reading_s = 200;
  try {
    o.validate();
    FAIL() << "no throw";
  } catch (const cvsid::InputError& e) {
    EXPECT_STREQ(e.what(), "UciImportOptions: rest_reading_s=200 must be within [0, rest_s=120]");
  }
}

// ---------------------------------------------------------------- the other three databases, every protocol

namespace {

// Workload of a staged treadmill protocol by the ACSM walking equation (the source the importer
// states), written out here from the published stage definitions: VO2 = 3.5 + 0.1 v + 1.8 v g,
// v in m/min (1 mph = 26.8224 m/min), g the grade as a fraction.
double acsm(double mph, double grade_pct) {
  const double v = mph * 26.8224;
  return 3.5 + 0.1 * v + 1.8 * v * grade_pct / 100.0;
}

double value_at(const InputSeries& in, double t, bool hr) {
  for (std::size_t k = 0; k < in.time_s.size(); ++k) {
    if (in.time_s[k] == t) return hr ? in.hr_bpm[k] : in.workload[k];
  }
  ADD_FAILURE() << "no input sample at t=" << t;
  return std::nan("");
}

}  // namespace

TEST(DataUci, OtherDatabasesGetTheirOwnIdsAndEveryProtocolImports) {
  // Every protocol code under each database's file name (the 76-attribute layout of
  // cleveland.data, written here; the real Hungarian and Swiss files are tested below).
  const auto base = parse_uci_records(kRecord1, "r1").at(0).values;  // thalrest 60, thalach 150
  auto rec = [&](double id, double proto, double thaldur) {
    auto v = base;
    v[0] = id;
    v[27] = proto;
    v[28] = thaldur;
    return render(v);
  };
  const fs::path d = out("databases");
  std::string text;
  for (int proto = 1; proto <= 12; ++proto) text += rec(proto, proto, 7.0);  // every code, 7 min
  for (const char* name : {"hungarian.data", "switzerland.data", "long-beach-va.data"}) {
    std::ofstream(d / name, std::ios::binary) << text;
  }
  std::ofstream(d / "cleveland.data", std::ios::binary) << rec(1, 1, 7.0);

  const UciImportSummary h = import_uci_heart(d / "hungarian.data", d / "hun");
  EXPECT_EQ(h.database, "hungarian");
  EXPECT_EQ(h.imported, 12u);
  EXPECT_EQ(h.skipped, 0u);
  const Cohort hc = read_cohort(h.manifest);
  ASSERT_EQ(hc.patients.size(), 12u);
  EXPECT_EQ(hc.patients[0].id, "HUN0001");
  EXPECT_EQ(read_cohort(import_uci_heart(d / "switzerland.data", d / "swi").manifest).patients[0].id, "SWI0001");
  const UciImportSummary va = import_uci_heart(d / "long-beach-va.data", d / "va");
  EXPECT_EQ(va.database, "long-beach-va");
  EXPECT_EQ(read_cohort(va.manifest).patients[11].id, "VAL0012");
  EXPECT_EQ(read_cohort(import_uci_heart(d / "cleveland.data", d / "cle").manifest).patients[0].id, "UCI0001");
  // The option overrides the file name.
  UciImportOptions o;
  o.database = "long-beach-va";
  EXPECT_EQ(read_cohort(import_uci_heart(d / "cleveland.data", d / "cle_va", o).manifest).patients[0].id, "VAL0001");
  o.database = "mars";
  EXPECT_THROW(import_uci_heart(d / "cleveland.data", d / "x", o), cvsid::InputError);
  EXPECT_EQ(h.by_protocol.at("McHenry"), 1u);
  EXPECT_EQ(h.by_protocol.size(), 12u);

  // Exercise from 120 s (rest) to t_peak = 120 + 7 min = 540 s; HR = 60 + 90 w.
  auto inputs = [&](int proto) { return load_patient(hc.patients[static_cast<std::size_t>(proto - 1)]).inputs; };
  // Ramps (Bruce, Kottus, fast Balke, arm ergometer): w = (t - 120) / 420.
  for (int proto : {1, 2, 4, 12}) {
    const InputSeries in = inputs(proto);
    EXPECT_DOUBLE_EQ(value_at(in, 330, false), 210.0 / 420.0) << proto;
    EXPECT_DOUBLE_EQ(value_at(in, 540, false), 1.0) << proto;
    EXPECT_DOUBLE_EQ(value_at(in, 330, true), 60 + 90 * 0.5) << proto;
  }
  // McHenry: 3 min stages 2.0 mph 3 %, 3.3 mph 6 %, 3.3 mph 9 % (reached at 540 s).
  {
    const InputSeries in = inputs(3);
    const double peak = acsm(3.3, 9);
    EXPECT_DOUBLE_EQ(value_at(in, 121, false), acsm(2.0, 3) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 300, false), acsm(2.0, 3) / peak);  // a boundary ends its stage
    EXPECT_DOUBLE_EQ(value_at(in, 301, false), acsm(3.3, 6) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 540, false), 1.0);
    EXPECT_DOUBLE_EQ(value_at(in, 301, true), 60 + 90 * acsm(3.3, 6) / peak);
  }
  // Balke: 1 min stages at 3.3 mph, 0 %, 2 %, then +1 %: minute 7 (480-540 s) is at 7 %.
  {
    const InputSeries in = inputs(5);
    const double peak = acsm(3.3, 7);
    EXPECT_DOUBLE_EQ(value_at(in, 150, false), acsm(3.3, 0) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 200, false), acsm(3.3, 2) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 250, false), acsm(3.3, 3) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 539, false), 1.0);
  }
  // Naughton: 2 min stages at 2.0 mph, 0, 3.5, 7, 10.5 % (the last reached at 480-540 s).
  {
    const InputSeries in = inputs(6);
    const double peak = acsm(2.0, 10.5);
    EXPECT_DOUBLE_EQ(value_at(in, 200, false), acsm(2.0, 0) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 300, false), acsm(2.0, 3.5) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 400, false), acsm(2.0, 7) / peak);
    EXPECT_DOUBLE_EQ(value_at(in, 500, false), 1.0);
  }
  // Bicycles: 3 min stages at 1, 2, 3 x the increment: w = 1/3, 2/3, 1 whatever the increment.
  for (int proto = 7; proto <= 11; ++proto) {
    const InputSeries in = inputs(proto);
    EXPECT_DOUBLE_EQ(value_at(in, 200, false), 1.0 / 3.0) << proto;
    EXPECT_DOUBLE_EQ(value_at(in, 400, false), 2.0 / 3.0) << proto;
    EXPECT_DOUBLE_EQ(value_at(in, 500, false), 1.0) << proto;
  }
  // Rest and recovery are as for Bruce.
  EXPECT_EQ(value_at(inputs(7), 120, false), 0.0);
  EXPECT_DOUBLE_EQ(value_at(inputs(7), 560, false), std::exp(-20.0 / 20.0));
}

TEST(DataUci, CommandLineDatabaseOption) {
  const fs::path d = out("cli");
  std::ofstream(d / "some.data", std::ios::binary) << kRecord1;
  auto run = [&](const std::string& args) {
    const std::string cmd = std::string("'") + CVSID_EXE + "' import uci-heart '" + (d / "some.data").string() +
                            "' " + args + " >/dev/null 2>'" + (d / "err.txt").string() + "'";
    const int w = std::system(cmd.c_str());
    return WIFEXITED(w) ? WEXITSTATUS(w) : -1;
  };
  EXPECT_EQ(run("--out '" + (d / "h").string() + "' --database hungarian"), 0) << read_file_bytes(d / "err.txt");
  EXPECT_THAT(read_file_bytes(d / "err.txt"), HasSubstr("hungarian: 1 records, 1 imported (Bruce 1), 0 skipped"));
  EXPECT_EQ(read_cohort(d / "h" / "patients.csv").patients[0].id, "HUN0001");
  EXPECT_EQ(run("--out '" + (d / "x").string() + "' --database mars"), 2);
  EXPECT_EQ(run("--out '" + (d / "c").string() + "'"), 0);  // no database in the file name: Cleveland
  EXPECT_EQ(read_cohort(d / "c" / "patients.csv").patients[0].id, "UCI0001");
  // --missing-proto: record 1 without proto is assumed Bruce (Cleveland) or, with skip, not imported.
  auto v = parse_uci_records(kRecord1, "r1").at(0).values;
  v[27] = -9;
  std::ofstream(d / "some.data", std::ios::binary | std::ios::trunc) << render(v);
  EXPECT_EQ(run("--out '" + (d / "a").string() + "'"), 0) << read_file_bytes(d / "err.txt");
  EXPECT_THAT(read_file_bytes(d / "err.txt"), HasSubstr("1 imported (Bruce 1), 0 skipped"));
  EXPECT_THAT(read_file_bytes(d / "err.txt"), HasSubstr("notes on 1 imported"));
  EXPECT_EQ(run("--out '" + (d / "s").string() + "' --missing-proto skip"), 2);  // nothing importable
  EXPECT_THAT(read_file_bytes(d / "s" / "import_report.csv"), HasSubstr("missing proto (attribute 28) (--missing-proto skip)"));
  EXPECT_EQ(run("--out '" + (d / "g").string() + "' --missing-proto guess"), 2);
}

// ---------------------------------------------------------------- the real Hungarian and Swiss files

namespace {

const fs::path kSets = fs::path(CVSID_SOURCE_DIR) / "data/sets/uci_heart";

// The extra manifest cells of patient `id` (kUciColumns order), empty if no such patient.
std::vector<std::string> columns_of(const Cohort& c, const std::string& id) {
  for (const auto& p : c.patients)
    if (p.id == id) return p.extra;
  return {};
}

// Imports data/sets/uci_heart/<file> into out(dir) and checks the summary's counts (all
// imported patients of the one exercise mode).
UciImportSummary import_counted(const std::string& file, const std::string& dir, const std::string& database,
                                std::size_t records, std::size_t imported, const std::string& mode) {
  const UciImportSummary s = import_uci_heart(kSets / file, out(dir));
  EXPECT_EQ(s.database, database);
  EXPECT_EQ(s.records, records);
  EXPECT_EQ(s.imported, imported);
  EXPECT_EQ(s.skipped, records - imported);
  EXPECT_EQ(s.by_mode, (std::map<std::string, std::size_t>{{mode, imported}}));
  return s;
}

std::size_t count_column(const Cohort& c, const std::string& column, const std::string& value) {
  const auto k = std::find(c.extra_columns.begin(), c.extra_columns.end(), column) - c.extra_columns.begin();
  return static_cast<std::size_t>(std::count_if(c.patients.begin(), c.patients.end(), [&](const Patient& p) {
    return p.extra.at(static_cast<std::size_t>(k)) == value;
  }));
}

}  // namespace

// Reference counts from an independent Python tokenisation of the two files (split on blanks,
// records end at "name", the line of a record = the line of its first token), applying the rules
// of data/uci_heart.hpp: hungarian.data 294 records, 3 with a missing attribute other than proto
// (ids 1294, 1029: thaldur; 1053: six), id 1132 twice (lines 1381 and 1391, ages 54 and 43: two
// patients under one id; the second is skipped as a duplicate), 9 with proto missing only, 18
// whose workload is not
// 25 W x ceil(thaldur / 3); switzerland.data 123 records, 50 without proto of which 48 lack
// nothing else, 3 with other attributes missing, id 4048 with thalach 60 < thalrest 63.
TEST(DataUci, RealHungarianFileImportsAsBicycleTests) {
  const fs::path f = kSets / "hungarian.data";
  const UciImportSummary s = import_counted("hungarian.data", "hungarian_real", "hungarian", 294, 290, "bicycle");
  EXPECT_EQ(s.notes.size(), 9u + 18u);
  const std::string F = f.string();
  ASSERT_EQ(s.skips.size(), 4u);
  EXPECT_EQ(s.skips[0].patient_id, "HUN1294");
  EXPECT_EQ(s.skips[0].reason, F + ":401: missing thaldur (attribute 29)");
  EXPECT_EQ(s.skips[1].patient_id, "HUN1132");
  EXPECT_EQ(s.skips[1].reason, F + ":1391: duplicate id 1132 (also at line 1381)");
  EXPECT_EQ(s.skips[2].reason, F + ":2661: missing thaldur (attribute 29)");
  EXPECT_EQ(s.skips[3].reason, F + ":2891: missing trestbps (attribute 10), thalach (attribute 32), thalrest (attribute 33), "
                                   "tpeakbps (attribute 34), tpeakbpd (attribute 35), trestbpd (attribute 37)");
  const Cohort c = read_cohort(s.manifest);
  ASSERT_EQ(c.patients.size(), 290u);
  EXPECT_EQ(c.extra_columns, (std::vector<std::string>(std::begin(kUciColumns), std::end(kUciColumns))));
  EXPECT_EQ(count_column(c, "protocol_assumed", "1"), 9u);
  EXPECT_EQ(count_column(c, "peak_load_W", ""), 9u);  // the assumed ones have no recorded load
  for (const auto& l : load_patients(c)) ASSERT_TRUE(l.ok()) << l.error;

  // The first record (line 1), raw: "1254 0 40 1 1 0 0 / -9 2 140 0 289 -9 -9 -9 / 0 -9 -9 0 12 16
  // 84 0 / 0 0 0 0 150 18 -9 7 / 172 86 200 110 140 86 0 0 / ..." and attribute 58 (num) 0:
  // age 40, male, trestbps 140, proto 150 W, thaldur 18, thalach 172, thalrest 86, peak 200/110,
  // trestbpd 86. 150 W = 25 W x ceil(18 / 3): six 3 min stages, w = k/6 in stage k.
  const Patient& p = c.patients[0];
  EXPECT_EQ(p.id, "HUN1254");
  EXPECT_EQ(p.age, 40);
  EXPECT_EQ(p.sex, 'M');
  // kUciColumns: database, protocol, exercise_mode, protocol_assumed, peak_load_W, thaldur,
  // thalach, thalrest, num.
  EXPECT_EQ(columns_of(c, "HUN1254"),
            (std::vector<std::string>{"hungarian", "bike 25 W", "bicycle", "0", "150", "18", "172", "86", "0"}));
  const PatientData pd = load_patient(p);
  EXPECT_EQ(pd.measurements.time_s, (std::vector<double>{60, 1200}));  // peak at 120 s + 18 min
  EXPECT_EQ(pd.measurements.sbp_mmHg, (std::vector<double>{140, 200}));
  EXPECT_EQ(pd.measurements.dbp_mmHg, (std::vector<double>{86, 110}));
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 121, false), 1.0 / 6.0);    // 25 W of 150
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 300, false), 1.0 / 6.0);    // a boundary ends its stage
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 301, false), 2.0 / 6.0);    // 50 W
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 1200, false), 1.0);         // 150 W at peak
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 301, true), 86 + 86 * 2.0 / 6.0);

  // The report: every record, notes on imported ones.
  const CsvTable rep = read_csv(s.report);
  ASSERT_EQ(rep.row_count(), 294u);
  std::size_t noted = 0;
  for (std::size_t r = 0; r < rep.row_count(); ++r) noted += rep.cell(r, 1) == "imported" && !rep.cell(r, 2).empty();
  EXPECT_EQ(noted, 27u);
  EXPECT_EQ(rep.cell(0, 2), "");
}

TEST(DataUci, RealSwissFileImportsAsArmErgometerTestsWithAssumedProtocols) {
  const fs::path f = kSets / "switzerland.data";
  const UciImportSummary s = import_counted("switzerland.data", "swiss_real", "switzerland", 123, 119, "arm ergometer");
  const std::string F = f.string();
  const std::vector<std::pair<std::string, std::string>> expected{
      {"SWI3014", F + ":131: missing proto (attribute 28), tpeakbps (attribute 34), tpeakbpd (attribute 35)"},
      {"SWI4006", F + ":551: missing trestbps (attribute 10), proto (attribute 28), thaldur (attribute 29), thalach "
                      "(attribute 32), thalrest (attribute 33), tpeakbps (attribute 34), tpeakbpd (attribute 35), "
                      "trestbpd (attribute 37)"},
      {"SWI4048", F + ":971: peak HR thalach=60 is not above resting HR thalrest=63"},
      {"SWI4063", F + ":1121: missing trestbps (attribute 10), tpeakbps (attribute 34), tpeakbpd (attribute 35), "
                      "trestbpd (attribute 37)"}};
  ASSERT_EQ(s.skips.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(s.skips[i].patient_id, expected[i].first) << i;
    EXPECT_EQ(s.skips[i].reason, expected[i].second) << i;
  }
  ASSERT_EQ(s.notes.size(), 48u);
  EXPECT_EQ(s.notes[0].patient_id, "SWI3002");
  EXPECT_EQ(s.notes[0].reason, F + ":11: proto missing (attribute 28): assumed arm ergometer (arm ergometer), the "
                                   "protocol of every record of this database that has one");
  const Cohort c = read_cohort(s.manifest);
  EXPECT_EQ(count_column(c, "protocol_assumed", "1"), 48u);
  // Record at line 11, raw: "3002 0 32 1 0 0 0 / -9 1 95 1 0 1 -9 -9 / -9 -9 -9 0 2 22 85 -9 /
  // 1 -9 1 -9 -9 9 10.6 -9 / 127 74 160 75 95 65 0 0 / ..." and num (attribute 58) 1: age 32, male,
  // trestbps 95, proto -9, thaldur 9, thalach 127, thalrest 74, peak 160/75, trestbpd 65.
  EXPECT_EQ(columns_of(c, "SWI3002"), (std::vector<std::string>{"switzerland", "arm ergometer", "arm ergometer", "1",
                                                                  "", "9", "127", "74", "1"}));
  const auto it = std::find_if(c.patients.begin(), c.patients.end(), [](const Patient& x) { return x.id == "SWI3002"; });
  ASSERT_NE(it, c.patients.end());
  EXPECT_EQ(it->age, 32);
  const PatientData pd = load_patient(*it);
  EXPECT_EQ(pd.measurements.time_s, (std::vector<double>{60, 660}));
  EXPECT_EQ(pd.measurements.sbp_mmHg, (std::vector<double>{95, 160}));
  EXPECT_EQ(pd.measurements.dbp_mmHg, (std::vector<double>{65, 75}));
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 390, false), 0.5);  // the arm ergometer's ramp over 540 s
  EXPECT_DOUBLE_EQ(value_at(pd.inputs, 390, true), 74 + 53 * 0.5);

  // --missing-proto skip: the 48 are skipped with their reason instead.
  UciImportOptions o;
  o.missing_proto = MissingProto::skip;
  const UciImportSummary k = import_uci_heart(f, out("swiss_skip"), o);
  EXPECT_EQ(k.imported, 71u);
  EXPECT_EQ(k.skipped, 52u);
  EXPECT_EQ(k.skips[0].reason, F + ":11: missing proto (attribute 28) (--missing-proto skip)");
}

TEST(DataUci, ProtocolRulesRefuseWhatTheyCannotMap) {
  // Record 1 (thaldur 10.5, Bruce) with id (attribute 1), proto (28) and num (58) replaced.
  auto rec = [](double id, double proto, double num = 0) {
    auto v = parse_uci_records(kRecord1, "r1").at(0).values;
    for (auto [attr, value] : {std::pair{1, id}, std::pair{28, proto}, std::pair{58, num}}) v[attr - 1] = value;
    return render(v);
  };
  const fs::path d = out("protocol_rules");
  // Hungarian: a workload above 400 W, a code, a workload that disagrees with thaldur (10.5 min
  // of 3 min stages reach 100 W), an impossible num.
  std::ofstream(d / "hungarian.data", std::ios::binary) << rec(1, 500) + rec(2, 3) + rec(3, 75) + rec(4, 100, 7);
  const UciImportSummary h = import_uci_heart(d / "hungarian.data", d / "h");
  const std::string H = (d / "hungarian.data").string();
  ASSERT_EQ(h.skips.size(), 1u);
  EXPECT_EQ(h.skips[0].reason, H + ":1: proto=500 W is outside the bicycle workloads 13-400 W");
  EXPECT_EQ(h.by_protocol.at("McHenry"), 1u);  // codes keep their meaning
  ASSERT_EQ(h.notes.size(), 2u);
  EXPECT_EQ(h.notes[0].reason, H + ":17: proto=75 W but thaldur=10.5 min of 3 min 25 W stages reaches 100 W; the time "
                                   "course follows thaldur");
  EXPECT_EQ(h.notes[1].reason, H + ":25: num=7 is not a class 0-4: left empty");
  EXPECT_EQ(columns_of(read_cohort(h.manifest), "HUN0004").at(8), "");  // num
  // Long Beach VA has no default protocol; elsewhere a workload is not a code.
  std::ofstream(d / "long-beach-va.data", std::ios::binary) << rec(1, -9) + rec(2, 1);
  const UciImportSummary v = import_uci_heart(d / "long-beach-va.data", d / "v");
  ASSERT_EQ(v.skips.size(), 1u);
  EXPECT_EQ(v.skips[0].reason, (d / "long-beach-va.data").string() +
                                   ":1: missing proto (attribute 28); the long-beach-va database has no default protocol");
  std::ofstream(d / "switzerland.data", std::ios::binary) << rec(1, 75) + rec(2, 12);
  const UciImportSummary w = import_uci_heart(d / "switzerland.data", d / "w");
  ASSERT_EQ(w.skips.size(), 1u);
  EXPECT_EQ(w.skips[0].reason, (d / "switzerland.data").string() + ":1: protocol proto=75 is not a UCI protocol code (1-12)");
}
