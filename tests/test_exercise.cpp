// Model D's exercise response (docs/model.md "Exercise response on the Bruce test"): the default
// parameters against the published ranges of the reference table, the table's own values, the
// beat-wise flows (SV, CO, SVR) against an independent integral of the sampled valve flow, and
// the legacy-exercise parameter set against the former equations' reference values.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/models/closed_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/simulate.hpp"
#include "data/protocols.hpp"
#include "test_util.hpp"

using namespace cvsid;
using M = models::ClosedLoop;

namespace {

// Rest and the end of each Bruce stage (data/protocols.cpp: 2 min rest, four 3 min stages).
constexpr double kStageEnd[5] = {120, 300, 480, 660, 840};

struct Stage {
  double sbp, dbp, map, co, sv, svr;  // mmHg, mmHg, mmHg, l/min, ml, mmHg s/ml
};

// Model D over --protocol bruce (CVODES, rtol = atol = 1e-8), read at kStageEnd.
std::vector<Stage> bruce(const std::vector<double>& p) {
  const data::InputSeries in = data::protocol_by_name("bruce");
  InputSignals sig;
  sig.channels = {PiecewiseLinear{in.time_s, in.hr_bpm}, PiecewiseLinear{in.time_s, in.workload}};
  SimulationSpec spec;
  spec.t_end = kStageEnd[4];
  spec.record_span = 0;
  spec.sample_dt = 1.0;
  spec.reading_sites = {"ao"};
  spec.reading_times.assign(std::begin(kStageEnd), std::end(kStageEnd));
  CvodesOptions opt;
  opt.rtol = opt.atol = 1e-8;
  const SimulationResult r = simulate(M{}, p, &sig, opt, spec);
  EXPECT_TRUE(r.outcome.ok()) << r.outcome.message;
  std::vector<Stage> out;
  for (size_t k = 0; k < r.reading_time.size(); ++k)
    out.push_back({r.readings[0].sbp[k], r.readings[0].dbp[k], r.readings[0].map[k], r.flows.co[k], r.flows.sv[k],
                   r.flows.svr[k]});
  return out;
}

// The defaults' run, shared by the tests below (one CVODES run of the 14 min).
const std::vector<Stage>& default_bruce() {
  static const std::vector<Stage> s = bruce(default_params(M::params()));
  return s;
}

}  // namespace

// docs/model.md "Exercise response on the Bruce test": the literature ranges (Fletcher et al.
// 2013, Higginbotham et al. 1986, Astrand et al. 1964; the table's notes say how each range
// follows from them) and the table's values of the default parameters, to 0.05 mmHg, 0.01 l/min,
// 0.05 ml and 0.001 mmHg s/ml.
TEST(ExerciseResponse, DefaultBruceMatchesTheReferenceTableAndTheLiteratureRanges) {
  const std::vector<Stage>& s = default_bruce();
  ASSERT_EQ(s.size(), 5u);
  for (size_t k = 0; k < s.size(); ++k)
    std::printf("t=%4.0f s: %.2f/%.2f MAP %.2f mmHg, CO %.3f l/min, SV %.2f ml, SVR %.4f mmHg s/ml\n", kStageEnd[k],
                s[k].sbp, s[k].dbp, s[k].map, s[k].co, s[k].sv, s[k].svr);
  // The table's values.
  const Stage table[5] = {{115.57, 76.49, 89.29, 4.8510, 60.6300, 1.0457}, {149.01, 75.86, 94.66, 8.4290, 84.3300, 0.6348}, {167.89, 74.34, 95.07, 10.5520, 87.9700, 0.5079}, {179.71, 73.60, 95.15, 12.0300, 85.9600, 0.4451}, {188.01, 73.57, 95.58, 13.4560, 84.1300, 0.3993}};
  for (size_t k = 0; k < 5; ++k) {
    EXPECT_NEAR(s[k].sbp, table[k].sbp, 0.05) << k;
    EXPECT_NEAR(s[k].dbp, table[k].dbp, 0.05) << k;
    EXPECT_NEAR(s[k].map, table[k].map, 0.05) << k;
    EXPECT_NEAR(s[k].co, table[k].co, 0.01) << k;
    EXPECT_NEAR(s[k].sv, table[k].sv, 0.05) << k;
    EXPECT_NEAR(s[k].svr, table[k].svr, 0.001) << k;
  }
  // Rest: a normal resting pressure and flow (Fletcher 2013; Rowell 1993).
  EXPECT_GE(s[0].sbp, 100);
  EXPECT_LE(s[0].sbp, 130);
  EXPECT_GE(s[0].dbp, 65);
  EXPECT_LE(s[0].dbp, 85);
  EXPECT_GE(s[0].co, 4.5);
  EXPECT_LE(s[0].co, 6.5);
  // SBP: 10 +- 2 mmHg per MET over the Bruce stages' 4.6 and 7 METs (1 MET at rest), then a
  // rise that may level off but stays below the exaggerated response (210 mmHg).
  const double met[3] = {1, 4.6, 7.0};
  for (size_t k = 1; k <= 2; ++k) {
    EXPECT_GE(s[k].sbp - s[0].sbp, 8 * (met[k] - 1)) << "stage " << k;
    EXPECT_LE(s[k].sbp - s[0].sbp, 12 * (met[k] - 1)) << "stage " << k;
  }
  for (size_t k = 3; k <= 4; ++k) {
    EXPECT_GE(s[k].sbp, s[k - 1].sbp - 2) << "stage " << k;
    EXPECT_LE(s[k].sbp, 210) << "stage " << k;
  }
  for (size_t k = 1; k <= 4; ++k) {
    // DBP unchanged or falling by up to 10 mmHg.
    EXPECT_GE(s[k].dbp - s[0].dbp, -10) << "stage " << k;
    EXPECT_LE(s[k].dbp - s[0].dbp, 5) << "stage " << k;
    // SV 10-50 % above rest at stage 1, 20-50 % from stage 2 on (rises to about 40-50 % of
    // VO2max, then level).
    EXPECT_GE(s[k].sv / s[0].sv, k == 1 ? 1.1 : 1.2) << "stage " << k;
    EXPECT_LE(s[k].sv / s[0].sv, 1.5) << "stage " << k;
    // SVR falls with every stage, to 30-50 % of rest at peak.
    EXPECT_LT(s[k].svr, s[k - 1].svr) << "stage " << k;
  }
  EXPECT_NEAR(s[4].sv / s[2].sv, 1.0, 0.10) << "SV levels off after stage 2 (about 50 % of VO2max)";
  EXPECT_GE(s[4].svr / s[0].svr, 0.30);
  EXPECT_LE(s[4].svr / s[0].svr, 0.50);
}

