// No result is lost or silently wrong: every probe of docs/limits.md and results/README.md
// ("Replacing an output safely") through the executable (CVSID_EXE) and results::Output.
// Bad input ends in exit 2 with one line "cvsid: error: ..."; a write failure in exit 3 with one
// line naming the file; in both cases the previous --out is byte-identical afterwards and no
// temporary file is left. Outputs go to <build>/test_out/reliability/.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "base/error.hpp"
#include "base/output_target.hpp"
#include "results/h5file.hpp"
#include "results/output_file.hpp"

namespace {

namespace fs = std::filesystem;
using cvsid::results::File;
using cvsid::results::Mode;
using cvsid::results::Output;

fs::path dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/reliability";
  fs::create_directories(d);
  return d;
}
std::string path(const std::string& name) { return (dir() / name).string(); }

std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}
void put(const std::string& p, const std::string& text) { std::ofstream(p, std::ios::binary) << text; }

struct CliRun {
  int status;       // exit status, -1 if killed by a signal
  int signal;       // the signal if killed
  std::string err;  // stderr
};
// `<shell_prefix> exec cvsid <args>` in /bin/sh, stderr captured (per process and call: ctest runs
// tests in parallel processes).
CliRun cvsid(const std::string& args, const std::string& shell_prefix = "") {
  static int calls = 0;
  const std::string err = path("stderr_" + std::to_string(getpid()) + "_" + std::to_string(++calls) + ".txt");
  const std::string cmd = shell_prefix + " exec '" + CVSID_EXE + "' " + args + " >/dev/null 2>'" + err + "'";
  const int w = std::system(cmd.c_str());
  return {WIFEXITED(w) ? WEXITSTATUS(w) : -1, WIFSIGNALED(w) ? WTERMSIG(w) : 0, slurp(err)};
}

void expect_one_line(const CliRun& r, int status, const std::string& prefix, std::initializer_list<std::string> parts,
                     const std::string& what) {
  EXPECT_EQ(r.status, status) << what << "\n" << r.err;
  EXPECT_EQ(r.err.rfind(prefix, 0), 0u) << what << ": " << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << what << ": not one line: " << r.err;
  for (const auto& p : parts) EXPECT_NE(r.err.find(p), std::string::npos) << what << ": '" << r.err << "' lacks '" << p << "'";
}
void expect_input_error(const std::string& args, std::initializer_list<std::string> parts) {
  expect_one_line(cvsid(args), 2, "cvsid: error: ", parts, args);
}
// For runs that did work (and printed their progress lines) before failing: exit 2, the last
// stderr line is the one error line.
void expect_final_error(const std::string& args, std::initializer_list<std::string> parts) {
  CliRun r = cvsid(args);
  ASSERT_FALSE(r.err.empty()) << args;
  const std::size_t start = r.err.rfind('\n', r.err.size() - 2);
  r.err = start == std::string::npos ? r.err : r.err.substr(start + 1);
  expect_one_line(r, 2, "cvsid: error: ", parts, args);
}

// A results file of `simulate` (a few kB): the "previous results" the probes must not lose.
std::string previous_simulation(const std::string& name) {
  const std::string p = path(name);
  fs::remove(p);
  const CliRun r = cvsid("simulate --model open-loop --beats 2 --record-beats 1 --sample-every 0.01 --out '" + p + "'");
  EXPECT_EQ(r.status, 0) << r.err;
  return p;
}

// Nothing beside `target` but the target itself: no <out>.tmp, no <out>.lock.
void expect_no_leftovers(const std::string& target) {
  EXPECT_FALSE(fs::exists(target + ".tmp")) << target;
  EXPECT_FALSE(fs::exists(target + ".lock")) << target;
}

const std::string kInputsCsv = "time_s,hr_bpm,workload\n0,70,0\n30,70,0\n";

// ---- 1. atomic outputs ------------------------------------------------------------------------

