// `cvsid simulate` run through the executable (CVSID_EXE): every bad-input path exits with
// status 2 and one line "cvsid: error: <message>" naming the field and the rule (cli/main.cpp,
// base/error.hpp); a good run writes /simulation whose beat-wise readings equal the library call
// (core/simulate.hpp) bit for bit. Outputs go to <build>/test_out/cli/.
#include <gtest/gtest.h>
#include <unistd.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "core/models/open_loop.hpp"
#include "core/simulate.hpp"
#include "results/h5file.hpp"

namespace {

namespace fs = std::filesystem;

fs::path out_dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/cli";
  fs::create_directories(d);
  return d;
}

struct Result {
  int status;       // exit status (-1 if the process did not exit normally)
  std::string err;  // everything written to stderr
};

// Runs `cvsid <args>` with stdout/stderr redirected to files in the build tree.
// The capture files are per process and call: ctest runs these tests in parallel processes.
Result cvsid(const std::string& args) {
  static int calls = 0;
  const std::string tag = std::to_string(getpid()) + "_" + std::to_string(++calls);
  const fs::path err = out_dir() / ("stderr_" + tag + ".txt"), out = out_dir() / ("stdout_" + tag + ".txt");
  const std::string cmd = std::string("'") + CVSID_EXE + "' " + args + " >'" + out.string() + "' 2>'" + err.string() + "'";
  const int w = std::system(cmd.c_str());
  std::ifstream f(err);
  std::stringstream ss;
  ss << f.rdbuf();
  return {WIFEXITED(w) ? WEXITSTATUS(w) : -1, ss.str()};
}

std::string h5(const std::string& name) { return (out_dir() / name).string(); }

// Expects exit status 2 and exactly one stderr line "cvsid: error: ..." containing every part.
void expect_input_error(const std::string& args, std::initializer_list<std::string> parts) {
  const Result r = cvsid(args);
  EXPECT_EQ(r.status, 2) << args << "\n" << r.err;
  EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
  for (const auto& p : parts) EXPECT_NE(r.err.find(p), std::string::npos) << "'" << r.err << "' lacks '" << p << "'";
}

const std::string kSim = "simulate --model open-loop --out '" + h5("bad.h5") + "' ";

TEST(Cli, UnknownModelIsNamedAndKnownOnesListed) {
  expect_input_error("simulate --model heart-lung --out '" + h5("bad.h5") + "'",
                     {"--model heart-lung", "unknown model", "(known: ", "open-loop"});
}

TEST(Cli, UnknownParameterIsNamedAndKnownOnesListed) {
  // The list is the whole docs/model.md table of model A, first and last names included.
  expect_input_error(kSim + "--set K_XX=1", {"unknown parameter 'K_XX'", "open-loop", "known: K_Sao,R_Sao,", ",T,Tsys)"});
}

TEST(Cli, NegativeElastanceIsRejected) {
  expect_input_error(kSim + "--set K_Sao=-1", {"K_Sao=-1 must be > 0", "aortic elastance"});
}

TEST(Cli, NonPositiveAndNegativeValuesFollowEachParametersRule) {
  expect_input_error(kSim + "--set R_Sar=0", {"R_Sar=0 must be > 0"});
  expect_input_error(kSim + "--set T=-0.75", {"T=-0.75 must be > 0"});
  expect_input_error(kSim + "--set Pd_lv=-1", {"Pd_lv=-1 must be >= 0"});
}

TEST(Cli, NonNumericAndMalformedSetValues) {
  expect_input_error(kSim + "--set K_Sao=abc", {"K_Sao", "'abc'", "is not a number"});
  expect_input_error(kSim + "--set K_Sao=4e8x", {"'4e8x'", "is not a number"});
  expect_input_error(kSim + "--set K_Sao", {"K_Sao", "expected NAME=VALUE"});
  expect_input_error(kSim + "--set K_Sao=nan", {"K_Sao=nan is not a finite number"});
}

TEST(Cli, ZeroBeatsAndNonPositiveDurations) {
  expect_input_error(kSim + "--beats 0", {"--beats=0", "must be >= 1"});
  expect_input_error(kSim + "--beats -3", {"--beats=-3", "must be >= 1"});
  expect_input_error(kSim + "--duration 0", {"--duration: 0", "must be finite and > 0 s"});
  expect_input_error(kSim + "--until-steady -1", {"--until-steady=-1", "must be a tolerance within (0, 450]"});
  expect_input_error(kSim + "--until-steady x", {"--until-steady=x", "must be a tolerance within (0, 450]"});
}

TEST(Cli, BadTolerancesAndRecording) {
  expect_input_error(kSim + "--rtol 0", {"rtol=0", "must be within (0, 0.1]"});
  expect_input_error(kSim + "--atol -1e-6", {"atol=-1e-06", "must be finite and > 0"});
  expect_input_error(kSim + "--record-beats -1", {"--record-beats=-1", "must be >= 0"});
  // Rejected before the output file is created (no empty result file left behind).
  const std::string path = h5("never.h5");
  fs::remove(path);
  expect_input_error("simulate --model open-loop --sample-every 0 --out '" + path + "'", {"--sample-every: 0", "must be finite and > 0 s"});
  EXPECT_FALSE(fs::exists(path));
}

