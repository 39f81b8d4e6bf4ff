// No silent wrong answer from a number, no half-done exit: the probes of docs/limits.md
// ("Integrator options", "Resources", "Inputs and options", "Outputs", "Signals") for numeric
// options, options that do not apply, output names, signals, messages and the installed package,
// through the executable (CVSID_EXE). A refused value ends in exit 2 with one line
// "cvsid: error: ..." naming the option, the value and the rule. Outputs go to
// <build>/test_out/reliability_values/.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "results/h5file.hpp"
#include "test_util.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
using cvsid::results::File;
using cvsid::results::Mode;
using test_util::CliRun;

fs::path dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/reliability_values";
  fs::create_directories(d);
  return d;
}
std::string path(const std::string& name) { return (dir() / name).string(); }
void put(const std::string& p, const std::string& text) { std::ofstream(p, std::ios::binary) << text; }
CliRun cvsid(const std::string& args, const std::string& prefix = "") { return test_util::run_cvsid(args, dir(), prefix); }

// Exit 2 and one line "cvsid: error: ..." holding every part.
void expect_refused(const CliRun& r, std::initializer_list<std::string> parts, const std::string& what) {
  EXPECT_EQ(r.status, 2) << what << "\n" << r.err;
  EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << what << ": " << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << what << ": not one line: " << r.err;
  for (const auto& p : parts) EXPECT_NE(r.err.find(p), std::string::npos) << what << ": '" << r.err << "' lacks '" << p << "'";
}
void expect_refused(const std::string& args, std::initializer_list<std::string> parts) { expect_refused(cvsid(args), parts, args); }
// Refused by the command-line parser itself (CVSID_PARSE_ONLY=1 runs no subcommand: a value that
// passes the parser exits 0 there).
void expect_refused_at_parse(const std::string& args, std::initializer_list<std::string> parts) {
  expect_refused(cvsid(args, "CVSID_PARSE_ONLY=1"), parts, args);
}
// The last stderr line of a run that printed progress first.
std::string last_line(const std::string& err) {
  const std::size_t end = err.size() && err.back() == '\n' ? err.size() - 1 : err.size();
  const std::size_t start = err.rfind('\n', end ? end - 1 : 0);
  return err.substr(start == std::string::npos ? 0 : start + 1, end - (start == std::string::npos ? 0 : start + 1));
}

const std::string kSynth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";

// A manifest in its own folder with the given rows ("" = patient P00100 of the bundled set,
// its files copied beside the manifest), e.g. extra columns for sigma_mmHg.
std::string cohort(const std::string& name, const std::string& header_extra, const std::vector<std::string>& rows) {
  const fs::path d = dir() / name;
  fs::create_directories(d);
  for (const char* f : {"P00100_inputs.csv", "P00100_beat.csv"})
    fs::copy_file(kSynth + f, d / f, fs::copy_options::overwrite_existing);
  std::string text = "patient_id,age,sex,inputs,measurements,site" + header_extra + "\n";
  for (const auto& r : rows) text += r + "\n";
  put((d / "patients.csv").string(), text);
  return (d / "patients.csv").string();
}
const std::string kRow = "P00100,48,M,P00100_inputs.csv,P00100_beat.csv,ao";
const std::string kFitShort = " --model closed-loop --free K2 --until 10 --max-iterations 1";

// ---- numbers: non-finite or absurd values are refused where they are parsed ---------------

