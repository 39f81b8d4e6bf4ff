// Stepwise covariate modelling (fitting/population_scm.hpp, `cvsid fit --population --scm`):
//   - the search against a scripted fake (a table of -2LL and parameter counts per model): the
//     exact path worked out by hand below (forward inclusion at p < 0.05, backward elimination at
//     p < 0.01), every p-value against the closed forms of chi-square's survival function
//     (df 1: erfc(sqrt(x/2)); df 2: exp(-x/2)), each model fitted once;
//   - models that fail or are not comparable (other readings) are recorded and never chosen;
//   - option validation names the field;
//   - a small real run through the executable: 24 synthetic model D patients with a true age
//     effect on ln K2 (-0.02 per year, ages 25-75) and a manifest column `noise` drawn
//     independently of everything: age enters, noise does not, and the file holds the steps
//     and the final model;
//   - with MPI, two ranks give the single process's search bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>

#include "fitting/population_scm.hpp"
#include "population_synth.hpp"
#include "results/h5file.hpp"
#include "test_util.hpp"

using namespace cvsid;
using namespace cvsid::fitting;

namespace {

using Relations = std::vector<std::size_t>;

// A scripted fit: the -2LL and k of every model by its relations; counts the calls per model.
struct Fake {
  std::map<Relations, ScmFit> table;
  std::map<Relations, int> calls;
  ScmFit operator()(const Relations& m) {
    ++calls[m];
    const auto it = table.find(m);
    if (it == table.end()) {
      ADD_FAILURE() << "model not in the script, size " << m.size();
      return {};
    }
    return it->second;
  }
};

ScmFit ok(double m2ll, int k, long n = 100) { return {true, m2ll, k, n, true, ""}; }

double p1(double x) { return std::erfc(std::sqrt(x / 2)); }  // chi-square df 1 survival
double p2(double x) { return std::exp(-x / 2); }             // df 2

}  // namespace

// Candidates 0 (age, 1 parameter), 1 (a 2-parameter relation), 2 (sex, 1 parameter).
// Forward 1 from {} (100): +0 90 (p1(10) = 0.0016), +1 99 (p2(1) = 0.61), +2 95 (p1(5) = 0.025):
//   add 0. Forward 2 from {0} (90): +1 89.5 (p2(0.5) = 0.78), +2 86 (p1(4) = 0.0455): add 2.
//   Forward 3 from {0,2} (86): +1 85 (p2(1)): stop. Backward 1 from {0,2}: -0 -> {2} 95
//   (p1(9) = 0.0027), -2 -> {0} 90 (p1(4) = 0.0455 >= 0.01): remove 2. Backward 2 from {0}:
//   -0 -> {} 100 (p1(10) < 0.01): stop. Final {0}; 7 distinct models.
TEST(PopulationScm, ScriptedSearchTakesThePsnPath) {
  Fake fake;
  fake.table = {{{}, ok(100, 3)},     {{0}, ok(90, 4)},     {{1}, ok(99, 5)},      {{2}, ok(95, 4)},
                {{0, 1}, ok(89.5, 6)}, {{0, 2}, ok(86, 5)}, {{0, 1, 2}, ok(85, 7)}};
  const ScmResult r = run_scm(3, std::ref(fake), ScmOptions{});
  EXPECT_EQ(r.forward_model, (Relations{0, 2}));
  EXPECT_EQ(r.final_model, (Relations{0}));
  EXPECT_EQ(r.final_fit.m2ll, 90);
  EXPECT_EQ(r.models_fitted, 7);
  for (const auto& [m, n] : fake.calls) EXPECT_EQ(n, 1) << "model of size " << m.size() << " fitted twice";
  struct Want {
    ScmPhase phase;
    int step;
    long relation;
    double ref, m2ll, delta;
    int df;
    double p;
    bool accepted;
  } want[] = {
      {ScmPhase::base, 0, -1, 100, 100, 0, 0, NAN, false},
      {ScmPhase::forward, 1, 0, 100, 90, 10, 1, p1(10), true},
      {ScmPhase::forward, 1, 1, 100, 99, 1, 2, p2(1), false},
      {ScmPhase::forward, 1, 2, 100, 95, 5, 1, p1(5), false},
      {ScmPhase::forward, 2, 1, 90, 89.5, 0.5, 2, p2(0.5), false},
      {ScmPhase::forward, 2, 2, 90, 86, 4, 1, p1(4), true},
      {ScmPhase::forward, 3, 1, 86, 85, 1, 2, p2(1), false},
      {ScmPhase::backward, 1, 0, 86, 95, 9, 1, p1(9), false},
      {ScmPhase::backward, 1, 2, 86, 90, 4, 1, p1(4), true},
      {ScmPhase::backward, 2, 0, 90, 100, 10, 1, p1(10), false},
  };
  ASSERT_EQ(r.steps.size(), std::size(want));
  for (std::size_t k = 0; k < std::size(want); ++k) {
    const ScmStep& s = r.steps[k];
    const Want& w = want[k];
    EXPECT_EQ(s.phase, w.phase) << k;
    EXPECT_EQ(s.step, w.step) << k;
    EXPECT_EQ(s.relation, w.relation) << k;
    EXPECT_EQ(s.m2ll_reference, w.ref) << k;
    EXPECT_EQ(s.m2ll, w.m2ll) << k;
    EXPECT_TRUE(s.usable) << k;
    EXPECT_EQ(s.accepted, w.accepted) << k;
    if (k == 0) continue;
    EXPECT_DOUBLE_EQ(s.delta, w.delta) << k;
    EXPECT_EQ(s.df, w.df) << k;
    EXPECT_NEAR(s.p_value, w.p, 1e-14) << k;
  }
  EXPECT_EQ(r.steps[5].model, (Relations{0, 2}));
  EXPECT_EQ(r.steps[8].model, (Relations{0}));
}

