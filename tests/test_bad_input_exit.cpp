// A bad value in each config reader (fit.toml, study TOML, tune TOML) and each data reader (bp
// CSV, inputs CSV, cohort manifest, UCI heart file, WFDB header) ends `cvsid` with exit status 2
// and one line "cvsid: error: <message>" naming the file, the field and the rule (docs/limits.md
// "Exit codes"; base/error.hpp InputError). Every validator below cli/ throws InputError, so no
// caller has to convert another exception type; a std::invalid_argument reaching cli/main.cpp
// would be reported as an internal error (exit 3). Inputs go to <build>/test_out/bad_input_exit/.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <string>

#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;

const fs::path kSets = fs::path(CVSID_SOURCE_DIR) / "data/sets";

fs::path dir_of(const std::string& name) {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/bad_input_exit" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

fs::path write(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

std::string q(const fs::path& p) {  // the path in single quotes for the shell
  std::string s(1, '\'');
  s += p.string();
  s += '\'';
  return s;
}

// Exit status 2 and exactly one stderr line "cvsid: error: ..." holding every part.
void expect_exit_2(const std::string& args, const fs::path& dir, std::initializer_list<std::string> parts) {
  const test_util::CliRun r = test_util::run_cvsid(args, dir);
  EXPECT_EQ(r.status, 2) << args << "\n" << r.err;
  EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
  for (const auto& p : parts) EXPECT_NE(r.err.find(p), std::string::npos) << "'" << r.err << "' lacks '" << p << "'";
}

// A one-patient cohort of the bundled synthetic P00100 whose files the caller may replace.
struct Cohort {
  fs::path dir, manifest, inputs, measurements;
  explicit Cohort(const std::string& name, const std::string& row = "P00100,48,M,in.csv,bp.csv,ao")
      : dir(dir_of(name)), manifest(dir / "patients.csv"), inputs(dir / "in.csv"), measurements(dir / "bp.csv") {
    write(manifest, "patient_id,age,sex,inputs,measurements,site\n" + row + "\n");
    fs::copy_file(kSets / "synthetic/P00100_inputs.csv", inputs);
    fs::copy_file(kSets / "synthetic/P00100_cuff.csv", measurements);
  }
  std::string fit(const std::string& extra = "") const {
    return "fit --cohort " + q(manifest) + " --model closed-loop --free K2 --out " + q(dir / "fit.h5") + " " + extra;
  }
};

TEST(BadInputExit, FitTomlValue) {
  const Cohort c("fit_toml");
  const fs::path cfg = write(c.dir / "fit.toml", "multistart = 2\nwarm_start = \"later\"\n");
  expect_exit_2(c.fit("--config " + q(cfg)), c.dir, {"fit.toml", "warm_start", "\"pilot:N\""});
}

// A built-in protocol's option is checked by data/protocols.cpp through the study reader.
TEST(BadInputExit, StudyTomlProtocolOption) {
  const fs::path d = dir_of("study_protocol");
  const fs::path cfg = write(d / "study.toml",
                             "model = \"closed-loop\"\n[protocol]\nbuiltin = \"bruce\"\nrest_s = -5\n"
                             "[parameters]\nK2 = { min = 0.5, max = 1.5, levels = 2 }\n[design]\ntype = \"grid\"\n"
                             "[[outputs]]\nkind = \"peak_sbp\"\nwindow = \"exercise\"\n");
  expect_exit_2("study --config " + q(cfg) + " --out " + q(d / "s.h5"), d, {"study.toml", "protocol", "rest_s=-5"});
}

// A design rule checked by studies/design.cpp (odd Morris levels), named with the config file.
TEST(BadInputExit, StudyTomlDesignRule) {
  const fs::path d = dir_of("study_design");
  const fs::path cfg = write(d / "study.toml",
                             "model = \"closed-loop\"\n[protocol]\nbuiltin = \"rest\"\n"
                             "[parameters]\nK2 = { min = 0.5, max = 1.5 }\nT1 = { min = 1, max = 3 }\n"
                             "[design]\ntype = \"morris\"\nr = 4\nlevels = 3\n"
                             "[[outputs]]\nkind = \"mean_map\"\n");
  const test_util::CliRun r = test_util::run_cvsid("study --config " + q(cfg) + " --out " + q(d / "s.h5"), d);
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
  EXPECT_NE(r.err.find("study.toml"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("levels"), std::string::npos) << r.err;
}

TEST(BadInputExit, TuneTomlValue) {
  const fs::path d = dir_of("tune");
  const fs::path cfg = write(d / "tune.toml", "[reference]\nfile = \"" + (kSets / "thesis/tmt.csv").string() +
                                                  "\"\n[simulation]\nrtol = -1e-8\n[grid]\nalpha = [2, 4]\n");
  expect_exit_2("tune --config " + q(cfg) + " --out " + q(d / "t.h5"), d, {"tune.toml", "rtol"});
}

// A cohort fit records a patient's bad data file as that patient's failure (the others are
// fitted); a reference or inputs file named by the command itself stops the run at once.
TEST(BadInputExit, BpCsvValue) {
  const fs::path d = dir_of("bp_csv");
  write(d / "bp.csv", "time_s,sbp_mmHg,dbp_mmHg\n60.0,113.9,83.8\n120.0,-4,77.3\n");
  const fs::path cfg = write(d / "tune.toml", "[reference]\nfile = \"bp.csv\"\n[grid]\nalpha = [2, 4]\n");
  expect_exit_2("tune --config " + q(cfg) + " --out " + q(d / "t.h5"), d, {"bp.csv:3", "sbp_mmHg", "-4"});
}

TEST(BadInputExit, InputsCsvValue) {
  const fs::path d = dir_of("inputs_csv");
  const fs::path in = write(d / "in.csv", "time_s,hr_bpm,workload\n0.0,81,0\n1.0,900,0\n2.0,81,0\n");
  expect_exit_2("simulate --model closed-loop --inputs " + q(in) + " --out " + q(d / "s.h5"), d, {"in.csv:3", "hr_bpm", "900"});
}

TEST(BadInputExit, CohortManifestValue) {
  const Cohort c("manifest", "P00100,48,X,in.csv,bp.csv,ao");
  expect_exit_2(c.fit(), c.dir, {"patients.csv:2", "sex", "X"});
}

// The 14-attribute comma-separated UCI file is refused with the reason (data/uci_heart.cpp).
TEST(BadInputExit, UciHeartFile) {
  const fs::path d = dir_of("uci");
  const fs::path f = write(d / "cleveland.data", "63,1,1,145,233,1,2,150,0,2.3,3,0,6,0\n");
  expect_exit_2("import uci-heart " + q(f) + " --out " + q(d / "out"), d, {"cleveland.data:1", "14-attribute"});
}

TEST(BadInputExit, WfdbHeaderValue) {
  const fs::path d = dir_of("wfdb");
  write(d / "rec.hea", "rec 1 -125 100\nrec.dat 16 200 12 0 0 0 0 ABP\n");
  write(d / "rec.dat", std::string(200, '\0'));
  expect_exit_2("import wfdb " + q(d / "rec") + " --out " + q(d / "beats.csv"), d, {"rec.hea:1", "-125"});
}

// An option a data/ validator checks (WfdbImportOptions via import_wfdb_to_cohort) is named as
// the option the user typed.
TEST(BadInputExit, WfdbImportOptionNamedAsTheOption) {
  const fs::path d = dir_of("wfdb_option");
  expect_exit_2("import wfdb " + q(kSets / "mimic_041/041s") + " --cohort-dir " + q(d / "c") +
                    " --age 200 --sex M",
                d, {"import wfdb: --age=200", "0-120"});
}

}  // namespace
