// Validation rules of the CSV, BP, inputs, P_ref and cohort readers (data/csv.hpp, bp_csv.hpp,
// cohort.hpp). Every bad file is written into the build tree and the test asserts the whole
// one-line message: file name, line number and the rule.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include "tests/test_util.hpp"
#include "base/error.hpp"
#include "data/bp_csv.hpp"
#include "data/cohort.hpp"
#include "data/csv.hpp"

namespace fs = std::filesystem;
using namespace cvsid::data;
using ::testing::HasSubstr;

namespace {

fs::path out_dir() {
  static const fs::path d = [] {
    fs::path p = fs::path(CVSID_BINARY_DIR) / "test_data" / "validation";
    fs::create_directories(p);
    return p;
  }();
  return d;
}

fs::path write(const std::string& name, const std::string& text) {
  const fs::path p = out_dir() / name;
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary | std::ios::trunc) << text;
  return p;
}

using test_util::error_of;

std::string bp_error(const std::string& name, const std::string& text, BpReadOptions o = {}) {
  const fs::path p = write(name, text);
  return error_of([&] { read_bp_readings(p, o); });
}

std::string path_of(const std::string& name) { return (out_dir() / name).string(); }

const char* kBpExpected = "(expected time_s,sbp_mmHg,dbp_mmHg)";

}  // namespace

// ---------------------------------------------------------------- columns

TEST(DataColumns, MissingColumn) {
  EXPECT_EQ(bp_error("missing_col.csv", "time_s,sbp_mmHg\n0,120\n"),
            path_of("missing_col.csv") + ":1: missing column dbp_mmHg " + kBpExpected);
}

TEST(DataColumns, ExtraColumn) {
  EXPECT_EQ(bp_error("extra_col.csv", "time_s,sbp_mmHg,dbp_mmHg,map_mmHg\n0,120,80,93\n"),
            path_of("extra_col.csv") + ":1: unexpected column 'map_mmHg' " + kBpExpected);
}

TEST(DataColumns, MisnamedColumnNamesBothAndHintsCase) {
  // The header is on line 2 after a comment: the line number must follow.
  EXPECT_EQ(bp_error("misnamed_col.csv", "# cuff\ntime,SBP_mmHg,dbp_mmHg\n0,120,80\n"),
            path_of("misnamed_col.csv") +
                ":2: missing column time_s, missing column sbp_mmHg, unexpected column 'time', "
                "unexpected column 'SBP_mmHg' (did you mean sbp_mmHg? names are case-sensitive) " +
                kBpExpected);
}

TEST(DataColumns, DuplicateAndEmptyHeaderNames) {
  EXPECT_EQ(bp_error("dup_header.csv", "time_s,sbp_mmHg,sbp_mmHg\n"),
            path_of("dup_header.csv") + ":1: duplicate column 'sbp_mmHg' in header (columns 2 and 3)");
  EXPECT_EQ(bp_error("empty_header.csv", "time_s,,dbp_mmHg\n"),
            path_of("empty_header.csv") + ":1: empty column name in header (column 2)");
}

TEST(DataColumns, ColumnOrderIsFree) {
  const fs::path p = write("reordered.csv", "dbp_mmHg,time_s,sbp_mmHg\n80,0,120\n");
  const BpReadings r = read_bp_readings(p);
  EXPECT_EQ(r.time_s, std::vector<double>{0});
  EXPECT_EQ(r.sbp_mmHg, std::vector<double>{120});
  EXPECT_EQ(r.dbp_mmHg, std::vector<double>{80});
}

// ---------------------------------------------------------------- cells

TEST(DataCells, NonNumeric) {
  EXPECT_EQ(bp_error("non_numeric.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n# note\n60,12O,80\n"),
            path_of("non_numeric.csv") + ":4: sbp_mmHg='12O' is not a number");
  EXPECT_EQ(bp_error("trailing_text.csv", "time_s,sbp_mmHg,dbp_mmHg\n0 s,120,80\n"),
            path_of("trailing_text.csv") + ":2: time_s='0 s' is not a number");
}