TEST(SafeOutput, SecondWriterIsRefusedAndTheFileBeingWrittenIsUntouched) {
  const std::string out = previous_simulation("locked.h5");
  const std::string before = slurp(out);
  {
    Output held({out, "/simulation", {}, false});  // a first run holding --out
    expect_input_error("simulate --model open-loop --beats 3 --out '" + out + "'",
                       {out, "another cvsid run is writing this file", ".lock"});
    EXPECT_EQ(slurp(out), before) << "the refused run touched the file";
  }
  // Released: the next run replaces it, and the lock file is gone.
  EXPECT_EQ(cvsid("simulate --model open-loop --beats 3 --record-beats 1 --out '" + out + "'").status, 0);
  EXPECT_NE(slurp(out), before);
  EXPECT_NO_THROW(File::open(out, Mode::ReadOnly).close());
  expect_no_leftovers(out);
}

TEST(SafeOutput, TwoConcurrentRunsLeaveOneReadableFile) {
  // The reproduction: a long closed-loop run, then a short open-loop run on the same --out.
  const std::string out = path("concurrent.h5");
  fs::remove(out);
  const std::string err = path("concurrent_first.txt");
  const std::string first = std::string("'") + CVSID_EXE + "' simulate --model closed-loop --protocol rest --duration 40 --out '" +
                            out + "' 2>'" + err + "' & echo $! > '" + path("concurrent.pid") + "'";
  ASSERT_EQ(std::system(first.c_str()), 0);
  const auto t0 = std::chrono::steady_clock::now();
  while (!fs::exists(out + ".lock") && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30))
    usleep(10000);
  ASSERT_TRUE(fs::exists(out + ".lock")) << slurp(err);
  expect_input_error("simulate --model open-loop --beats 3 --out '" + out + "'", {"another cvsid run is writing this file"});
  const pid_t pid = std::stoi(slurp(path("concurrent.pid")));
  while (kill(pid, 0) == 0 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(300)) usleep(20000);
  const File f = File::open(out, Mode::ReadOnly);  // the first run's complete file
  EXPECT_EQ(f.read_attr_string("/simulation", "model"), "closed-loop");
  expect_no_leftovers(out);
}

TEST(SafeOutput, OutputThatIsAnInputIsRefusedEvenWithForce) {
  const std::string csv = path("inputs_self.csv");
  put(csv, kInputsCsv);
  expect_input_error("simulate --model closed-loop --inputs '" + csv + "' --out '" + csv + "' --force",
                     {csv, "is also an input of this run"});
  EXPECT_EQ(slurp(csv), kInputsCsv);
  // The same file under another name (a hard link) is the same input.
  const std::string link = path("inputs_link.h5");
  fs::remove(link);
  fs::create_hard_link(csv, link);
  expect_input_error("simulate --model closed-loop --inputs '" + csv + "' --out '" + link + "' --force",
                     {"is also an input of this run"});
  EXPECT_EQ(slurp(csv), kInputsCsv);
  // A study's own config.
  const std::string toml = path("self.toml");
  const std::string cfg = "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\n[design]\ntype = \"lhs\"\nN = 2\n"
                          "[[outputs]]\nkind = \"peak_sbp\"\n";
  put(toml, cfg);
  expect_input_error("study --config '" + toml + "' --out '" + toml + "' --force", {"is also an input of this run"});
  EXPECT_EQ(slurp(toml), cfg);
  // A cohort fit's measurements (the probe that once destroyed them), and its manifest.
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  const std::string manifest = path("fit_self.csv"), meas = path("fit_self_beat.csv");
  fs::copy_file(synth + "P00100_beat.csv", meas, fs::copy_options::overwrite_existing);
  put(manifest, "patient_id,age,sex,inputs,measurements,site\nP1,48,M," + synth + "P00100_inputs.csv," + meas + ",ao\n");
  const std::string meas_before = slurp(meas);
  expect_input_error("fit --cohort '" + manifest + "' --allow-outside-files --model closed-loop --free K2 --until 20 --out '" + meas + "' --force",
                     {"is also an input of this run"});
  expect_input_error("fit --cohort '" + manifest + "' --allow-outside-files --model closed-loop --free K2 --until 20 --out '" + manifest + "'",
                     {"is also an input of this run"});
  EXPECT_EQ(slurp(meas), meas_before);
  expect_no_leftovers(csv);
}