// The legacy-exercise set gives the former equations' Bruce test: docs/model.md "Known limits"
// of the former defaults, 145.3/104.0 mmHg at the end of stage 4, t = 840 s (the bench/peers/closed_loop_scipy.py
// equations), and the same resting state as the defaults (the terms it turns off act only
// with workload).
TEST(ExerciseResponse, LegacySetReproducesTheFormerBruceTest) {
  const auto legacy = models::set_defaults(M::params(), M::name, "legacy-exercise");
  const std::vector<Stage>& now = default_bruce();
  const std::vector<Stage> before = bruce(legacy);
  ASSERT_EQ(before.size(), 5u);
  EXPECT_NEAR(before[4].sbp, 145.3, 0.05);
  EXPECT_NEAR(before[4].dbp, 104.0, 0.05);
  EXPECT_NEAR(now[0].sbp, before[0].sbp, 1e-6);
  EXPECT_NEAR(now[0].dbp, before[0].dbp, 1e-6);
  EXPECT_NEAR(now[0].co, before[0].co, 1e-8);
}

// SV, CO and SVR per beat against an independent reading of the same run: the trapezoid integrals
// of the sampled aortic valve flow q_av and of p_ao, p_ra over the beat. On the readings' own 1 ms
// grid (every tenth sample) they agree to rounding; on the 0.1 ms samples SV is within 1 %: the
// sharp valve flow's trapezoid error on the 1 ms grid (docs/model.md "Observables").
TEST(ExerciseResponse, BeatFlowsAreTheBeatIntegralsOfTheSampledFlow) {
  // HR 120 bpm (T = 0.5 s, so the readings' 1 ms grid falls on every tenth sample) and w = 0.5,
  // where every exercise term acts.
  InputSignals sig;
  sig.channels = {PiecewiseLinear{{0, 100}, {120, 120}}, PiecewiseLinear{{0, 100}, {0.5, 0.5}}};
  SimulationSpec spec;
  spec.t_end = 60;
  spec.record_span = 2;
  spec.sample_dt = 1e-4;
  spec.reading_sites = {"ao"};
  spec.reading_times = {59.5, 60.0};
  CvodesOptions opt;
  opt.rtol = opt.atol = 1e-8;
  const SimulationResult r = simulate(M{}, default_params(M::params()), &sig, opt, spec);
  ASSERT_TRUE(r.outcome.ok());
  const size_t nobs = r.obs_names.size();
  auto col = [&](const char* n) {
    for (size_t j = 0; j < nobs; ++j)
      if (r.obs_names[j] == n) return j;
    ADD_FAILURE() << n;
    return size_t{0};
  };
  const size_t iq = col("q_av"), ia = col("p_ao"), ir = col("p_ra"), ih = col("hr");
  for (size_t k = 0; k < 2; ++k) {
    const double tk = spec.reading_times[k];
    double hr = 0;
    for (size_t i = 0; i < r.time.size(); ++i)
      if (std::abs(r.time[i] - tk) < 1e-9) hr = r.obs[i * nobs + ih];
    const double T = 60 / hr;
    auto integrals = [&](size_t stride, double& q, double& pa, double& pr) {
      q = pa = pr = 0;
      for (size_t i = stride; i < r.time.size(); i += stride) {
        const double a = r.time[i - stride], b = r.time[i];
        if (a < tk - T - 1e-9 || b > tk + 1e-9) continue;
        const double h = (b - a) / 2;
        q += h * (r.obs[(i - stride) * nobs + iq] + r.obs[i * nobs + iq]);
        pa += h * (r.obs[(i - stride) * nobs + ia] + r.obs[i * nobs + ia]);
        pr += h * (r.obs[(i - stride) * nobs + ir] + r.obs[i * nobs + ir]);
      }
    };
    double q = 0, pa = 0, pr = 0;
    integrals(10, q, pa, pr);  // every 1 ms from 58 s: the readings' grid (t_k - T = 59, 59.5)
    EXPECT_NEAR(r.flows.sv[k], q, 1e-6 * q) << tk;
    EXPECT_NEAR(r.flows.co[k], q / T * 0.06, 1e-6 * q / T * 0.06) << tk;
    EXPECT_NEAR(r.flows.svr[k], (pa - pr) / q, 1e-6 * (pa - pr) / q) << tk;
    integrals(1, q, pa, pr);
    EXPECT_NEAR(r.flows.sv[k], q, 1e-2 * q) << tk;
    std::printf("t_k %.0f s: SV %.3f ml (1 ms grid), %.3f ml (0.1 ms samples)\n", tk, r.flows.sv[k], q);
  }
}