// A model that cannot be fitted, and one over other readings (its -2LL not comparable), are
// recorded with their reason and never chosen, even when their -2LL would win; an unconverged
// fit is used and says so; a relation that raises -2LL has p 1.
TEST(PopulationScm, FailedAndIncomparableModelsAreRecordedAndNeverChosen) {
  Fake fake;
  ScmFit failed;
  failed.message = "no patient could be evaluated";
  ScmFit unconverged = ok(97, 4);
  unconverged.converged = false;
  fake.table = {{{}, ok(100, 3)},   {{0}, failed},           {{1}, ok(50, 4, 90)}, {{2}, ok(90, 4)},
                {{3}, ok(101, 4)},  {{4}, unconverged},      {{1, 2}, ok(40, 5, 90)}, {{0, 2}, failed},
                {{2, 3}, ok(89.5, 5)}, {{2, 4}, ok(89.9, 5)}};
  const ScmResult r = run_scm(5, std::ref(fake), ScmOptions{});
  EXPECT_EQ(r.final_model, (Relations{2}));
  ASSERT_GE(r.steps.size(), 6u);
  EXPECT_FALSE(r.steps[1].usable);
  EXPECT_TRUE(std::isnan(r.steps[1].p_value));
  EXPECT_EQ(r.steps[1].message, "no patient could be evaluated");
  EXPECT_FALSE(r.steps[2].usable);
  EXPECT_EQ(r.steps[2].message, "not comparable: 90 readings, the reference model 100");
  EXPECT_TRUE(r.steps[3].accepted);
  EXPECT_EQ(r.steps[4].p_value, 1.0);  // -2LL rose by 1
  EXPECT_EQ(r.steps[5].message, "not converged");
  EXPECT_NEAR(r.steps[5].p_value, p1(3), 1e-14);

  Fake none;  // the base model itself fails: no step is taken
  none.table = {{{}, failed}};
  const ScmResult b = run_scm(2, std::ref(none), ScmOptions{});
  EXPECT_EQ(b.steps.size(), 1u);
  EXPECT_FALSE(b.final_fit.ok);
  EXPECT_FALSE(b.steps[0].usable);
  EXPECT_EQ(b.models_fitted, 1);
}

TEST(PopulationScm, OptionsAreValidatedNamingTheField) {
  const auto fit = [](const Relations&) { return ok(1, 1); };
  ScmOptions o;
  o.p_forward = 1.5;
  EXPECT_EQ(test_util::error_of([&] { run_scm(1, fit, o); }), "p_forward=1.5: must be within (0, 1)");
  o = {};
  o.p_backward = 0.1;
  EXPECT_EQ(test_util::error_of([&] { run_scm(1, fit, o); }), "p_backward=0.1: must be within (0, p_forward=0.05]");
}

