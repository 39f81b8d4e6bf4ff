// No data loss, crash, hang or dead end on the inputs a config or manifest names and on the
// files a run leaves behind (docs/limits.md), probed through the executable (CVSID_EXE):
// - the files a study or tune config names are inputs: --out may not be one of them;
// - option values and formulas that once crashed the executable end in exit 2 with one line;
// - a FIFO or device named by a manifest or a config is refused without reading it, and an
//   output grid of 1e300 points is refused before the run;
// - a .part that a run left when it stopped early (killed before its first checkpoint, or on a
//   full disk / the file size limit) is continued by --resume, and the continued run gives the
//   numbers of an uninterrupted one.
// Every run is wrapped in `timeout`, so a hang fails the test (exit 124) instead of blocking.
// Outputs go to <build>/test_out/reliability_io/.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "results/h5file.hpp"
#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using cvsid::results::File;
using cvsid::results::Mode;
using test_util::CliRun;

const std::string kTimeout = "timeout 300";  // a run that hangs ends with 124
const std::string kSynth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";

fs::path dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/reliability_io";
  fs::create_directories(d);
  return d;
}
std::string path(const std::string& name) { return (dir() / name).string(); }
void put(const std::string& p, const std::string& text) { std::ofstream(p, std::ios::binary) << text; }
CliRun cvsid(const std::string& args, const std::string& shell_prefix = "") {
  return test_util::run_cvsid(args, dir(), shell_prefix + " " + kTimeout);
}
// The last line of stderr (runs that printed progress before failing).
std::string last_line(const std::string& err) {
  const std::size_t start = err.size() < 2 ? std::string::npos : err.rfind('\n', err.size() - 2);
  return start == std::string::npos ? err : err.substr(start + 1);
}
void expect_error(const CliRun& r, int status, const std::string& prefix, std::initializer_list<std::string> parts,
                  const std::string& what) {
  const std::string line = last_line(r.err);
  EXPECT_EQ(r.status, status) << what << "\n" << r.err;
  EXPECT_EQ(line.rfind(prefix, 0), 0u) << what << ": " << r.err;
  EXPECT_EQ(line.find('\n'), line.size() - 1) << what << ": not one line: " << line;
  for (const auto& p : parts) EXPECT_NE(line.find(p), std::string::npos) << what << ": '" << line << "' lacks '" << p << "'";
}
void expect_input_error(const std::string& args, std::initializer_list<std::string> parts) {
  expect_error(cvsid(args), 2, "cvsid: error: ", parts, args);
}

// A manifest of the bundled synthetic patients `ids` (their beat-wise readings).
// The patients' files are copied beside the manifest: `cvsid fit` reads only files inside the
// manifest's folder (without --allow-outside-files).
std::string manifest(const std::string& name, const std::vector<std::string>& ids) {
  std::string text = "patient_id,age,sex,inputs,measurements,site\n";
  const char* ages[] = {"48,M", "59,F", "79,F", "65,M"};
  for (std::size_t k = 0; k < ids.size(); ++k) {
    for (const std::string& f : {ids[k] + "_inputs.csv", ids[k] + "_beat.csv"})
      fs::copy_file(kSynth + f, dir() / f, fs::copy_options::overwrite_existing);
    text += ids[k] + "," + ages[k % 4] + "," + ids[k] + "_inputs.csv," + ids[k] + "_beat.csv,ao\n";
  }
  put(path(name), text);
  return path(name);
}

// ---- 1. the files a config names are inputs ----------------------------------------------------

TEST(ConfigInputs, StudyAndTuneRefuseAnOutThatIsAFileTheirConfigNames) {
  const std::string csv = path("in.csv"), inputs = "time_s,hr_bpm,workload\n0,70,0\n30,70,0\n";
  put(csv, inputs);
  put(path("sp.toml"), "model = \"closed-loop\"\n[protocol]\nfile = \"in.csv\"\n[parameters]\nK2 = [0.5, 1.5]\n"
                       "[design]\ntype = \"lhs\"\nN = 2\n[[outputs]]\nkind = \"peak_sbp\"\n");
  expect_input_error("study --config '" + path("sp.toml") + "' --out '" + csv + "' --force",
                     {csv, "is also an input of this run"});
  EXPECT_EQ(test_util::slurp(csv), inputs) << "the study overwrote its protocol file";
  // tune: the reference pressure file of [reference].
  const std::string ref = path("tmt.csv");
  fs::copy_file(std::string(CVSID_SOURCE_DIR) + "/data/sets/thesis/tmt.csv", ref, fs::copy_options::overwrite_existing);
  const std::string ref_before = test_util::slurp(ref);
  put(path("tune.toml"), "[reference]\nfile = \"tmt.csv\"\n[grid]\nalpha = [10, 20]\n");
  expect_input_error("tune --config '" + path("tune.toml") + "' --out '" + ref + "' --force",
                     {ref, "is also an input of this run"});
  EXPECT_EQ(test_util::slurp(ref), ref_before) << "tune overwrote its reference file";
}