TEST(ExerciseResponse, UnknownParameterSetIsAnInputErrorNamingTheKnownSets) {
  const std::string e =
      test_util::error_of([] { models::set_defaults(M::params(), M::name, "legacy", "--parameter-set"); });
  EXPECT_NE(e.find("--parameter-set legacy: unknown parameter set for model closed-loop (known: default,legacy-exercise)"),
            std::string::npos)
      << e;
  const std::string e2 = test_util::error_of(
      [] { models::set_defaults(models::OpenLoop::params(), models::OpenLoop::name, "legacy-exercise", "--parameter-set"); });
  EXPECT_NE(e2.find("(known: default)"), std::string::npos) << e2;
}

// The one set name reaches every entry point: simulate, simulate --batch, fit (flag and config
// key), fit --population, study (config key). A bad name is bad input (exit 2) naming the flag or
// key and the known sets (docs/limits.md); the legacy set runs where the defaults run.
TEST(ExerciseResponse, EveryEntryPointTakesTheParameterSet) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("cvsid_exercise_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  const std::string known = "(known: default,legacy-exercise)";
  auto expect_bad = [&](const std::string& args, const std::string& what) {
    const test_util::CliRun r = test_util::run_cvsid(args, dir);
    EXPECT_EQ(r.status, 2) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(what), std::string::npos) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(known), std::string::npos) << args << "\n" << r.err;
  };
  const std::string out = " --out '" + (dir / "x.h5").string() + "' --force";
  expect_bad("simulate --model closed-loop --protocol rest --duration 2 --parameter-set nope" + out, "--parameter-set nope");
  {
    std::ofstream(dir / "batch.csv") << "instance_id,K2\na,0.4\n";
    expect_bad("simulate --model closed-loop --protocol rest --duration 2 --batch '" + (dir / "batch.csv").string() +
                   "' --parameter-set nope" + out,
               "--parameter-set nope");
  }
  const std::string cohort = " --cohort '" + synth + "patients.csv' --until 10";
  expect_bad("fit --model closed-loop --free K2 --parameter-set nope" + cohort + out, "--parameter-set nope");
  expect_bad("fit --population --random K2 --parameter-set nope" + cohort + out, "--parameter-set nope");
  std::ofstream(dir / "fit.toml") << "free = \"K2\"\nparameter_set = \"nope\"\n";
  expect_bad("fit --model closed-loop --config '" + (dir / "fit.toml").string() + "'" + cohort + out, "nope: unknown parameter set");
  std::ofstream(dir / "study.toml") << "model = \"closed-loop\"\nparameter_set = \"nope\"\n[protocol]\nbuiltin = \"rest\"\n"
                                       "duration_s = 5\n[parameters]\nK2 = [0.4, 0.5]\n[design]\ntype = \"lhs\"\nN = 2\n"
                                       "[[outputs]]\nkind = \"sbp\"\nat_s = 4\n";
  expect_bad("study --config '" + (dir / "study.toml").string() + "'" + out, "parameter_set");
  // The legacy set runs: a 10 s fit of one patient from the conformance cohort.
  const test_util::CliRun ok = test_util::run_cvsid(
      "fit --model closed-loop --free K2 --parameter-set legacy-exercise --until 10 --cohort '" + synth +
          "patients_clean.csv'" + out,
      dir);
  EXPECT_EQ(ok.status, 0) << ok.err;
  fs::remove_all(dir);
}