namespace {

// n patients of tests/population_synth.hpp (ln K2 = ln 0.48 - 0.02 (age - 40) + eta, omega 0.3,
// noise 5 mmHg) written to `dir`: manifest patients.csv with a column `noise` (uniform 0-10,
// drawn independently of everything), each patient's inputs and readings.
void write_population(const std::filesystem::path& dir, int n, unsigned seed) {
  const auto pop = test_synth::population(n, test_synth::Truth{}, seed);
  std::mt19937_64 rng(seed + 1);
  std::uniform_real_distribution<double> U(0.0, 10.0);
  std::ofstream m(dir / "patients.csv");
  m.precision(17);
  m << "patient_id,age,sex,inputs,measurements,site,noise\n";
  for (int i = 0; i < n; ++i) {
    const auto& s = pop[static_cast<std::size_t>(i)];
    const std::string id = "S" + std::to_string(100 + i);
    std::ofstream in(dir / (id + "_inputs.csv")), bp(dir / (id + "_bp.csv"));
    in.precision(17), bp.precision(17);
    in << "time_s,hr_bpm,workload\n";
    const auto& t = test_synth::protocol_times();
    for (int k = 0; k < 3; ++k) in << t[k] << "," << (k < 2 ? s.hr_rest : s.hr_peak) << "," << (k < 2 ? 0 : 1) << "\n";
    bp << "time_s,sbp_mmHg,dbp_mmHg\n";
    for (int k = 0; k < 2; ++k) bp << s.r.time_s[k] << "," << s.r.sbp[k] << "," << s.r.dbp[k] << "\n";
    m << id << "," << s.age << "," << (s.female ? 'F' : 'M') << "," << id << "_inputs.csv," << id << "_bp.csv,ao," << U(rng)
      << "\n";
  }
}

}  // namespace

TEST(PopulationScmCli, AgeEntersAndTheNoiseColumnDoesNot) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_scm_cli";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  write_population(dir, 24, 20261222);
  const std::string out = (dir / "scm.h5").string();
  const auto run = test_util::run_cvsid("--threads 2 fit --population --cohort '" + (dir / "patients.csv").string() +
                                            "' --random K2 --scm 'K2: age, noise' --out '" + out + "'",
                                        dir);
  ASSERT_EQ(run.status, 0) << run.err;
  const auto f = results::File::open(out, results::Mode::ReadOnly);
  const std::string g = "/population/scm";
  EXPECT_EQ(f.read_attr_string(g, "final_model"), "K2: age");
  EXPECT_EQ(f.read_attr_string(g, "forward_model"), "K2: age");
  EXPECT_EQ(f.read_attr_string(g, "candidates"), "K2: age, noise");
  EXPECT_EQ(f.read_attr_int(g, "models_fitted"), 4);  // {}, {age}, {noise}, {age, noise}
  EXPECT_EQ(f.read_attr_int("/population", "population_version"), 4);
  const auto phase = f.read_strings(g + "/phase"), relation = f.read_strings(g + "/relation");
  const auto accepted = f.read_ints(g + "/accepted").data, df = f.read_ints(g + "/df").data;
  const auto ref = f.read_doubles(g + "/m2ll_reference").data, m2ll = f.read_doubles(g + "/m2ll").data;
  const auto delta = f.read_doubles(g + "/delta").data, p = f.read_doubles(g + "/p_value").data;
  ASSERT_EQ(phase, (std::vector<std::string>{"base", "forward", "forward", "forward", "backward"}));
  EXPECT_EQ(relation, (std::vector<std::string>{"", "K2:age", "K2:noise", "K2:noise", "K2:age"}));
  EXPECT_EQ(accepted, (std::vector<std::int64_t>{0, 1, 0, 0, 0}));
  for (std::size_t k = 1; k < phase.size(); ++k) {
    EXPECT_EQ(df[k], 1) << k;
    const double stat = phase[k] == "forward" ? ref[k] - m2ll[k] : m2ll[k] - ref[k];
    EXPECT_NEAR(delta[k], stat, 1e-9) << k;
    EXPECT_NEAR(p[k], std::erfc(std::sqrt(std::max(stat, 0.0) / 2)), 1e-12) << k;
  }
  EXPECT_LT(p[1], 0.01);   // age: kept by the backward step too
  EXPECT_GT(p[2], 0.05);   // noise alone
  EXPECT_GT(p[3], 0.05);   // noise beside age
  EXPECT_EQ(m2ll[4], ref[1]);  // the backward step's model is the base, fitted once
  // The written fit is the final model.
  EXPECT_EQ(f.read_strings("/population/theta_names"), (std::vector<std::string>{"K2:intercept", "K2:age"}));
  EXPECT_EQ(f.read_attr_double("/population", "m2ll"), m2ll[1]);
  std::printf("scm: -2LL base %.3f, +age %.3f (p %.2g), +noise %.3f (p %.2g), age+noise %.3f (p %.2g)\n", ref[1], m2ll[1],
              p[1], m2ll[2], p[2], m2ll[3], p[3]);
}