TEST(Cli, UnwritableOutIsReportedBeforeAnyWork) {
  expect_input_error("simulate --model open-loop --out /nonexistent/dir/x.h5", {"/nonexistent/dir/x.h5", "cannot create"});
}

// Errors found by the argument parser (CLI11): an invalid choice, a non-number, conflicting
// options, a missing required option. They exit non-zero (CLI11's own codes) naming the option.
TEST(Cli, ParserErrorsNameTheOption) {
  struct Case {
    std::string args, part;
  } cases[] = {{kSim + "--valves leaky", "--valves"},
               {kSim + "--beats many", "--beats"},
               {kSim + "--beats 3 --duration 2", "--duration"},
               {"simulate --model open-loop", "--out"}};
  for (const auto& c : cases) {
    const Result r = cvsid(c.args);
    EXPECT_NE(r.status, 0) << c.args;
    EXPECT_NE(r.err.find(c.part), std::string::npos) << c.args << ": " << r.err;
  }
}

// The file written by a good run holds the readings the library computes for the same inputs:
// default timed run and a pressure-valve run with a --set, beat 40 = the reading at t = 30 s.
TEST(Cli, GoodRunWritesTheLibraryResult) {
  struct Case {
    std::string file, args;
    cvsid::models::ValveMode valves;
    double r_sar;  // Ns/m^5
  } cases[] = {{"timed.h5", "", cvsid::models::ValveMode::Timed, 1267e5},
               {"pressure.h5", "--valves pressure --set R_Sar=1.2e8", cvsid::models::ValveMode::Pressure, 1.2e8}};
  for (const auto& c : cases) {
    const std::string path = h5(c.file);
    fs::remove(path);
    const Result r = cvsid("simulate --model open-loop --beats 40 " + c.args + " --out '" + path + "'");
    ASSERT_EQ(r.status, 0) << r.err;

    cvsid::models::OpenLoop m;
    m.valves = c.valves;
    auto p = cvsid::default_params(m.params());
    p[cvsid::models::OpenLoop::R_Sar] = c.r_sar;
    cvsid::SimulationSpec spec;
    spec.t_end = 40 * 0.75;
    spec.record_span = 3 * 0.75;  // the CLI's --record-beats default
    const auto lib = cvsid::simulate(m, p, nullptr, cvsid::CvodesOptions{}, spec);
    ASSERT_TRUE(lib.outcome.ok());

    const auto f = cvsid::results::File::open(path, cvsid::results::Mode::ReadOnly);
    EXPECT_EQ(f.read_attr_string("/simulation", "model"), "open-loop");
    EXPECT_EQ(f.read_attr_int("/simulation", "status"), 0);
    EXPECT_EQ(f.read_attr_int("/simulation", "beats"), 40);
    const auto t = f.read_doubles("/simulation/reading_time_s").data;
    ASSERT_EQ(t.size(), 40u);
    EXPECT_DOUBLE_EQ(t.back(), 30.0);
    for (const char* k : {"sbp", "dbp", "map"})
      for (size_t s = 0; s < lib.readings.size(); ++s) {
        const auto v = f.read_doubles("/simulation/observables/" + std::string(k) + "_" + lib.readings[s].site).data;
        const auto& ref = k[0] == 's' ? lib.readings[s].sbp : k[0] == 'd' ? lib.readings[s].dbp : lib.readings[s].map;
        ASSERT_EQ(v.size(), ref.size());
        EXPECT_EQ(v.back(), ref.back()) << k << "_" << lib.readings[s].site << " at beat 40";
      }
    EXPECT_EQ(lib.readings.front().site, "ao");
    // and the value is model A's beat 40 (docs/model.md: ao max 119.6 timed; R_Sar lowers it)
    if (c.valves == cvsid::models::ValveMode::Timed) {
      EXPECT_NEAR(lib.readings.front().sbp.back(), 119.6, 0.5);
    }
  }
}