TEST(SafeOutput, ReplacingAFileThatIsNotOursNeedsForce) {
  const std::string out = path("foreign.txt");
  put(out, "measurements I want to keep\n");
  expect_input_error("simulate --model open-loop --beats 2 --out '" + out + "'",
                     {out, "exists and is not a cvsid results file", "--force"});
  EXPECT_EQ(slurp(out), "measurements I want to keep\n");
  // A results file of another command (/simulation where /batch is written).
  const std::string sim = previous_simulation("other_command.h5");
  const std::string before = slurp(sim);
  const std::string batch = path("batch_rows.csv");
  put(batch, "instance_id,K_Sao\na,4.44e8\n");
  expect_input_error("simulate --model open-loop --beats 2 --batch '" + batch + "' --out '" + sim + "'",
                     {"without /batch", "--force"});
  EXPECT_EQ(slurp(sim), before);
  // With --force both are replaced by complete results files.
  EXPECT_EQ(cvsid("simulate --model open-loop --beats 2 --record-beats 1 --out '" + out + "' --force").status, 0);
  EXPECT_TRUE(File::open(out, Mode::ReadOnly).exists("/simulation"));
  EXPECT_EQ(cvsid("simulate --model open-loop --beats 2 --batch '" + batch + "' --out '" + sim + "' --force").status, 0);
  EXPECT_TRUE(File::open(sim, Mode::ReadOnly).exists("/batch"));
  // A results file of the same command is replaced without --force.
  EXPECT_EQ(cvsid("simulate --model open-loop --beats 3 --batch '" + batch + "' --out '" + sim + "'").status, 0);
  expect_no_leftovers(sim);
}

// `cvsid import` writes CSV files under the same rules (base/output_target.hpp, data/output_files.hpp).
const std::string kMimic = std::string(CVSID_SOURCE_DIR) + "/data/sets/mimic_041/041s";
const std::string kCleveland = std::string(CVSID_SOURCE_DIR) + "/data/sets/uci_heart/cleveland.data";

// Every file of a directory and its bytes.
std::map<std::string, std::string> files_of(const fs::path& d) {
  std::map<std::string, std::string> m;
  for (const auto& e : fs::directory_iterator(d)) m[e.path().filename().string()] = slurp(e.path().string());
  return m;
}

TEST(SafeImport, WfdbOutRefusesForeignFilesAndRecordFilesAndRenamesIntoPlace) {
  const std::string out = path("import_beats.csv");
  put(out, "notes I want to keep\n");
  expect_input_error("import wfdb '" + kMimic + "' --out '" + out + "'",
                     {out, "exists and is not a cvsid import output of this kind", "--force"});
  EXPECT_EQ(slurp(out), "notes I want to keep\n");
  const std::string h5 = previous_simulation("import_over_results.h5"), h5_before = slurp(h5);
  expect_input_error("import wfdb '" + kMimic + "' --out '" + h5 + "'", {"not a cvsid import output", "--force"});
  EXPECT_EQ(slurp(h5), h5_before);
  // A file of the record itself, even with --force.
  const std::string hea = path("rec/041s.hea");
  fs::create_directories(path("rec"));
  for (const char* f : {"041s.hea", "041s01.hea", "041s01.dat", "041s02.hea", "041s02.dat"})
    fs::copy_file(std::string(CVSID_SOURCE_DIR) + "/data/sets/mimic_041/" + f, path("rec/") + f, fs::copy_options::overwrite_existing);
  const std::string hea_before = slurp(hea);
  expect_input_error("import wfdb '" + path("rec/041s") + "' --out '" + path("rec/041s01.dat") + "' --force",
                     {"is also an input of this run"});
  EXPECT_EQ(slurp(hea), hea_before);
  // --force replaces the foreign file; an import output of the same kind needs no --force.
  ASSERT_EQ(cvsid("import wfdb '" + kMimic + "' --out '" + out + "' --force").status, 0);
  EXPECT_NE(slurp(out).find("time_s,sbp_mmHg,dbp_mmHg,map_mmHg,hr_bpm\n"), std::string::npos);
  ASSERT_EQ(cvsid("import wfdb '" + kMimic + "' --out '" + out + "' --max-hr 96").status, 0);
  expect_no_leftovers(out);
  // A failing import (no such channel) leaves the previous output as it was.
  const std::string before = slurp(out);
  expect_input_error("import wfdb '" + kMimic + "' --channel PAPX --out '" + out + "'", {"PAPX"});
  EXPECT_EQ(slurp(out), before);
  expect_no_leftovers(out);
}