// ---- 2. crashes -------------------------------------------------------------------------------

TEST(NoCrash, PopulationCandidatesThatNameNothing) {
  const std::string fit = "fit --population --cohort '" + kSynth + "patients.csv' --random K2 --until 20 --out '" +
                          path("cand.h5") + "' --candidates ";
  expect_input_error(fit + "';;'", {"--candidates", "names no candidate"});
  expect_input_error(fit + "' '", {"--candidates", "names no candidate"});
}

TEST(NoCrash, PopulationInWhichEveryPatientIsExcluded) {
  // Every file of the manifest missing: each patient fails to load.
  put(path("gone.csv"), "patient_id,age,sex,inputs,measurements,site\nA,50,M,no_in_a.csv,no_bp_a.csv,ao\n"
                        "B,60,F,no_in_b.csv,no_bp_b.csv,ao\n");
  expect_error(cvsid("fit --population --cohort '" + path("gone.csv") + "' --random K2 --out '" + path("gone.h5") + "'"), 2,
               "cvsid: error: ", {"no patient could be evaluated"}, "manifest of missing files");
  EXPECT_FALSE(fs::exists(path("gone.h5")));
  // Model C on beat-wise readings of model D's patients: no patient has a reference to track.
  expect_error(cvsid("fit --population --cohort '" + manifest("ctl.csv", {"P00100", "P00101"}) +
                     "' --model controller --random alpha --until 20 --out '" + path("ctl.h5") + "'"),
               2, "cvsid: error: ", {"no patient could be evaluated"}, "--model controller --random alpha");
}

TEST(NoCrash, FormulaNestedTenThousandDeep) {
  const std::string deep = std::string(10000, '(') + "age" + std::string(10000, ')');
  expect_input_error("fit --population --cohort '" + kSynth + "patients.csv' --random K2 --covariates 'K2: " + deep +
                         "' --out '" + path("deep.h5") + "'",
                     {"--covariates K2", "nested deeper than 100 levels"});
  expect_input_error("fit --population --cohort '" + kSynth + "patients.csv' --random K2 --covariates 'K2: " +
                         std::string(10000, '-') + "age' --out '" + path("deep.h5") + "'",
                     {"nested deeper than 100 levels"});
  put(path("deep.toml"), "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\n"
                         "[covariates]\nage = 50\n[covariate_model]\nK_Sao = \"" + std::string(10000, '(') + "ref" +
                             std::string(10000, ')') + "\"\n[design]\ntype = \"lhs\"\nN = 2\n[[outputs]]\nkind = \"peak_sbp\"\n");
  expect_input_error("study --config '" + path("deep.toml") + "' --out '" + path("deep_study.h5") + "'",
                     {"covariate_model.K_Sao", "nested deeper than 100 levels"});
  // 100 levels are fine: the limit is not below formulas anybody writes.
  put(path("nested.toml"), "model = \"open-loop\"\n[protocol]\nduration_s = 2\n[parameters]\nK_Sao = [4e8, 5e8]\n"
                           "[covariates]\nage = 50\n[covariate_model]\nK_Sao = \"" + std::string(99, '(') + "ref" +
                               std::string(99, ')') + "\"\n[design]\ntype = \"lhs\"\nN = 2\n[[outputs]]\nkind = \"peak_sbp\"\n");
  const CliRun ok = cvsid("study --config '" + path("nested.toml") + "' --out '" + path("nested.h5") + "'");
  EXPECT_EQ(ok.status, 0) << ok.err;
}

// ---- 3. hangs ---------------------------------------------------------------------------------