TEST(Cli, ClosedLoopRunsOnTheFitKernelByDefaultAndMatchesTightCvodes) {
  // One closed-loop instance runs on the lanes fit kernel unless --integrator says otherwise.
  // Source: CVODES at rtol = atol = 1e-9 over the same protocol (the Bruce test's rest, HR 80
  // bpm on a 1 s input grid, so beats start on input knots); bound 0.02 mmHg (grid readings
  // with the integrators' own step points, docs/model.md "Observables").
  const std::string a = h5("cl_default.h5"), b = h5("cl_cvodes.h5");
  ASSERT_EQ(cvsid("simulate --model closed-loop --protocol bruce --duration 60 --out '" + a + "' --force").status, 0);
  ASSERT_EQ(cvsid("simulate --model closed-loop --protocol bruce --duration 60 --integrator cvodes --rtol 1e-9 --atol 1e-9 --out '" +
                  b + "' --force")
                .status,
            0);
  const auto fa = cvsid::results::File::open(a, cvsid::results::Mode::ReadOnly);
  const auto fb = cvsid::results::File::open(b, cvsid::results::Mode::ReadOnly);
  EXPECT_NE(fa.read_root_info().config.find("integrator = \"lanes\""), std::string::npos);
  for (const char* k : {"sbp_ao", "dbp_ao", "sbp_sa", "dbp_sa"}) {
    const auto va = fa.read_doubles(std::string("/simulation/observables/") + k).data;
    const auto vb = fb.read_doubles(std::string("/simulation/observables/") + k).data;
    ASSERT_EQ(va.size(), 12u);
    ASSERT_EQ(va.size(), vb.size());
    for (size_t i = 0; i < va.size(); ++i) EXPECT_NEAR(va[i], vb[i], 0.02) << k << " reading " << i;
  }
  expect_input_error("simulate --model open-loop --integrator lanes --out '" + h5("bad.h5") + "'",
                     {"--integrator lanes", "closed-loop"});
}

TEST(Cli, ClosedLoopBatchRunsOnTheLanesKernelByDefaultAndMatchesTightCvodesPerInstance) {
  // A closed-loop --batch packs consecutive instances into the lanes kernel unless --integrator
  // says otherwise (one step sequence, each lane on its own events). Source: each instance's CVODES run at rtol =
  // atol = 1e-9 in the same /batch layout; bound 0.05 mmHg (the kernel's accuracy bound,
  // tests/test_fit_kernel.cpp). Nine instances: full packs and a partial one at any SIMD width.
  const std::string csv = h5("lanes_batch.csv");
  {
    std::ofstream f(csv);
    f << "instance_id,K2,T1,R_Sar\n";
    for (int i = 0; i < 9; ++i)
      f << "i" << i << "," << 0.4325 * (1 + 0.2 * std::sin(1.3 * i)) << "," << 1.5 * (1 + 0.2 * std::cos(0.7 * i)) << ","
        << 1.0 + 0.1 * std::sin(2.1 * i) << "\n";
  }
  const std::string base = "simulate --model closed-loop --protocol bruce --duration 60 --batch '" + csv + "' ";
  const std::string a = h5("lanes_batch.h5"), b = h5("lanes_batch_cvodes.h5");
  ASSERT_EQ(cvsid(base + "--out '" + a + "' --force").status, 0);
  ASSERT_EQ(cvsid(base + "--integrator cvodes --rtol 1e-9 --atol 1e-9 --out '" + b + "' --force").status, 0);
  const auto fa = cvsid::results::File::open(a, cvsid::results::Mode::ReadOnly);
  const auto fb = cvsid::results::File::open(b, cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(fa.read_attr_string("/batch", "integrator"), "lanes");
  for (long s : fa.read_ints("/batch/status").data) EXPECT_EQ(s, 0);
  for (const char* k : {"sbp_ao", "dbp_ao", "sbp_sa", "dbp_sa"}) {
    const auto va = fa.read_doubles(std::string("/batch/observables/") + k).data;
    const auto vb = fb.read_doubles(std::string("/batch/observables/") + k).data;
    ASSERT_EQ(va.size(), vb.size());
    ASSERT_GE(va.size(), 9u * 11u);
    for (size_t i = 0; i < va.size(); ++i) EXPECT_NEAR(va[i], vb[i], 0.05) << k << " entry " << i;
  }
  expect_input_error("simulate --model open-loop --batch '" + csv + "' --integrator lanes --out '" + h5("bad.h5") + "'",
                     {"--integrator lanes", "closed-loop"});
}

}  // namespace

// `cvsid plot --window/--page/--max-pages` (cli/cmd_plot.cpp): parsed before the plotting script
// runs, so a bad value is the executable's own one-line error (exit 2), whatever the file.
TEST(Cli, PlotRecordingOptionsAreCheckedBeforeTheScript) {
  const std::string plot = "plot '" + h5("any.h5") + "' --out '" + (out_dir() / "png").string() + "' ";
  for (const std::string w : {"9:3", "5", "a:b", "-1:4", "1:inf", "2:2", "1:2:3"}) {
    expect_input_error(plot + "--window '" + w + "'", {"plot: --window '" + w + "' must be T0:T1 in seconds with 0 <= T0 < T1"});
  }
  expect_input_error(plot + "--page 0", {"plot: --page 0 must be > 0 s"});
  expect_input_error(plot + "--max-pages 0", {"plot: --max-pages 0 must be >= 1"});
  expect_input_error(plot + "--window 1:2", {"any.h5: no such results file"});  // a good window: the file's turn
}