TEST(SafeImport, WfdbCohortAppendIsLockedAndAFailureChangesNothing) {
  const fs::path d = path("import_cohort");
  fs::remove_all(d);
  ASSERT_EQ(cvsid("import wfdb '" + kMimic + "' --cohort-dir '" + d.string() + "' --age 70 --sex M").status, 0);
  const auto before = files_of(d);
  EXPECT_EQ(before.size(), 3u);  // patients.csv, 041s_inputs.csv, 041s_measurements.csv: no temporaries
  // A second import into the directory while one holds the manifest's lock is refused at once.
  {
    cvsid::OutputTarget held({(d / "patients.csv").string(), {}, false, {}});
    expect_input_error("import wfdb '" + kMimic + "' --cohort-dir '" + d.string() + "' --age 70 --sex M --patient-id b",
                       {"another cvsid run is writing this file"});
  }
  EXPECT_EQ(files_of(d), before);
  // A manifest row's files that are not import outputs of their kind need --force; nothing changes.
  put((d / "c_inputs.csv").string(), "my own notes\n");
  auto foreign = files_of(d);
  expect_input_error("import wfdb '" + kMimic + "' --cohort-dir '" + d.string() + "' --age 70 --sex M --patient-id c",
                     {"c_inputs.csv", "not a cvsid import output of this kind", "--force"});
  EXPECT_EQ(files_of(d), foreign);
  // The append: a second patient joins the manifest, the first one's files stay as they were.
  ASSERT_EQ(cvsid("import wfdb '" + kMimic + "' --cohort-dir '" + d.string() + "' --age 60 --sex F --patient-id b").status, 0);
  const auto after = files_of(d);
  EXPECT_EQ(after.at("041s_inputs.csv"), before.at("041s_inputs.csv"));
  EXPECT_EQ(after.at("patients.csv").rfind(before.at("patients.csv"), 0), 0u);  // the old rows, then the new one
  EXPECT_EQ(after.size(), 6u);
}

TEST(SafeImport, UciRefusesForeignFilesAndItsInputAndAFailureKeepsThePreviousImport) {
  const fs::path d = path("import_uci");
  fs::remove_all(d);
  fs::create_directories(d);
  put((d / "patients.csv").string(), "a list of my patients\n");
  expect_input_error("import uci-heart '" + kCleveland + "' --out '" + d.string() + "'",
                     {"patients.csv", "exists and is not a cvsid import output of this kind", "--force"});
  EXPECT_EQ(files_of(d).size(), 1u);  // nothing written
  ASSERT_EQ(cvsid("import uci-heart '" + kCleveland + "' --out '" + d.string() + "' --force").status, 0);
  const auto imported = files_of(d);
  EXPECT_EQ(imported.size(), 2u + 2u * 282u);  // manifest, report, inputs + measurements of 282 patients
  // The input may not be an output, even with --force.
  fs::copy_file(kCleveland, d / "import_report.csv", fs::copy_options::overwrite_existing);
  const auto with_input = files_of(d);
  expect_input_error("import uci-heart '" + (d / "import_report.csv").string() + "' --out '" + d.string() + "' --force",
                     {"is also an input of this run"});
  EXPECT_EQ(files_of(d), with_input);
  // A file with no importable record: only the report (its reasons) changes; the previous
  // manifest and patient files stay, and no temporary file is left.
  const std::string bad = path("uci_bad.data");
  std::string record = "1";  // id 1, then 74 attributes all missing (-9), then the end marker
  for (int k = 0; k < 74; ++k) record += " -9";
  put(bad, record + " name\n");
  const CliRun r = cvsid("import uci-heart '" + bad + "' --out '" + d.string() + "' --force");
  EXPECT_EQ(r.status, 2) << r.err;
  const auto after = files_of(d);
  EXPECT_EQ(after.size(), with_input.size());
  for (const auto& [name, bytes] : with_input) {
    if (name != "import_report.csv") {
      EXPECT_EQ(after.at(name), bytes) << name;
    }
  }
  EXPECT_NE(after.at("import_report.csv").find("skipped"), std::string::npos);
}