TEST(NumericOptions, NonFiniteValuesAreRefusedByTheParserNamingOptionValueAndRule) {
  const std::string out = " --out '" + path("never.h5") + "'";
  // fit: --sigma inf reported "converged" at the start with cost 0; --rtol/--atol nan became the
  // default silently (the same keys in fit.toml are refused).
  const std::string fit = "fit --cohort x.csv --model closed-loop --free K2" + out;
  expect_refused_at_parse(fit + " --sigma inf", {"--sigma", "inf", "450"});
  expect_refused_at_parse(fit + " --sigma 1e308", {"--sigma", "1e308", "(0, 450] mmHg"});
  expect_refused_at_parse(fit + " --rtol nan", {"--rtol", "nan", "finite"});
  expect_refused_at_parse(fit + " --atol nan", {"--atol", "nan", "finite"});
  // simulate --sample-every inf wrote time_s = [nan]; baroreflex printed "Emax -nan--nan".
  expect_refused_at_parse("simulate --model open-loop --sample-every inf" + out, {"--sample-every", "inf", "finite and > 0 s"});
  expect_refused_at_parse("baroreflex --bp x.csv --sample-every inf" + out, {"--sample-every", "inf", "finite and > 0 s"});
  expect_refused_at_parse("simulate --model closed-loop --protocol rest --reading-every inf" + out, {"--reading-every", "inf"});
  expect_refused_at_parse("simulate --model open-loop --duration nan" + out, {"--duration", "nan"});
}

TEST(NumericOptions, SigmaHasOneRuleInFlagsConfigAndManifest) {
  // A manifest's sigma_mmHg = 1e308 weighted every residual to 0: "converged" at the start.
  const std::string m = cohort("sigma_manifest", ",sigma_mmHg", {kRow + ",1e308"});
  expect_refused("fit --cohort '" + m + "'" + kFitShort + " --out '" + path("sigma.h5") + "'",
                 {"sigma_mmHg=1e308", "(0, 450] mmHg"});
  // fit.toml: the same rule as --sigma.
  const std::string toml = path("sigma.toml");
  put(toml, "sigma = 1e308\n");
  expect_refused("fit --config '" + toml + "' --cohort '" + cohort("sigma_toml", "", {kRow}) + "'" + kFitShort + " --out '" +
                     path("sigma.h5") + "'",
                 {toml + ":1: sigma: 1e+308", "(0, 450] mmHg"});
  EXPECT_FALSE(fs::exists(path("sigma.h5")));
}

TEST(NumericOptions, SteadyToleranceReadingsAndTuneGridFollowTheirRules) {
  const std::string out = " --out '" + path("rules.h5") + "'";
  // --until-steady inf declared a steady state after 5 beats.
  expect_refused("simulate --model open-loop --until-steady inf --max-beats 20" + out, {"--until-steady=inf", "(0, 450]"});
  // --reading-every above the run's length gave per-beat readings without a word.
  expect_refused("simulate --model closed-loop --protocol rest --duration 10 --reading-every 20" + out,
                 {"--reading-every=20", "at most the run's length (10 s)"});
  // tune: sample_every_s = 1e-300 reported "all constraints met" with NaN metrics.
  const std::string toml = path("tune_tiny_dt.toml");
  put(toml, "[reference]\nfile = \"" + std::string(CVSID_SOURCE_DIR) + "/data/sets/thesis/tmt.csv\"\n[simulation]\n"
            "sample_every_s = 1e-300\n[grid]\nalpha = [5, 10]\n");
  expect_refused("tune --config '" + toml + "'" + out, {"simulation.sample_every_s = 1e-300", "needs about"});
  EXPECT_FALSE(fs::exists(path("rules.h5")));
}