TEST(NoHang, ManifestRowNamingADeviceOrAFifo) {
  const std::string fifo = path("rows.fifo");
  fs::remove(fifo);
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  const std::string m = path("special.csv");
  put(m, "patient_id,age,sex,inputs,measurements,site\nP00100,48,M," + kSynth + "P00100_inputs.csv," + kSynth +
             "P00100_beat.csv,ao\nZ,50,M,/dev/zero," + kSynth + "P00101_beat.csv,ao\nF,50,F," + kSynth +
             "P00101_inputs.csv," + fifo + ",ao\n");
  const std::string out = path("special.h5");
  fs::remove(out);
  const CliRun r = cvsid("fit --cohort '" + m + "' --allow-outside-files --model closed-loop --free K2 --until 20 --out '" + out + "'");
  ASSERT_NE(r.status, 124) << "the fit hung on /dev/zero or the FIFO";
  ASSERT_TRUE(fs::exists(out)) << r.err;
  const File f = File::open(out, Mode::ReadOnly);
  EXPECT_EQ(f.read_ints("/fit/status").data[0], 0) << "the regular patient converges";
  for (int i : {1, 2}) {  // FitStatus::Failed, with the reader's reason
    EXPECT_EQ(f.read_ints("/fit/status").data[i], 2) << i;
    EXPECT_NE(f.read_strings("/fit/message")[i].find("not a regular file"), std::string::npos) << f.read_strings("/fit/message")[i];
  }
  // The population fit hashes the same files before it starts.
  const CliRun p = cvsid("fit --population --cohort '" + m + "' --allow-outside-files --random K2 --until 20 --out '" +
                         path("special_pop.h5") + "'");
  EXPECT_NE(p.status, 124) << "the population fit hung on /dev/zero or the FIFO";
  EXPECT_EQ(p.status, 0) << p.err;
  // A fit.toml that is a FIFO.
  expect_input_error("fit --config '" + fifo + "' --out '" + path("cfg_fifo.h5") + "'", {fifo, "not a regular file"});
}

TEST(NoHang, StudyOutputGridOf1e300Points) {
  put(path("dt.toml"), "model = \"open-loop\"\noutput_dt_s = 1e-300\n[protocol]\nduration_s = 3\n[parameters]\n"
                       "K_Sao = [4e8, 5e8]\n[design]\ntype = \"lhs\"\nN = 2\n[[outputs]]\nkind = \"mean\"\nobservable = \"p_ao\"\n");
  expect_input_error("study --config '" + path("dt.toml") + "' --out '" + path("dt.h5") + "'",
                     {"dt.toml:2: output_dt_s", "3e+300 output points", "above the limit of 1e+08"});
}

// ---- 4. resume --------------------------------------------------------------------------------

const std::string kPopArgs = "--random K2 --until 20";

// A .part as a run leaves it when killed before its first checkpoint: the file and its root
// attributes, nothing else (File::create flushes them first); and one killed inside create.
TEST(Resume, PopulationPartWithoutACheckpointStartsOver) {
  const std::string m = manifest("pop2.csv", {"P00100", "P00101"});
  const std::string ref = path("pop_ref.h5"), out = path("pop_part.h5");
  fs::remove(ref), fs::remove(out);
  const std::string fit = "fit --population --cohort '" + m + "' " + kPopArgs + " --out ";
  ASSERT_EQ(cvsid(fit + "'" + ref + "'").status, 0);
  for (const bool empty : {false, true}) {
    fs::remove(out);
    if (empty) put(out + ".part", "");
    else File::create(out + ".part", {"0", "cvsid fit --population", "model = \"closed-loop\"\n", {}}).close();
    const CliRun r = cvsid(fit + "'" + out + "' --resume");
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.err.find("cannot be continued"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out + ".part"));
    EXPECT_EQ(File::open(out, Mode::ReadOnly).read_doubles("/population/theta").data,
              File::open(ref, Mode::ReadOnly).read_doubles("/population/theta").data);
  }
}

TEST(Resume, CohortFitPartWithoutItsTableStartsOver) {
  const std::string m = manifest("fit1.csv", {"P00100"});
  const std::string out = path("fit_created.h5");
  fs::remove(out);
  File::create(out + ".part", {"0", "cvsid fit", "", {}}).close();  // stopped inside create_fit
  const CliRun r = cvsid("fit --cohort '" + m + "' --model closed-loop --free K2 --until 20 --out '" + out + "' --resume");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("cannot be continued"), std::string::npos) << r.err;
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_ints("/fit/status").data, (std::vector<std::int64_t>{0}));
}