TEST(SafeOutput, SymlinkIsFollowedAndKept) {
  const std::string real = previous_simulation("real.h5");
  const std::string link = path("link.h5");
  fs::remove(link);
  fs::create_symlink(real, link);
  ASSERT_EQ(cvsid("simulate --model open-loop --beats 4 --record-beats 1 --out '" + link + "'").status, 0);
  EXPECT_TRUE(fs::is_symlink(link));
  EXPECT_NE(File::open(real, Mode::ReadOnly).read_root_info().command_line.find("--beats 4"), std::string::npos);
  expect_no_leftovers(real);
  // A directory or a FIFO as --out is refused before anything is written.
  fs::create_directories(path("a_directory"));
  expect_input_error("simulate --model open-loop --beats 2 --out '" + path("a_directory") + "'", {"is a directory"});
  const std::string fifo = path("out_fifo");
  fs::remove(fifo);
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  expect_input_error("simulate --model open-loop --beats 2 --out '" + fifo + "' --force", {"is a FIFO"});
}

TEST(SafeOutput, ApiCommitRenamesAndAbandonRemovesTheTemporary) {
  const std::string out = path("api.h5");
  fs::remove(out);
  {
    Output o({out, "/simulation", {}, false});
    File f = o.create({"test", "api", "", {}});
    f.write_doubles("/simulation/x", {1, 2, 3});
    EXPECT_TRUE(fs::exists(out + ".tmp"));
    EXPECT_FALSE(fs::exists(out));  // nothing at the target before commit
    o.commit(f);
  }
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_doubles("/simulation/x").data, (std::vector<double>{1, 2, 3}));
  const std::string before = slurp(out);
  {
    Output o({out, "/simulation", {}, false});
    File f = o.create({"test", "api", "", {}});
    f.write_doubles("/simulation/x", {4});
  }  // abandoned (an exception would do the same)
  EXPECT_EQ(slurp(out), before);
  expect_no_leftovers(out);
  // Incremental: <out>.part is kept for --resume and becomes <out> on commit.
  {
    Output o({out, "/simulation", {}, false, cvsid::results::OutputSpec::Kind::Incremental});
    File f = o.create({"test", "api", "", {}});
    f.write_doubles("/simulation/x", {5});
  }
  EXPECT_TRUE(fs::exists(out + ".part"));
  EXPECT_EQ(slurp(out), before);
  {
    Output o({out, "/simulation", {}, false, cvsid::results::OutputSpec::Kind::Incremental});
    ASSERT_TRUE(o.has_part());
    File f = o.resume();
    EXPECT_EQ(f.read_doubles("/simulation/x").data, (std::vector<double>{5}));
    o.commit(f);
  }
  EXPECT_FALSE(fs::exists(out + ".part"));
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_doubles("/simulation/x").data, (std::vector<double>{5}));
}

TEST(SafeOutput, StudyWritesPartAndRenamesOnCompletion) {
  const std::string toml = path("part.toml");
  put(toml, "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\n[design]\ntype = \"lhs\"\nN = 3\n"
            "[[outputs]]\nkind = \"peak_sbp\"\n");
  const std::string out = path("part_study.h5");
  fs::remove(out);
  fs::remove(out + ".part");
  const CliRun r = cvsid("study --config '" + toml + "' --out '" + out + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_FALSE(fs::exists(out + ".part"));
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_ints("/study/status").data, (std::vector<std::int64_t>{0, 0, 0}));
  // --resume of a finished study keeps its rows and leaves no .part behind.
  const CliRun r2 = cvsid("study --config '" + toml + "' --out '" + out + "' --resume");
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_NE(r2.err.find("resuming: 3 done"), std::string::npos) << r2.err;
  EXPECT_FALSE(fs::exists(out + ".part"));
  expect_no_leftovers(out);
}