TEST(NumericOptions, MaxOutputAndDurationMessagesAreHumanSized) {
  const std::string out = " --out '" + path("size.h5") + "'";
  for (const std::string v : {"inf", "0", "-1", "abc"}) {
    for (const std::string cmd : {"simulate --model open-loop", "baroreflex --bp x.csv", "study --config x.toml"}) {
      const CliRun r = cvsid(cmd + " --max-output " + v + out, "CVSID_PARSE_ONLY=1");
      expect_refused(r, {"--max-output", v}, cmd + " --max-output " + v);
      EXPECT_LT(r.err.size(), 200u) << r.err;  // once the largest double in 300 digits
    }
  }
  // --duration 1e308 said "about inf GB (-9223372036854775808 beats)".
  const CliRun r = cvsid("simulate --model open-loop --duration 1e308" + out);
  expect_refused(r, {"--out", "needs about", "beats"}, "--duration 1e308");
  EXPECT_EQ(r.err.find("-9223372036854775808"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("inf GB"), std::string::npos) << r.err;
  // A small limit reads as MB, not as "0.001 GB".
  expect_refused("simulate --model open-loop --beats 40 --record-beats 0 --sample-every 1e-5 --max-output 0.001" + out,
                 {"above --max-output = 1 MB"});
}

TEST(NumericOptions, BoundsNameTheOptionAndTheRule) {
  const std::string m = cohort("bounds", "", {kRow});
  expect_refused("fit --cohort '" + m + "'" + kFitShort + " --bounds K2=1:0.1 --out '" + path("bounds.h5") + "'",
                 {"--bounds K2=1:0.1", "0 < LOW < HIGH"});
  const std::string toml = path("bounds.toml");
  put(toml, "[bounds]\nK2 = [1, 0.1]\n");
  expect_refused("fit --config '" + toml + "' --cohort '" + m + "'" + kFitShort + " --out '" + path("bounds.h5") + "'",
                 {toml + ":2: bounds.K2", "0 < LOW < HIGH"});
}

TEST(NumericOptions, ImplausibleParametersAreRefusedByEveryCommand) {
  // The closed-loop fit kernel ran K_Sao = 1e300 to "results" (CVODES and RODAS4 stop at t = 0);
  // model B turned D0 = 1e300 into an Emax of 1e303 mmHg/ml. The rule: at most 1e6 x the default.
  const std::string out = " --out '" + path("implausible.h5") + "'";
  expect_refused("simulate --model closed-loop --protocol rest --duration 5 --set K_Sao=1e300" + out,
                 {"K_Sao=1e+300", "at most 1e+06 x its default"});
  const std::string bp = path("bp.csv");
  put(bp, "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n10,125,82\n20,120,80\n");
  expect_refused("baroreflex --bp '" + bp + "' --set D0=1e300" + out, {"D0=1e+300", "at most 1e+06 x its default 1.24"});
  const std::string rows = path("rows_1e300.csv");
  put(rows, "instance_id,K_Sao\na,4.44e8\nb,1e300\n");
  expect_refused("simulate --model closed-loop --protocol rest --duration 5 --batch '" + rows + "'" + out,
                 {rows + ":3:2", "K_Sao=1e+300", "at most"});
  EXPECT_FALSE(fs::exists(path("implausible.h5")));
}

// ---- options that do not apply, output names, subcommands ----------------------------------

TEST(Options, PopulationOptionsWithoutPopulationAreErrors) {
  const std::string m = cohort("no_population", "", {kRow});
  for (const std::string opt : {"--random K2", "--fixed k_w", "--covariates 'K2: age'", "--candidates 'K2; K2,k_w'"}) {
    const std::string flag = opt.substr(0, opt.find(' '));
    expect_refused("fit --cohort '" + m + "'" + kFitShort + " " + opt + " --out '" + path("no_pop.h5") + "'",
                   {flag + ": needs --population"});
  }
  // The population fit's shape and diagnostics options likewise.
  for (const std::string opt : {"--omega full", "--laplace-check", "--vpc 10", "--bootstrap 5"})
    expect_refused("fit --cohort '" + m + "'" + kFitShort + " " + opt + " --out '" + path("no_pop.h5") + "'",
                   {"--population"});
  EXPECT_FALSE(fs::exists(path("no_pop.h5")));
}

TEST(Options, EmptyOutIsRefusedBeforeTheRun) {
  const fs::path work = dir() / "empty_out";
  fs::create_directories(work);
  const std::string toml = (work / "s.toml").string();
  put(toml, "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\n[design]\ntype = \"lhs\"\nN = 2\n"
            "[[outputs]]\nkind = \"peak_sbp\"\n");
  const std::string cd = "cd '" + work.string() + "' &&";
  expect_refused(cvsid("simulate --model open-loop --beats 2 --out ''", cd), {"--out \"\": must name a file"}, "simulate");
  expect_refused(cvsid("study --config s.toml --out ''", cd), {"--out \"\": must name a file"}, "study");
  put((work / "bp.csv").string(), "time_s,sbp_mmHg,dbp_mmHg\n0,120,80\n10,125,82\n");
  expect_refused(cvsid("baroreflex --bp bp.csv --out ''", cd), {"--out \"\": must name a file"}, "baroreflex");
  for (const char* left : {".part", ".tmp", ".lock"}) EXPECT_FALSE(fs::exists(work / left)) << left;
}

TEST(Options, AMistypedSubcommandIsNamed) {
  const CliRun r = cvsid("simulat --model open-loop --out x.h5");
  expect_refused(r, {"simulat", "simulate"}, "simulat");
  EXPECT_EQ(r.err.find("A subcommand is required"), std::string::npos) << r.err;
}

// ---- a full disk: exit 3, nothing empty left behind -----------------------------------------

// `ulimit -f 1` (1 KiB: room for the one stderr line, not for a results file) makes the writes
// fail with EFBIG, as a full disk fails with ENOSPC (cvsid ignores SIGXFSZ). The study used to
// exit 2 and leave a 0-byte OUT.part, the UCI import exit 2.
TEST(Outputs, AFailedWriteIsExit3AndLeavesNoEmptyFile) {
  const fs::path work = dir() / "full_disk";
  fs::remove_all(work);
  fs::create_directories(work);
  const std::string toml = (work / "s.toml").string();
  put(toml, "model = \"open-loop\"\n[protocol]\nduration_s = 3\n[parameters]\nK_Sao = [4e8, 5e8]\n[design]\ntype = \"lhs\"\nN = 2\n"
            "[[outputs]]\nkind = \"peak_sbp\"\n");
  const std::string study = (work / "s.h5").string();
  const CliRun s = cvsid("study --config '" + toml + "' --out '" + study + "'", "ulimit -f 1;");
  EXPECT_EQ(s.status, 3) << s.err;
  EXPECT_NE(last_line(s.err).find("cvsid: library error: " + study + ".part"), std::string::npos) << s.err;
  EXPECT_FALSE(fs::exists(study + ".part"));
  const fs::path uci = work / "uci";
  const CliRun u = cvsid("import uci-heart '" + std::string(CVSID_SOURCE_DIR) + "/data/sets/uci_heart/cleveland.data' --out '" +
                             uci.string() + "'",
                         "ulimit -f 1;");
  EXPECT_EQ(u.status, 3) << u.err;
  EXPECT_NE(last_line(u.err).find("write error"), std::string::npos) << u.err;
  if (fs::exists(uci)) {
    for (const auto& e : fs::directory_iterator(uci))
      EXPECT_FALSE(e.is_regular_file() && fs::file_size(e.path()) == 0) << "empty file left: " << e.path();
  }
}

// ---- manifests: files outside the folder, contents never echoed, all patients failing -------

TEST(Manifest, FilesOutsideTheFolderNeedTheOptInAndAreNeverQuoted) {
  std::ifstream passwd("/etc/passwd");
  std::string secret;
  std::getline(passwd, secret);
  ASSERT_FALSE(secret.empty());
  const std::string m = cohort("outside", "", {"P1,48,M,P00100_inputs.csv,../../../../../../../../etc/passwd,ao"});
  const std::string out = path("outside.h5");
  fs::remove(out);
  expect_refused("fit --cohort '" + m + "'" + kFitShort + " --out '" + out + "'",
                 {m + ":2: measurements=", "outside the manifest's folder", "--allow-outside-files"});
  EXPECT_FALSE(fs::exists(out));
  // With the opt-in the file is read, fails as measurements, and neither stderr nor the output
  // file quotes it.
  const CliRun r = cvsid("fit --cohort '" + m + "' --allow-outside-files" + kFitShort + " --out '" + out + "'");
  EXPECT_EQ(r.status, 2) << r.err;  // the only patient failed
  EXPECT_EQ(r.err.find(secret), std::string::npos) << r.err;
  ASSERT_TRUE(fs::exists(out)) << r.err;
  EXPECT_EQ(test_util::slurp(out).find(secret), std::string::npos) << "the results file holds /etc/passwd's first line";
}

TEST(Manifest, ACohortFitInWhichEveryPatientFailsExitsNonZero) {
  const std::string m = cohort("all_fail", "", {"P1,48,M,P00100_inputs.csv,missing.csv,ao", "P2,50,F,missing.csv,P00100_beat.csv,ao"});
  const std::string out = path("all_fail.h5");
  fs::remove(out);
  const CliRun r = cvsid("fit --cohort '" + m + "'" + kFitShort + " --out '" + out + "'");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_NE(last_line(r.err).find("cvsid: error: all 2 patients failed"), std::string::npos) << r.err;
  // The statuses are still written (as for a batch or a study).
  EXPECT_EQ(File::open(out, Mode::ReadOnly).read_ints("/fit/status").data.size(), 2u);
}

// ---- signals: nothing half-written, a resume hint where work was committed ------------------

struct Background {
  pid_t pid = -1;
  std::string err_path;
};
// cvsid <args...> as a child process, stderr to a file.
Background start(const std::vector<std::string>& args, const std::string& name) {
  Background b;
  b.err_path = path(name + "_stderr.txt");
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, b.err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<std::string> all{CVSID_EXE};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  EXPECT_EQ(posix_spawn(&b.pid, CVSID_EXE, &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  return b;
}
// Waits (at most 120 s) until `file` exists, then `delay` longer.
bool appears(const std::string& file, std::chrono::milliseconds delay = std::chrono::milliseconds(0)) {
  const auto t0 = std::chrono::steady_clock::now();
  while (!fs::exists(file)) {
    if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(120)) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::this_thread::sleep_for(delay);
  return true;
}
// Sends sig and returns the exit status (-signal if the child died by a signal).
int stop(const Background& b, int sig) {
  kill(b.pid, sig);
  int w = 0;
  waitpid(b.pid, &w, 0);
  return WIFEXITED(w) ? WEXITSTATUS(w) : -WTERMSIG(w);
}

TEST(Signals, SimulateLeavesNeitherTemporaryNorLock) {
  for (int sig : {SIGINT, SIGTERM}) {
    const std::string out = path("sig_simulate_" + std::to_string(sig) + ".h5");
    fs::remove(out);
    const Background b = start({"simulate", "--model", "closed-loop", "--protocol", "bruce", "--integrator", "cvodes",
                                "--out", out}, "sig_simulate");
    ASSERT_TRUE(appears(out + ".tmp", std::chrono::milliseconds(200)));
    EXPECT_EQ(stop(b, sig), 128 + sig) << test_util::slurp(b.err_path);
    EXPECT_FALSE(fs::exists(out + ".tmp")) << sig;
    EXPECT_FALSE(fs::exists(out + ".lock")) << sig;
    EXPECT_FALSE(fs::exists(out)) << sig;
    EXPECT_NE(test_util::slurp(b.err_path).find("interrupted by signal " + std::to_string(sig)), std::string::npos);
  }
}

// Starts cvsid `args` (which write `out`.part), sends `sig` once the .part exists: exit 128 + sig,
// the .part kept for --resume, the lock gone, and stderr names the signal and the --resume command.
void expect_resume_hint(int sig, const std::vector<std::string>& args, const std::string& out, const std::string& name) {
  fs::remove(out);
  fs::remove(out + ".part");
  const Background b = start(args, name);
  ASSERT_TRUE(appears(out + ".part", std::chrono::milliseconds(300))) << name;
  EXPECT_EQ(stop(b, sig), 128 + sig) << name << ": " << test_util::slurp(b.err_path);
  const std::string err = test_util::slurp(b.err_path);
  EXPECT_NE(err.find("interrupted by signal " + std::to_string(sig)), std::string::npos) << name << ": " << err;
  EXPECT_NE(err.find("--resume"), std::string::npos) << name << ": " << err;
  EXPECT_TRUE(fs::exists(out + ".part")) << name;
  EXPECT_FALSE(fs::exists(out + ".lock")) << name;
}

TEST(Signals, CohortFitReleasesItsLockAndKeepsThePart) {
  const std::string out = path("sig_fit.h5");
  expect_resume_hint(SIGTERM, {"fit", "--cohort", kSynth + "patients.csv", "--model", "closed-loop", "--free", "K2,T1,T2", "--out", out},
                     out, "cohort fit");
}

TEST(Signals, StudyAndPopulationFitSayHowToResume) {
  const std::string toml = path("sig_study.toml");
  put(toml, "model = \"closed-loop\"\n[protocol]\nbuiltin = \"bruce\"\n[parameters]\nK2 = [0.3, 0.6]\n[design]\ntype = \"lhs\"\n"
            "N = 200\n[[outputs]]\nkind = \"sbp\"\nat = \"stage_ends\"\n");
  const std::string study = path("sig_study.h5"), pop = path("sig_population.h5");
  expect_resume_hint(SIGINT, {"study", "--config", toml, "--out", study}, study, "study");
  expect_resume_hint(SIGTERM, {"fit", "--population", "--cohort", kSynth + "patients.csv", "--random", "K2", "--out", pop}, pop,
                     "population fit");
}

// ---- bookkeeping: a resumed population fit counts the whole run's simulations --------------

TEST(Bookkeeping, PopulationResumeCountsTheWholeRunsSimulations) {
  // A complete fit, then the same file cut back to its first checkpoint (what a kill after the
  // first outer iteration leaves) and resumed: the resumed file counts at least the simulations
  // of the uninterrupted run (it redoes the work after the checkpoint), not only its own part.
  const std::string out = path("pop_full.h5"), cut = path("pop_cut.h5");
  for (const auto& f : {out, cut, cut + ".part"}) fs::remove(f);
  const std::string args = " --population --cohort '" + kSynth + "patients.csv' --until 20 --random K2";
  const CliRun full = cvsid("fit" + args + " --out '" + out + "'");
  ASSERT_EQ(full.status, 0) << full.err;
  const std::int64_t n_full = File::open(out, Mode::ReadOnly).read_attr_int("/population", "n_simulations");
  fs::copy_file(out, cut + ".part");
  // h5py (Debian's python3): drop /population and every checkpoint after the first.
  const std::string py = path("cut.py");
  put(py, "import sys, h5py\nf = h5py.File(sys.argv[1], 'r+')\ndel f['population']\ng = f['population_progress/candidate_0']\n"
          "names = sorted(g)\nassert len(names) > 1, names\nfor n in names[1:]:\n    del g[n]\nf.close()\n");
  ASSERT_EQ(std::system(("/usr/bin/python3 '" + py + "' '" + cut + ".part'").c_str()), 0);
  const CliRun resumed = cvsid("fit" + args + " --out '" + cut + "' --resume");
  ASSERT_EQ(resumed.status, 0) << resumed.err;
  EXPECT_NE(resumed.err.find("continues from outer iteration 1"), std::string::npos) << resumed.err;
  const std::int64_t n_resumed = File::open(cut, Mode::ReadOnly).read_attr_int("/population", "n_simulations");
  EXPECT_GE(n_resumed, n_full) << "the resumed file counts only the part after the checkpoint";
}

// ---- resources: the physical memory bounds every result, whatever --max-output says --------

TEST(Resources, SimulateIsBoundedByPhysicalMemory) {
  // 1e-9 s samples of a 32 s run: about 8 TB, far above half of any test machine's memory.
  expect_refused("simulate --model open-loop --beats 40 --record-beats 0 --sample-every 1e-9 --max-output 1e9 --out '" +
                     path("huge.h5") + "'",
                 {"needs about", "above half the physical memory"});
  EXPECT_FALSE(fs::exists(path("huge.h5")));
}

}  // namespace