TEST(DataCells, NanAndInfTextAndOverflow) {
  EXPECT_EQ(bp_error("nan.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,NaN,80\n"),
            path_of("nan.csv") + ":2: sbp_mmHg=NaN is not a finite number");
  EXPECT_EQ(bp_error("inf.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,-inf\n"),
            path_of("inf.csv") + ":2: dbp_mmHg=-inf is not a finite number");
  EXPECT_EQ(bp_error("overflow.csv", "time_s,sbp_mmHg,dbp_mmHg\n1e999,120,80\n"),
            path_of("overflow.csv") + ":2: time_s=1e999 is outside the range of a finite double");
}

TEST(DataCells, EmptyCellNotAllowed) {
  EXPECT_EQ(bp_error("empty_cell.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,,80\n"),
            path_of("empty_cell.csv") + ":2: empty cell in column sbp_mmHg");
  BpReadOptions o;
  o.allow_missing = true;
  // Time is never optional.
  EXPECT_EQ(bp_error("empty_time.csv", "time_s,sbp_mmHg,dbp_mmHg\n,120,80\n", o),
            path_of("empty_time.csv") + ":2: empty cell in column time_s");
  EXPECT_EQ(bp_error("empty_both.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n5,,\n", o),
            path_of("empty_both.csv") + ":3: no reading in this row (sbp_mmHg and dbp_mmHg both empty)");
}

TEST(DataCells, AllowMissingStoresNaN) {
  BpReadOptions o;
  o.allow_missing = true;
  const fs::path p = write("missing_ok.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,\n5,,70\n10,118,76\n");
  const BpReadings r = read_bp_readings(p, o);
  ASSERT_EQ(r.time_s.size(), 3u);
  EXPECT_EQ(r.sbp_mmHg[0], 120);
  EXPECT_TRUE(std::isnan(r.dbp_mmHg[0]));
  EXPECT_TRUE(std::isnan(r.sbp_mmHg[1]));
  EXPECT_EQ(r.dbp_mmHg[1], 70);
  EXPECT_EQ(r.source, p.string());
}

// ---------------------------------------------------------------- BP rules

TEST(DataBp, UnsortedTimes) {
  EXPECT_EQ(bp_error("unsorted.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,121,80\n30,119,79\n"),
            path_of("unsorted.csv") + ":4: time_s=30 is before time_s=60 at line 3: times must be strictly increasing");
}

TEST(DataBp, DuplicateTimes) {
  EXPECT_EQ(bp_error("duplicate.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,121,80\n60,119,79\n"),
            path_of("duplicate.csv") + ":4: duplicate time_s=60 (also at line 3)");
}

TEST(DataBp, SbpBelowDbp) {
  EXPECT_EQ(bp_error("sbp_lt_dbp.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,70,80\n"),
            path_of("sbp_lt_dbp.csv") + ":3: SBP < DBP (sbp_mmHg=70, dbp_mmHg=80)");
}

TEST(DataBp, PressureOutsideRange) {
  EXPECT_EQ(bp_error("sbp_neg.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,121,80\n120,-4,80\n"),
            path_of("sbp_neg.csv") + ":4: sbp_mmHg=-4 is outside 0-300 mmHg");
  EXPECT_EQ(bp_error("p_high.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,320,300.5\n"),
            path_of("p_high.csv") + ":2: sbp_mmHg=320 is outside 0-300 mmHg");
  // The limits are inclusive.
  const fs::path p = write("limits.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,300,0\n");
  EXPECT_EQ(read_bp_readings(p).sbp_mmHg[0], 300);
}

TEST(DataBp, NoRows) {
  EXPECT_EQ(bp_error("header_only.csv", "time_s,sbp_mmHg,dbp_mmHg\n"),
            path_of("header_only.csv") + ": no data rows (need at least one reading)");
}

TEST(DataBp, OptionsValidate) {
  BpReadOptions o;
  o.min_mmHg = 10;
  o.max_mmHg = 5;
  try {
    o.validate();
    FAIL() << "no throw";
  } catch (const cvsid::InputError& e) {
    EXPECT_STREQ(e.what(), "BpReadOptions: min_mmHg=10, max_mmHg=5 must be finite with min_mmHg < max_mmHg");
  }
}