// ---- 2. write failures ------------------------------------------------------------------------

TEST(WriteFailure, FileSizeLimitIsACleanExit3AndThePreviousFileSurvives) {
  const std::string out = previous_simulation("full_disk.h5");
  const std::string before = slurp(out);
  // `ulimit -f 200` (blocks of 1 KiB, dash): the whole-run window of 40 beats at 1 ms is ~4 MB.
  // cvsid ignores SIGXFSZ, so the write fails with EFBIG instead of killing the process.
  const CliRun r = cvsid("simulate --model open-loop --beats 40 --record-beats 0 --out '" + out + "'", "ulimit -f 200;");
  EXPECT_EQ(r.signal, 0) << "killed by signal " << r.signal;
  expect_one_line(r, 3, "cvsid: library error: ", {out}, "ulimit -f 200");
  EXPECT_EQ(slurp(out), before) << "the previous results were damaged";
  expect_no_leftovers(out);
  // A new --out under the same limit: nothing is left behind at all.
  const std::string fresh = path("full_disk_new.h5");
  fs::remove(fresh);
  const CliRun r2 = cvsid("simulate --model open-loop --beats 40 --record-beats 0 --out '" + fresh + "'", "ulimit -f 200;");
  expect_one_line(r2, 3, "cvsid: library error: ", {fresh}, "ulimit -f 200, new file");
  EXPECT_FALSE(fs::exists(fresh));
  expect_no_leftovers(fresh);
}

// ---- 3. limits before work --------------------------------------------------------------------

TEST(Limits, EndlessOrHugeRunsAreRefusedWithTheEstimate) {
  const std::string out = previous_simulation("limits.h5");
  const std::string before = slurp(out);
  const std::string sim = "simulate --model open-loop --out '" + out + "' ";
  expect_input_error(sim + "--duration inf", {"--duration: inf", "finite"});
  expect_input_error(sim + "--beats 2000000000", {"needs about", "GB", "2000000000 beats", "--max-output = 4 GB"});
  expect_input_error(sim + "--beats 40 --record-beats 0 --sample-every 1e-12", {"needs about", "--max-output"});
  expect_input_error(sim + "--beats 40 --max-output 0.001 --record-beats 0", {"needs about", "--max-output = 1 MB"});
  expect_input_error("simulate --model closed-loop --protocol rest --reading-every 1e-15 --out '" + out + "'",
                     {"needs about", "readings"});
  const std::string bp = path("bp_readings.csv");
  put(bp, "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n10,125,82\n");
  expect_input_error("baroreflex --bp '" + bp + "' --sample-every 1e-320 --out '" + out + "'", {"needs about", "samples"});
  const std::string ref = path("p_ref.csv");
  put(ref, "time_s,p_ref_mmHg\n0,95\n10,95\n");
  expect_input_error("simulate --model controller --inputs '" + ref + "' --sample-every 1e-300 --out '" + out + "'",
                     {"needs about", "samples"});
  EXPECT_EQ(slurp(out), before);
  // A study design beyond --max-output: refused before the design is allocated.
  const std::string toml = path("huge_lhs.toml");
  put(toml, "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\nR_Sar = [1e8, 2e8]\n[design]\ntype = \"lhs\"\n"
            "N = 100000000\n[[outputs]]\nkind = \"peak_sbp\"\n");
  const auto t0 = std::chrono::steady_clock::now();
  expect_input_error("study --config '" + toml + "' --out '" + path("huge.h5") + "'", {"needs about", "100000000 samples"});
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(20)) << "the estimate came after the work";
}