TEST(PopulationScmCli, BadSettingsAreRefusedNamingTheFlag) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_scm_bad";
  const std::string cohort = std::string(" --cohort '") + CVSID_SOURCE_DIR + "/data/sets/synthetic/patients.csv'";
  const std::string out = " --out '" + (dir / "p.h5").string() + "'";
  struct Case {
    std::string args, message;
  } cases[] = {
      {"--random K2 --scm 'K2 age'", "cvsid: error: --scm K2 age: \"K2 age\": expected PARAM: term, term"},
      {"--random K2 --scm 'K2: age, age'", "cvsid: error: --scm K2: age, age: K2:age is listed twice"},
      {"--random K2 --covariates 'K2: age' --scm 'K2: age, sex'",
       "cvsid: error: --scm K2: age, sex: K2:age is already in --covariates (the base model): nothing to test"},
      {"--random K2 --scm 'T1: age'", "cvsid: error: --scm T1: age: T1 is not a random-effect parameter (--random K2)"},
      {"--random K2 --scm 'K2: height'", "cvsid: error: --scm K2: \"height\": "},
      {"--random K2 --candidates 'K2; K2,k_w' --scm 'K2: age'", "cvsid: error: --scm K2: age: not used with --candidates"},
  };
  for (const auto& c : cases) {
    const auto r = test_util::run_cvsid("fit --population" + cohort + out + " " + c.args, dir);
    EXPECT_EQ(r.status, 2) << c.args << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << ": " << r.err;
  }
  const auto r = test_util::run_cvsid("fit" + cohort + out + " --model closed-loop --free K2 --scm 'K2: age'", dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--scm: needs --population"), std::string::npos) << r.err;
  // The same setting from a fit.toml (key scm): read, then refused alike.
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "scm.toml") << "population = true\nrandom = \"K2\"\nscm = \"K2: age, age\"\n";
  const auto t = test_util::run_cvsid("fit --config '" + (dir / "scm.toml").string() + "'" + cohort + out, dir);
  EXPECT_EQ(t.status, 2);
  EXPECT_NE(t.err.find("cvsid: error: --scm K2: age, age: K2:age is listed twice"), std::string::npos) << t.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "p.h5"));
}

#ifdef CVSID_MPIEXEC
#include "mpi_compare.hpp"

// The search under `mpirun -np 2` takes the same steps and writes the single process's numbers
// bit for bit (every rank fits the same models; fitting/README.md "Processes").
TEST(PopulationScmCli, TwoMpiRanksGiveTheSingleProcessSearch) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_scm_mpi";
  std::filesystem::remove_all(dir);
  const std::string args = std::string("fit --population --cohort '") + CVSID_SOURCE_DIR +
                           "/data/sets/synthetic/patients.csv' --until 20 --random K2 --scm 'K2: age' --out ";
  ASSERT_TRUE(test_util::run_one_and_two_ranks(args, dir));
  const auto a = results::File::open((dir / "one.h5").string(), results::Mode::ReadOnly);
  const auto b = results::File::open((dir / "two.h5").string(), results::Mode::ReadOnly);
  test_util::expect_same_doubles(a, b, {"/population/scm/m2ll", "/population/scm/delta", "/population/scm/p_value",
                                        "/population/theta"});
  EXPECT_EQ(a.read_ints("/population/scm/accepted").data, b.read_ints("/population/scm/accepted").data);
  EXPECT_EQ(a.read_attr_string("/population/scm", "final_model"), b.read_attr_string("/population/scm", "final_model"));
}
#endif