TEST(DataBp, WriteReadRoundTripIsExact) {
  BpReadings r;
  r.time_s = {0.1, 0.30000000000000004, 7.25, 1234.5678901234};
  r.sbp_mmHg = {120.123456789, std::nan(""), 118, 1.0 / 3.0 * 300};
  r.dbp_mmHg = {80, 70.5, std::nan(""), 1.0 / 7.0};
  const fs::path p = out_dir() / "roundtrip_bp.csv";
  write_bp_readings(p, r);
  BpReadOptions o;
  o.allow_missing = true;
  const BpReadings b = read_bp_readings(p, o);
  ASSERT_EQ(b.time_s, r.time_s);
  for (std::size_t i = 0; i < r.time_s.size(); ++i) {
    EXPECT_TRUE(b.sbp_mmHg[i] == r.sbp_mmHg[i] || (std::isnan(b.sbp_mmHg[i]) && std::isnan(r.sbp_mmHg[i])));
    EXPECT_TRUE(b.dbp_mmHg[i] == r.dbp_mmHg[i] || (std::isnan(b.dbp_mmHg[i]) && std::isnan(r.dbp_mmHg[i])));
  }
}

// ---------------------------------------------------------------- whole-file problems

TEST(DataFile, EmptyFile) {
  EXPECT_EQ(bp_error("empty.csv", ""), path_of("empty.csv") + ": file is empty");
  EXPECT_EQ(bp_error("blank.csv", "\n  \r\n\n"), path_of("blank.csv") + ": file is empty (only blank lines)");
  EXPECT_EQ(bp_error("comments_only.csv", "# a\n# b\n"),
            path_of("comments_only.csv") + ": no header row (file has only comment lines)");
}

TEST(DataFile, BinaryFile) {
  EXPECT_EQ(bp_error("nul.csv", std::string("time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n") + '\0' + "\x01\x02"),
            path_of("nul.csv") + ":3: file looks binary (byte 0x00 at offset 34; expected UTF-8 CSV text)");
  EXPECT_EQ(bp_error("latin1.csv", "time_s,sbp_mmHg,dbp_mmHg\n# caf\xe9\n0,120,80\n"),
            path_of("latin1.csv") + ":2: file looks binary (byte 0xE9 at offset 30; expected UTF-8 CSV text)");
  // An HDF5 file given where a CSV is expected: the signature starts with 0x89.
  EXPECT_EQ(bp_error("h5.csv", std::string("\x89HDF\r\n\x1a\n", 8)),
            path_of("h5.csv") + ":1: file looks binary (byte 0x89 at offset 0; expected UTF-8 CSV text)");
}

TEST(DataFile, ValidUtf8IsText) {
  EXPECT_FALSE(find_binary_byte("# Müller, 120 mmHg — ok ✓ 😀\n").has_value());
  EXPECT_EQ(find_binary_byte("\xed\xa0\x80"), 0u);        // UTF-16 surrogate
  EXPECT_EQ(find_binary_byte("ab\xc0\xaf"), 2u);          // overlong '/'
  EXPECT_EQ(find_binary_byte("abc\xe2\x82"), 3u);         // cut-off sequence
}

TEST(DataFile, TruncatedLastLine) {
  EXPECT_EQ(bp_error("truncated.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,12"),
            path_of("truncated.csv") + ":3: truncated last line: 2 of 3 fields (file cut off?)");
  // Fewer fields in the middle is a different message; more fields too.
  EXPECT_EQ(bp_error("short_row.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120\n60,121,80\n"),
            path_of("short_row.csv") + ":2: 2 fields, header (line 1) has 3");
  EXPECT_EQ(bp_error("long_row.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,120,80,\n"),
            path_of("long_row.csv") + ":2: 4 fields, header (line 1) has 3");
}

TEST(DataFile, MissingFile) {
  const fs::path p = out_dir() / "does_not_exist.csv";
  EXPECT_EQ(error_of([&] { read_bp_readings(p); }), p.string() + ": cannot open file (not found)");
  EXPECT_EQ(error_of([&] { read_bp_readings(out_dir()); }), out_dir().string() + ": is a directory, not a file");
}