TEST(Limits, InputsThatAreNotRegularFilesAreRefusedBeforeReading) {
  const std::string out = path("inputs_limits.h5");
  const auto t0 = std::chrono::steady_clock::now();
  expect_input_error("simulate --model closed-loop --inputs /dev/zero --out '" + out + "'",
                     {"/dev/zero", "not a regular file"});
  const std::string fifo = path("in_fifo.csv");
  fs::remove(fifo);
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  expect_input_error("simulate --model closed-loop --inputs '" + fifo + "' --out '" + out + "'", {"not a regular file"});
  expect_input_error("study --config '" + fifo + "' --out '" + out + "'", {"not a regular file"});
  expect_input_error("plot '" + fifo + "' --out '" + path("fifo_png") + "'", {"not a regular file"});
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(20)) << "a FIFO was read";
  // Above the size limit (1 GiB): a sparse file costs no disk.
  const std::string big = path("sparse_big.csv");
  {
    std::ofstream f(big, std::ios::binary);
    f.seekp((std::streamoff{1} << 30) + 10);
    f.put('\n');
  }
  expect_input_error("simulate --model closed-loop --inputs '" + big + "' --out '" + out + "'",
                     {big, "above the input size limit of 1073741824 bytes"});
  fs::remove(big);
}

// ---- 4. plausibility --------------------------------------------------------------------------

TEST(Plausibility, TolerancesAndParameterRelations) {
  const std::string sim = "simulate --model open-loop --beats 2 --out '" + path("plaus.h5") + "' ";
  expect_input_error(sim + "--atol inf", {"atol=inf", "finite"});
  expect_input_error(sim + "--rtol 0.5", {"rtol=0.5", "(0, 0.1]"});
  expect_input_error(sim + "--rtol 0.5 --integrator batch", {"rtol=0.5", "0.1]"});
  expect_input_error(sim + "--set Tsys=5", {"Tsys=5 must be < T=0.75", "systole is part of the beat"});
  expect_input_error(sim + "--set Pd_lv=130", {"Pd_lv=130 must be < Ps_lv=120"});
  const std::string rows = path("tsys_rows.csv");
  put(rows, "instance_id,Tsys\nok,0.3\nbad,0.9\n");
  expect_input_error("simulate --model open-loop --beats 2 --batch '" + rows + "' --out '" + path("plaus_b.h5") + "'",
                     {rows + ":3", "Tsys=0.9 must be < T=0.75"});
}

TEST(Plausibility, OptionsThatDoNotApplyAndInputsThatDoNotCover) {
  const std::string out = path("apply.h5");
  const std::string csv = path("apply_inputs.csv");
  put(csv, kInputsCsv);
  expect_input_error("simulate --model open-loop --inputs '" + csv + "' --out '" + out + "'",
                     {"--inputs", "does not apply to --model open-loop"});
  expect_input_error("simulate --model open-loop --protocol rest --out '" + out + "'", {"--protocol", "open-loop"});
  expect_input_error("simulate --model closed-loop --protocol rest --valves pressure --out '" + out + "'",
                     {"--valves", "does not apply to --model closed-loop"});
  expect_input_error("simulate --model closed-loop --protocol rest --record-beats 2 --out '" + out + "'",
                     {"--record-beats", "closed-loop"});
  expect_input_error("simulate --model open-loop --max-beats 5 --out '" + out + "'", {"--max-beats", "--until-steady"});
  const std::string late = path("late_inputs.csv");
  put(late, "time_s,hr_bpm,workload\n100,70,0\n130,70,0\n");
  expect_input_error("simulate --model closed-loop --inputs '" + late + "' --out '" + out + "'",
                     {late, "inputs start at 100", "must start at 0 s"});
  expect_input_error("simulate --model closed-loop --inputs '" + csv + "' --duration 40 --out '" + out + "'",
                     {"--duration=40", "beyond the end of the inputs", "30"});
  // Model C: the reference must cover the run as model D's inputs do; a one-sample reference is
  // the documented constant set-point (docs/model.md "Model C").
  const std::string ref = path("apply_ref.csv"), one = path("apply_ref_one.csv");
  put(ref, "time_s,p_ref_mmHg\n10,100\n40,110\n");
  put(one, "time_s,p_ref_mmHg\n0,100\n");
  expect_input_error("simulate --model controller --inputs '" + ref + "' --duration 31 --out '" + out + "'",
                     {"--duration=31", "beyond the end of the reference", ref, "spans 30 s"});
  expect_input_error("simulate --model controller --inputs '" + one + "' --out '" + out + "'",
                     {one, "single reference sample", "give --duration"});
  EXPECT_EQ(cvsid("simulate --model controller --inputs '" + ref + "' --duration 30 --out '" + out + "'").status, 0);
  EXPECT_EQ(cvsid("simulate --model controller --inputs '" + one + "' --duration 5 --out '" + out + "'").status, 0);
}