// `ulimit -f` (RLIMIT_FSIZE; cvsid ignores SIGXFSZ, so writes fail with EFBIG as on a full disk)
// bisected between a limit below the new file and one above the whole run, so that the probes
// fall at the stages of the run (creating the file, the commits, the end) down to the last
// commit before the end. Each stopped run ends in exit 3 naming the file and leaves a .part that
// a second limited attempt does not damage; --resume without the limit then finishes with the
// numbers of the run that never stopped.
struct LimitedRuns {
  int stopped = 0;
  std::size_t most_resumed = 0;  // the largest count of rows/patients a --resume found committed
  bool from_checkpoint = false;  // a population --resume continued from an outer iteration
};
LimitedRuns run_under_limits(const std::string& cmd, const std::string& out, const std::string& dataset) {
  fs::remove(out + ".ref");  // the run that never stops
  const CliRun ref = cvsid(cmd + " --out '" + out + ".ref'");
  EXPECT_EQ(ref.status, 0) << ref.err;
  if (ref.status != 0) return {};
  const std::vector<double> want = File::open(out + ".ref", Mode::ReadOnly).read_doubles(dataset).data;
  struct stat st {};  // the space reserved for commits beyond the end is released when the file is done
  EXPECT_EQ(stat((out + ".ref").c_str(), &st), 0);
  EXPECT_LT(st.st_blocks * 512, st.st_size + (64 << 10)) << out << ".ref keeps reserved blocks";
  LimitedRuns n;
  int lo = 16, hi = 16384;  // blocks of ulimit -f (512 bytes in dash)
  while (hi - lo > 1) {
    const int kb = (lo + hi) / 2;
    fs::remove(out), fs::remove(out + ".part");
    const std::string limit = "ulimit -f " + std::to_string(kb) + ";";
    const CliRun r = cvsid(cmd + " --out '" + out + "'", limit);
    if (r.status == 0) {
      hi = kb;
      continue;
    }
    lo = kb;
    ++n.stopped;
    expect_error(r, 3, "cvsid: library error: ", {out + ".part"}, limit);
    const CliRun again = cvsid(cmd + " --out '" + out + "' --resume", limit);  // still limited
    EXPECT_EQ(again.status, 3) << limit << " " << again.err;
    const CliRun resumed = cvsid(cmd + " --out '" + out + "' --resume");
    EXPECT_EQ(resumed.status, 0) << limit << " " << resumed.err;
    if (resumed.status != 0) continue;
    EXPECT_EQ(File::open(out, Mode::ReadOnly).read_doubles(dataset).data, want) << limit;
    EXPECT_FALSE(fs::exists(out + ".part")) << limit;
    const std::size_t at = resumed.err.find("resuming: ");
    if (at != std::string::npos) n.most_resumed = std::max(n.most_resumed, std::stoul(resumed.err.substr(at + 10)));
    n.from_checkpoint |= resumed.err.find("continues from outer iteration") != std::string::npos;
  }
  EXPECT_LT(hi, 16384) << "the run never finished under the largest limit";
  return n;
}

TEST(Resume, CohortFitStoppedByTheFileSizeLimitContinues) {
  const std::string m = manifest("fit3.csv", {"P00100", "P00101", "P00102"});
  const std::string cmd = "--threads 1 fit --cohort '" + m + "' --model closed-loop --free K2 --until 20";
  const LimitedRuns n = run_under_limits(cmd, path("fit3.h5"), "/fit/estimate");
  EXPECT_GT(n.stopped, 2);
  EXPECT_GE(n.most_resumed, 2u) << "no stopped run had committed patients to continue";
}

TEST(Resume, PopulationFitStoppedByTheFileSizeLimitContinues) {
  const std::string m = manifest("pop3.csv", {"P00100", "P00101", "P00102"});
  const LimitedRuns n =
      run_under_limits("--threads 1 fit --population --cohort '" + m + "' " + kPopArgs, path("pop3.h5"), "/population/theta");
  EXPECT_GT(n.stopped, 2);
  EXPECT_TRUE(n.from_checkpoint) << "no stopped run had a checkpoint to continue from";
}

TEST(Resume, StudyStoppedByTheFileSizeLimitContinues) {
  put(path("lim.toml"), "model = \"open-loop\"\n[protocol]\nduration_s = 2\n[parameters]\nK_Sao = [4e8, 5e8]\n"
                        "R_Sar = [1e8, 2e8]\n[design]\ntype = \"sobol\"\nN = 64\nbootstrap = 50\n[[outputs]]\nkind = \"peak_sbp\"\n");
  const std::string cmd = "--threads 1 study --config '" + path("lim.toml") + "' --batch 32";
  const LimitedRuns n = run_under_limits(cmd, path("lim.h5"), "/study/outputs");
  EXPECT_GT(n.stopped, 2);
  EXPECT_GT(n.most_resumed, 0u) << "no stopped run had committed rows to continue";
}

}  // namespace