TEST(DataFile, DialectCrlfBomCommentsQuotesBlanks) {
  const fs::path p = write("dialect.csv",
                           "\xEF\xBB\xBF# exported\r\n\"time_s\", \"sbp_mmHg\" ,dbp_mmHg\r\n"
                           "\r\n0, 120 ,\"80\"\r\n  # mid comment\r\n+60,1.2e2,79.5\r\n");
  const BpReadings r = read_bp_readings(p);
  EXPECT_EQ(r.time_s, (std::vector<double>{0, 60}));
  EXPECT_EQ(r.sbp_mmHg, (std::vector<double>{120, 120}));
  EXPECT_EQ(r.dbp_mmHg, (std::vector<double>{80, 79.5}));
}

TEST(DataFile, BadQuotingAndBareCarriageReturn) {
  EXPECT_EQ(bp_error("unterminated.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,\"120,80\n"),
            path_of("unterminated.csv") + ":2: unterminated quoted field (field 2; quoted fields may not span lines)");
  EXPECT_EQ(bp_error("bare_cr.csv", "time_s,sbp_mmHg,dbp_mmHg\r0,120,80\r"),
            path_of("bare_cr.csv") + ":1: carriage return inside a line (old Mac line endings?)");
  EXPECT_EQ(bp_error("inner_quote.csv", "time_s,sbp_mmHg,dbp_mmHg\n0,12\"0,80\n"),
            path_of("inner_quote.csv") + ":2: quote character inside unquoted field 2");
}

TEST(DataFile, CsvQuoteRoundTrips) {
  for (const std::string s : {"plain", "a,b", "say \"hi\"", " lead", "x\"", "dir/with space.csv"}) {
    const CsvTable t = parse_csv("h\n" + csv_quote(s) + "\n", "q.csv");
    ASSERT_EQ(t.row_count(), 1u) << s;
    EXPECT_EQ(t.cell(0, 0), s);
  }
}