// K_Sao = 1e14 (within the parameter rule, 1e6 x the default) drives the aortic pressure far outside the band: both integrators end the
// instance with status 6 (implausible state), the other instance is fine; with every instance
// failing the run exits 2 and still writes the statuses.
TEST(Plausibility, ImplausiblePressureFailsTheInstanceInBothIntegrators) {
  const std::string rows = path("k_sao_rows.csv");
  put(rows, "instance_id,K_Sao\nnormal,4.44e8\nhuge,1e14\n");
  for (const std::string integ : {"batch", "cvodes"}) {
    const std::string out = path("implausible_" + integ + ".h5");
    const CliRun r = cvsid("simulate --model open-loop --beats 3 --integrator " + integ + " --batch '" + rows + "' --out '" +
                        out + "'");
    ASSERT_EQ(r.status, 0) << integ << ": " << r.err;
    const File f = File::open(out, Mode::ReadOnly);
    EXPECT_EQ(f.read_ints("/batch/status").data, (std::vector<std::int64_t>{0, 6})) << integ;
    const auto msg = f.read_strings("/batch/message");
    EXPECT_NE(msg[1].find("implausible state: pressure of V_ao"), std::string::npos) << integ << ": " << msg[1];
    const auto sbp = f.read_doubles("/batch/observables/sbp_ao");  // (N, R): one reading per beat
    ASSERT_EQ(sbp.dims, (std::vector<std::size_t>{2, 3})) << integ;
    EXPECT_GT(sbp.data[2], 100.0) << integ;  // the normal instance's third beat: model A's defaults give ~120 mmHg
    EXPECT_LT(sbp.data[2], 140.0) << integ;
  }
  const std::string all_bad = path("all_bad_rows.csv");
  put(all_bad, "instance_id,K_Sao\nx,1e14\ny,2e14\n");
  const std::string out = path("all_bad.h5");
  expect_final_error("simulate --model open-loop --beats 3 --batch '" + all_bad + "' --out '" + out + "'",
                     {"all 2 instances failed", "implausible state"});
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_ints("/batch/status").data, (std::vector<std::int64_t>{6, 6}));
  // One instance: CVODES (the default) reports it as a failed simulation.
  expect_final_error("simulate --model open-loop --beats 3 --set K_Sao=1e14 --out '" + path("one_bad.h5") + "'",
                     {"simulation failed", "implausible state"});
}

TEST(Plausibility, StudyWhoseEverySampleFailsExitsNonZero) {
  const std::string toml = path("all_invalid.toml");
  put(toml, "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nTsys = [0.8, 0.9]\n[design]\ntype = \"lhs\"\nN = 4\n"
            "[[outputs]]\nkind = \"peak_sbp\"\n");
  const std::string out = path("all_invalid.h5");
  fs::remove(out);
  expect_final_error("study --config '" + toml + "' --out '" + out + "'", {"all 4 samples failed"});
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_ints("/study/status").data, (std::vector<std::int64_t>{5, 5, 5, 5}));
}

TEST(Plot, UnknownSchemaVersionAndScriptExitCode) {
  const std::string f = previous_simulation("plot_v99.h5");
  {
    File w = File::open(f, Mode::ReadWrite);
    w.write_attr_int("/", "schema_version", 99);
    w.close();
  }
  expect_input_error("plot '" + f + "' --out '" + path("plot_v99") + "'", {"schema_version 99 is not supported"});
  const std::string good = previous_simulation("plot_ok.h5");
  const std::string script = path("exit7.py");
  put(script, "import sys\nsys.exit(7)\n");
  const CliRun r = cvsid("plot '" + good + "' --out '" + path("plot_ok") + "'", "export CVSID_PLOT_SCRIPT='" + script + "';");
  expect_one_line(r, 2, "cvsid: error: ", {"plot.py exited with code 7"}, "plot exit code");
}

}  // namespace