TEST(DataFile, ThesisSeriesRead) {
  // data/sets/thesis (provenance in its PROVENANCE.md): one reading a minute for 30 min; TMT every
  // 3 min. Ranges from thesis.txt (printed in each file's comment line).
  for (const char* name : {"rest", "walk", "run"}) {
    const BpReadings r = read_bp_readings(fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis" / (std::string(name) + ".csv"));
    EXPECT_EQ(r.time_s.front(), 0) << name;
    EXPECT_EQ(r.time_s.size(), 31u) << name;
    EXPECT_EQ(r.time_s.back(), 1800) << name;
  }
  const BpReadings rest = read_bp_readings(fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis/rest.csv");
  EXPECT_EQ(*std::min_element(rest.sbp_mmHg.begin(), rest.sbp_mmHg.end()), 106);  // thesis: 106-119
  EXPECT_EQ(*std::max_element(rest.sbp_mmHg.begin(), rest.sbp_mmHg.end()), 119);
  const BpReadings tmt = read_bp_readings(fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis/tmt.csv");
  EXPECT_EQ(tmt.sbp_mmHg.front(), 128);  // thesis: 128/85 at start to 160/100 at end
  EXPECT_EQ(tmt.dbp_mmHg.front(), 85);
  EXPECT_EQ(tmt.sbp_mmHg.back(), 160);
  EXPECT_EQ(tmt.dbp_mmHg.back(), 100);
}

// ---------------------------------------------------------------- inputs and P_ref

TEST(DataInputs, HeartRateOutsideRange) {
  const fs::path p = write("hr_high.csv", "time_s,hr_bpm,workload\n0,80,0\n1,251,0.5\n");
  EXPECT_EQ(error_of([&] { read_inputs(p); }), p.string() + ":3: hr_bpm=251 is outside 20-250 bpm");
  const fs::path q = write("hr_low.csv", "time_s,hr_bpm,workload\n0,19.5,0\n");
  EXPECT_EQ(error_of([&] { read_inputs(q); }), q.string() + ":2: hr_bpm=19.5 is outside 20-250 bpm");
}

TEST(DataInputs, WorkloadOutsideUnitInterval) {
  const fs::path p = write("w_high.csv", "time_s,hr_bpm,workload\n0,80,0\n1,90,1.2\n");
  EXPECT_EQ(error_of([&] { read_inputs(p); }), p.string() + ":3: workload=1.2 is outside [0,1]");
  const fs::path q = write("w_neg.csv", "time_s,hr_bpm,workload\n0,80,-0.1\n");
  EXPECT_EQ(error_of([&] { read_inputs(q); }), q.string() + ":2: workload=-0.1 is outside [0,1]");
}

TEST(DataInputs, ColumnsAndTimes) {
  const fs::path p = write("inputs_cols.csv", "time_s,hr,workload\n0,80,0\n");
  EXPECT_EQ(error_of([&] { read_inputs(p); }),
            p.string() + ":1: missing column hr_bpm, unexpected column 'hr' (expected time_s,hr_bpm,workload)");
  const fs::path q = write("inputs_unsorted.csv", "time_s,hr_bpm,workload\n0,80,0\n2,80,0\n1,80,0\n");
  EXPECT_EQ(error_of([&] { read_inputs(q); }),
            q.string() + ":4: time_s=1 is before time_s=2 at line 3: times must be strictly increasing");
  const fs::path e = write("inputs_empty_cell.csv", "time_s,hr_bpm,workload\n0,80,\n");
  EXPECT_EQ(error_of([&] { read_inputs(e); }), e.string() + ":2: empty cell in column workload");
}

TEST(DataInputs, SyntheticInputsRead) {
  // data/sets/synthetic P00100: 1 s grid over the 17 min protocol, 1021 rows.
  const InputSeries s = read_inputs(fs::path(CVSID_SOURCE_DIR) / "data/sets/synthetic/P00100_inputs.csv");
  ASSERT_EQ(s.time_s.size(), 1021u);
  EXPECT_EQ(s.time_s.back(), 1020);
  EXPECT_EQ(s.hr_bpm.front(), 81.037);  // first data row "0.0,81.037,0.0000"
  EXPECT_EQ(s.workload.front(), 0);
}

TEST(DataPref, ReadAndRules) {
  const fs::path p = write("pref.csv", "time_s,p_ref_mmHg\n0,93.3\n180,95\n");
  const PrefSeries s = read_pref(p);
  EXPECT_EQ(s.time_s, (std::vector<double>{0, 180}));
  EXPECT_EQ(s.p_ref_mmHg, (std::vector<double>{93.3, 95}));
  const fs::path q = write("pref_bad.csv", "time_s,p_ref_mmHg\n0,93.3\n180,301\n");
  EXPECT_EQ(error_of([&] { read_pref(q); }), q.string() + ":3: p_ref_mmHg=301 is outside 0-300 mmHg");
  const fs::path r = write("pref_cols.csv", "time_s,pref\n0,93\n");
  EXPECT_EQ(error_of([&] { read_pref(r); }),
            r.string() + ":1: missing column p_ref_mmHg, unexpected column 'pref' (expected time_s,p_ref_mmHg)");
}

TEST(DataPref, FromReadings) {
  BpReadings b;
  b.source = "m.csv";
  b.time_s = {0, 5, 10};
  b.sbp_mmHg = {120, std::nan(""), 150};
  b.dbp_mmHg = {81, 70, 90};
  const PrefSeries map = pref_from_readings(b, "map_mmHg");
  EXPECT_EQ(map.time_s, (std::vector<double>{0, 10}));
  EXPECT_DOUBLE_EQ(map.p_ref_mmHg[0], 81 + (120 - 81) / 3.0);  // docs/model.md model B's MAP
  EXPECT_EQ(pref_from_readings(b, "dbp_mmHg").p_ref_mmHg, (std::vector<double>{81, 70, 90}));
  EXPECT_EQ(error_of([&] { pref_from_readings(b, "hr"); }),
            "m.csv: p_ref_column='hr' must be sbp_mmHg, dbp_mmHg or map_mmHg");
}

// ---------------------------------------------------------------- cohort manifest

namespace {

const char* kManifestHeader = "patient_id,age,sex,inputs,measurements,site\n";
const char* kManifestExpected =
    "(expected patient_id,age,sex,inputs,measurements,site,[sigma_mmHg],[p_ref_column])";

std::string manifest_error(const std::string& name, const std::string& text) {
  const fs::path p = write(name, text);
  return error_of([&] { read_cohort(p); });
}

}  // namespace

TEST(DataCohort, UnknownColumn) {
  // A further column is kept as an extra column (a covariate or a label), its cells as text.
  const Cohort extra = read_cohort(write("m_extra.csv", "patient_id,age,sex,inputs,measurements,site,weight,ward\n"
                                                       "P1,40,M,a.csv,b.csv,ao,80,north\nP2,50,F,a.csv,b.csv,ao,,south\n"));
  EXPECT_EQ(extra.extra_columns, (std::vector<std::string>{"weight", "ward"}));
  EXPECT_EQ(extra.patients[0].extra, (std::vector<std::string>{"80", "north"}));
  EXPECT_EQ(extra.patients[1].extra, (std::vector<std::string>{"", "south"}));
  const std::vector<double> w = numeric_column(extra, "weight", "test");
  ASSERT_EQ(w.size(), 2u);
  EXPECT_EQ(w[0], 80);
  EXPECT_TRUE(std::isnan(w[1]));
  EXPECT_EQ(error_of([&] { numeric_column(extra, "ward", "a covariate must be numeric"); }),
            path_of("m_extra.csv") + ":2: column ward='north' is not a number (a covariate must be numeric)");
  EXPECT_EQ(error_of([&] { numeric_column(extra, "height", ""); }),
            path_of("m_extra.csv") + ": column 'height' is not in the manifest (extra columns: weight, ward)");
  // Written back with the extra columns, read back the same.
  const fs::path back = write("m_extra_back/patients.csv", "");
  write_cohort(back, extra.patients, extra.extra_columns);
  const Cohort again = read_cohort(back);
  EXPECT_EQ(again.extra_columns, extra.extra_columns);
  EXPECT_EQ(again.patients[1].extra, extra.patients[1].extra);
  // A case-only variant of a known column is a typo, still refused.
  EXPECT_EQ(manifest_error("m_unknown.csv", "patient_id,age,sex,inputs,measurements,site,Sigma_mmHg\n"
                                            "P1,40,M,a.csv,b.csv,ao,80\n"),
            path_of("m_unknown.csv") + ":1: unexpected column 'Sigma_mmHg' (did you mean sigma_mmHg? names are "
                                       "case-sensitive) " + kManifestExpected);
  EXPECT_EQ(manifest_error("m_missing.csv", "patient_id,age,inputs,measurements,site\nP1,40,a.csv,b.csv,ao\n"),
            path_of("m_missing.csv") + ":1: missing column sex " + kManifestExpected);
}

TEST(DataCohort, BadSex) {
  EXPECT_EQ(manifest_error("m_sex.csv", std::string(kManifestHeader) + "P1,40,M,a.csv,b.csv,ao\nP2,41,male,a.csv,b.csv,ao\n"),
            path_of("m_sex.csv") + ":3: sex='male' must be M or F");
}

TEST(DataCohort, DuplicateId) {
  EXPECT_EQ(manifest_error("m_dup.csv", std::string(kManifestHeader) +
                                            "P1,40,M,a.csv,b.csv,ao\nP2,41,F,c.csv,d.csv,ao\nP1,42,F,e.csv,f.csv,sa\n"),
            path_of("m_dup.csv") + ":4: duplicate patient_id P1 (also at line 2)");
}

TEST(DataCohort, AgeSiteIdPathsSigmaPref) {
  EXPECT_EQ(manifest_error("m_age.csv", std::string(kManifestHeader) + "P1,130,M,a.csv,b.csv,ao\n"),
            path_of("m_age.csv") + ":2: age=130 is outside 0-120 years");
  EXPECT_EQ(manifest_error("m_site.csv", std::string(kManifestHeader) + "P1,40,M,a.csv,b.csv,lv\n"),
            path_of("m_site.csv") + ":2: site='lv' must be ao or sa");
  EXPECT_EQ(manifest_error("m_id.csv", std::string(kManifestHeader) + "a/b,40,M,a.csv,b.csv,ao\n"),
            path_of("m_id.csv") +
                ":2: patient_id='a/b' may contain only letters, digits, '_', '-', '.' (not first), at most 64");
  EXPECT_EQ(manifest_error("m_path.csv", std::string(kManifestHeader) + "P1,40,M,,b.csv,ao\n"),
            path_of("m_path.csv") + ":2: empty inputs path");
  EXPECT_EQ(manifest_error("m_sigma.csv", "patient_id,age,sex,inputs,measurements,site,sigma_mmHg\nP1,40,M,a.csv,b.csv,ao,0\n"),
            path_of("m_sigma.csv") + ":2: sigma_mmHg=0 must be within (0, 450] mmHg (the width of the plausible pressure band)");
  EXPECT_EQ(manifest_error("m_pref.csv", "patient_id,age,sex,inputs,measurements,site,p_ref_column\nP1,40,M,a.csv,b.csv,ao,mean\n"),
            path_of("m_pref.csv") + ":2: p_ref_column='mean' must be sbp_mmHg, dbp_mmHg or map_mmHg");
  EXPECT_EQ(manifest_error("m_empty.csv", kManifestHeader),
            path_of("m_empty.csv") + ": no patients (manifest has a header but no rows)");
}

TEST(DataCohort, OptionalColumnsAndRelativePaths) {
  const fs::path p = write("cohort_opt/sub/patients.csv",
                           "patient_id,age,sex,inputs,measurements,site,sigma_mmHg,p_ref_column\n"
                           "P1,40.5,F,in/P1.csv,../P1_m.csv,sa,3,map_mmHg\n"
                           "P2,60,M,/abs/P2.csv,P2_m.csv,ao,,\n");
  const Cohort c = read_cohort(p);
  ASSERT_EQ(c.patients.size(), 2u);
  const Patient& a = c.patients[0];
  EXPECT_EQ(a.id, "P1");
  EXPECT_EQ(a.age, 40.5);
  EXPECT_EQ(a.sex, 'F');
  EXPECT_EQ(a.site, "sa");
  EXPECT_EQ(a.sigma_mmHg, 3);
  EXPECT_EQ(a.p_ref_column, "map_mmHg");
  EXPECT_EQ(a.line, 2u);
  EXPECT_EQ(a.inputs_path, out_dir() / "cohort_opt/sub/in/P1.csv");
  EXPECT_EQ(a.measurements_path, out_dir() / "cohort_opt/P1_m.csv");
  const Patient& b = c.patients[1];
  EXPECT_TRUE(std::isnan(b.sigma_mmHg));
  EXPECT_EQ(b.p_ref_column, "");
  EXPECT_EQ(b.inputs_path, fs::path("/abs/P2.csv"));
  EXPECT_EQ(b.line, 3u);
}

TEST(DataCohort, PerPatientProblemsStayPerPatient) {
  // Three patients: P1 good, P2's inputs file is missing, P3's measurements break SBP >= DBP.
  // The manifest reads fine; each patient loads (or fails) on its own.
  write("cohort_batch/P1_in.csv", "time_s,hr_bpm,workload\n0,80,0\n100,90,0.5\n");
  write("cohort_batch/P1_m.csv", "time_s,sbp_mmHg,dbp_mmHg\n10,120,80\n20,,78\n");
  write("cohort_batch/P3_in.csv", "time_s,hr_bpm,workload\n0,80,0\n100,90,0.5\n");
  write("cohort_batch/P3_m.csv", "time_s,sbp_mmHg,dbp_mmHg\n10,120,80\n20,75,78\n");
  const fs::path m = write("cohort_batch/patients.csv", std::string(kManifestHeader) +
                                                            "P1,40,M,P1_in.csv,P1_m.csv,ao\n"
                                                            "P2,50,F,P2_in.csv,P2_m.csv,ao\n"
                                                            "P3,60,F,P3_in.csv,P3_m.csv,sa\n");
  const Cohort c = read_cohort(m);
  const auto loads = load_patients(c);
  ASSERT_EQ(loads.size(), 3u);
  ASSERT_TRUE(loads[0].ok()) << loads[0].error;
  EXPECT_EQ(loads[0].data->measurements.time_s, (std::vector<double>{10, 20}));
  EXPECT_TRUE(std::isnan(loads[0].data->measurements.sbp_mmHg[1]));
  EXPECT_FALSE(loads[1].ok());
  const fs::path d = out_dir() / "cohort_batch";
  EXPECT_EQ(loads[1].error, "patient P2 (" + m.string() + ":3): " + (d / "P2_in.csv").string() +
                                ": cannot open file (not found)");
  EXPECT_FALSE(loads[2].ok());
  EXPECT_EQ(loads[2].error, "patient P3 (" + m.string() + ":4): " + (d / "P3_m.csv").string() +
                                ":3: SBP < DBP (sbp_mmHg=75, dbp_mmHg=78)");
  // load_patient throws the same message for the caller that wants exceptions.
  EXPECT_EQ(error_of([&] { load_patient(c.patients[2], c.source); }), loads[2].error);
}

TEST(DataCohort, MeasurementsOutsideInputSpan) {
  write("cohort_span/in.csv", "time_s,hr_bpm,workload\n0,80,0\n100,90,0.5\n");
  write("cohort_span/m.csv", "time_s,sbp_mmHg,dbp_mmHg\n10,120,80\n110,121,80\n");
  const fs::path m = write("cohort_span/patients.csv", std::string(kManifestHeader) + "P1,40,M,in.csv,m.csv,ao\n");
  const Cohort c = read_cohort(m);
  const fs::path d = out_dir() / "cohort_span";
  EXPECT_EQ(error_of([&] { load_patient(c.patients[0], c.source); }),
            "patient P1 (" + m.string() + ":2): " + (d / "m.csv").string() +
                ": reading at time_s=110 is after the last input time 100 s of " + (d / "in.csv").string());
}

TEST(DataCohort, SyntheticCohortLoads) {
  // data/sets/synthetic: 6 patients, beat readings every 5 s from
  // 10 s to 1020 s (203 rows), inputs on a 1 s grid to 1020 s. P00100 is 48, M (its _meta.json).
  for (const char* manifest : {"patients.csv", "patients_cuff.csv", "patients_clean.csv"}) {
    const Cohort c = read_cohort(fs::path(CVSID_SOURCE_DIR) / "data/sets/synthetic" / manifest);
    ASSERT_EQ(c.patients.size(), 6u) << manifest;
    for (const auto& l : load_patients(c)) EXPECT_TRUE(l.ok()) << l.error;
  }
  const Cohort c = read_cohort(fs::path(CVSID_SOURCE_DIR) / "data/sets/synthetic/patients.csv");
  EXPECT_EQ(c.patients[0].id, "P00100");
  EXPECT_EQ(c.patients[0].age, 48);
  EXPECT_EQ(c.patients[0].sex, 'M');
  EXPECT_EQ(c.patients[1].sex, 'F');
  const PatientData d = load_patient(c.patients[0], c.source);
  EXPECT_EQ(d.measurements.time_s.size(), 203u);
  EXPECT_EQ(d.measurements.time_s.front(), 10);
  EXPECT_EQ(d.measurements.sbp_mmHg.front(), 115.82);  // first row "10.0,115.82,71.30"
  EXPECT_EQ(d.measurements.dbp_mmHg.front(), 71.30);
  EXPECT_EQ(d.inputs.time_s.size(), 1021u);
}

TEST(DataCohort, WriteCohortRoundTrip) {
  std::vector<Patient> ps(2);
  ps[0].id = "A1";
  ps[0].age = 33;
  ps[0].sex = 'F';
  ps[0].inputs_path = "with,comma.csv";
  ps[0].measurements_path = "m.csv";
  ps[0].sigma_mmHg = 2.5;
  ps[1].id = "B2";
  ps[1].age = 70;
  ps[1].inputs_path = "i.csv";
  ps[1].measurements_path = "n.csv";
  ps[1].site = "sa";
  const fs::path p = out_dir() / "cohort_rt/patients.csv";
  fs::create_directories(p.parent_path());
  write_cohort(p, ps);
  const Cohort c = read_cohort(p);
  ASSERT_EQ(c.patients.size(), 2u);
  EXPECT_EQ(c.patients[0].inputs_path, p.parent_path() / "with,comma.csv");
  EXPECT_EQ(c.patients[0].sigma_mmHg, 2.5);
  EXPECT_TRUE(std::isnan(c.patients[1].sigma_mmHg));
  EXPECT_EQ(c.patients[1].site, "sa");
}
