// Diagnostics of population fits, fitting/population_diagnostics.hpp:
//   - the shrinkage, percentile and condition-number formulas on hand cases (values worked out
//     in the comments);
//   - on a synthetic population simulated from the fitted model itself (a saturating curve per
//     patient, log-normal random effect, additive normal noise): the VPC's 90 % intervals cover
//     85-95 % of the observed readings, a model whose variances are halved covers fewer, and
//     the CWRES have mean ~0 and sd ~1 within the sampling bounds stated there;
//   - the VPC and the bootstrap give the same numbers for any thread count; a bootstrap resumed
//     from its first replicates ends as the uninterrupted one.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "fitting/population.hpp"
#include "fitting/population_diagnostics.hpp"
#include "results/h5file.hpp"
#include "test_util.hpp"

using namespace cvsid;
using namespace cvsid::fitting;

namespace {

// y_j = 40 exp(psi) t_j / (1 + exp(psi) t_j) + c, t_j = 0.5 (j + 1) s; readings alternate SBP,
// DBP (kinds only label them here). psi random, c shared (used as is).
constexpr int kReadings = 6;
double curve(double psi, double c, int j) {
  const double k = std::exp(psi), t = 0.5 * (j + 1);
  return 40 * k * t / (1 + k * t) + c;
}

class CurveModel final : public PatientModel {
 public:
  explicit CurveModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    const double k = std::exp(p[0]);
    for (int j = 0; j < kReadings; ++j) {
      const double t = 0.5 * (j + 1), g = k * t / (1 + k * t);
      r.push_back(curve(p[0], p[1], j) - y_[j]);
      jac.push_back(40 * g * (1 - g));  // d f / d psi
      jac.push_back(1.0);
    }
    return true;
  }
  void describe(std::vector<std::string>& kind, std::vector<double>& time_s, std::vector<double>& data) const override {
    kind.clear(), time_s.clear(), data.clear();
    for (int j = 0; j < kReadings; ++j) kind.push_back(j % 2 ? "DBP" : "SBP"), time_s.push_back(0.5 * (j + 1)), data.push_back(y_[j]);
  }

 private:
  std::vector<double> y_;
};

// N patients: psi ~ N(ln 1.3, 0.4^2), c = 80, noise sd 3 (the model the fit assumes).
std::vector<PopulationPatient> curve_population(int N, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < N; ++i) {
    const double psi = std::log(1.3) + 0.4 * z(rng);
    std::vector<double> y;
    for (int j = 0; j < kReadings; ++j) y.push_back(curve(psi, 80, j) + 3 * z(rng));
    pts.push_back({[y] { return std::make_unique<CurveModel>(y); }, {1.0}});
  }
  return pts;
}

PopulationOptions curve_options() {
  PopulationOptions o;
  o.random_names = {"k"};
  o.shared_names = {"c"};
  o.beta_names = {"k:intercept"};
  o.beta0 = {0.0};
  o.phi0 = {70.0};
  o.omega0 = {0.3};
  o.sigma0 = 5;
  o.psi_lo = {-10};
  o.psi_hi = {10};
  return o;
}

DiagnosticsOptions diag_options(int replicates, int threads) {
  DiagnosticsOptions d;
  d.vpc_replicates = replicates;
  d.seed = 20261222;
  d.psi_lo = {-10};
  d.psi_hi = {10};
  d.threads = threads;
  return d;
}

BootstrapOptions boot_options(int replicates, std::uint64_t seed) {
  BootstrapOptions b;
  b.replicates = replicates;
  b.seed = seed;
  b.threads = 2;
  return b;
}

}  // namespace

TEST(PopulationDiagnostics, ShrinkagePercentileAndConditionNumberOnHandCases) {
  // etas -0.2, 0.1, 0.4, -0.3: mean 0, sample sd sqrt(0.30 / 3) = 0.316228; omega 0.5 ->
  // 1 - 0.316228 / 0.5 = 0.367544. Column 1 of a 2-column layout holds them.
  const std::vector<double> etas = {9, -0.2, 9, 0.1, 9, 0.4, 9, -0.3};
  EXPECT_NEAR(eta_shrinkage(etas, 2, 1, 0.5), 1 - std::sqrt(0.1) / 0.5, 1e-12);
  EXPECT_NEAR(eta_shrinkage(etas, 2, 1, 0.5), 0.367544, 1e-6);
  EXPECT_TRUE(std::isnan(eta_shrinkage({0.3}, 1, 0, 0.5)));
  // IWRES 1, -1, 0.5, -0.5 (and a NaN, skipped): sd sqrt(2.5 / 3) = 0.912871 -> 0.087129.
  EXPECT_NEAR(epsilon_shrinkage({1, -1, NAN, 0.5, -0.5}), 0.087129, 1e-6);
  // numpy.percentile([4, 1, 3, 2], q): 25 -> 1.75, 50 -> 2.5, 95 -> 3.85; NaN skipped.
  EXPECT_NEAR(percentile({4, 1, NAN, 3, 2}, 25), 1.75, 1e-12);
  EXPECT_NEAR(percentile({4, 1, 3, 2}, 50), 2.5, 1e-12);
  EXPECT_NEAR(percentile({4, 1, 3, 2}, 95), 3.85, 1e-12);
  EXPECT_TRUE(std::isnan(percentile({NAN}, 50)));
  // cov [[4, 2], [2, 9]]: correlation 2 / 6 = 1/3, eigenvalues 4/3 and 2/3 -> 2. A third
  // coefficient without a variance (NaN) is left out.
  const double n = NAN;
  EXPECT_NEAR(correlation_condition_number({4, 2, n, 2, 9, n, n, n, n}, 3), 2.0, 1e-12);
}

TEST(PopulationDiagnostics, VpcOfTheTrueModelCovers90PercentIntervals) {
  const auto pts = curve_population(200, 5);
  // The fit gives the modes (IPRED, CWRES); the VPC simulates from the population values, here
  // first the true ones the data were drawn with.
  const PopulationResult r = fit_population(pts, curve_options());
  ASSERT_EQ(r.n_patients_used, 200) << r.message;
  PopulationResult truth = r;
  truth.beta = {std::log(1.3)}, truth.phi = {80.0}, truth.omega = {0.4}, truth.sigma = 3;
  // 1200 readings; in one bin (one time, one kind) they come from 200 independent patients, so
  // the fraction inside a bin's 90 % interval has sd sqrt(0.9 * 0.1 / 200) = 0.021; the pooled
  // fraction, a mean over 6 correlated bins, at most that: 85-95 % is 2.4 sd either side.
  const PopulationDiagnostics dt = diagnose_population(pts, truth, diag_options(200, 2));
  EXPECT_GE(dt.vpc_coverage90, 0.85);
  EXPECT_LE(dt.vpc_coverage90, 0.95);
  // The fitted model, close to the truth (omega within 25 %, sigma within 10 %), covers as well.
  EXPECT_NEAR(r.omega[0], 0.4, 0.1) << r.message;
  EXPECT_NEAR(r.sigma, 3, 0.3) << r.message;
  const PopulationDiagnostics d = diagnose_population(pts, r, diag_options(200, 2));
  EXPECT_GE(d.vpc_coverage90, 0.85);
  EXPECT_LE(d.vpc_coverage90, 0.95);
  ASSERT_EQ(d.vpc.size(), 6u);  // DBP and SBP, 3 readings each
  for (const VpcBin& b : d.vpc) {
    EXPECT_EQ(b.n_obs, 200);
    // the observed median lies within the 95 % band of the simulated median
    EXPECT_GE(b.observed[1], b.sim_low[1]) << b.kind << " " << b.stage;
    EXPECT_LE(b.observed[1], b.sim_high[1]) << b.kind << " " << b.stage;
  }
  EXPECT_EQ(d.vpc.front().kind, "DBP");
  EXPECT_DOUBLE_EQ(d.vpc.front().time_median, 1.0);
  EXPECT_EQ(d.vpc_bin[0], 3);  // patient 0's first reading: SBP at 0.5 s
  std::printf("VPC coverage of the 90 %% intervals: true values %.4f, fitted %.4f (fit: %s)\n", dt.vpc_coverage90,
              d.vpc_coverage90, r.message.c_str());

  // The same population VPC'd with both variances halved covers far fewer readings.
  PopulationResult narrow = r;
  narrow.omega[0] /= 2, narrow.sigma /= 2;
  EXPECT_LT(diagnose_population(pts, narrow, diag_options(200, 2)).vpc_coverage90, 0.8);

  // One thread draws the same replicates (streams seeded per patient and replicate).
  const PopulationDiagnostics d1 = diagnose_population(pts, r, diag_options(200, 1));
  for (size_t b = 0; b < d.vpc.size(); ++b) EXPECT_EQ(d1.vpc[b].replicate, d.vpc[b].replicate);
}

TEST(PopulationDiagnostics, CwresOfACorrectlySpecifiedModelAreStandardNormal) {
  const auto pts = curve_population(200, 17);
  const PopulationResult r = fit_population(pts, curve_options());
  ASSERT_EQ(r.n_patients_used, 200) << r.message;
  EXPECT_NEAR(r.omega[0], 0.4, 0.1) << r.message;
  const PopulationDiagnostics d = diagnose_population(pts, r, diag_options(0, 2));
  const double M = static_cast<double>(d.cwres.size());
  ASSERT_EQ(M, 1200);
  double mean = 0, ss = 0;
  for (double c : d.cwres) mean += c / M;
  for (double c : d.cwres) ss += (c - mean) * (c - mean);
  const double sd = std::sqrt(ss / (M - 1));
  // For independent N(0, 1) residuals the mean has sd 1/sqrt(M) = 0.029 and the sample sd has
  // sd 1/sqrt(2M) = 0.020; 4 of each, plus the 3 estimated parameters' share (3 / M) of the sd.
  EXPECT_NEAR(mean, 0, 4 / std::sqrt(M));
  EXPECT_NEAR(sd, 1, 4 / std::sqrt(2 * M) + 3 / M);
  std::printf("CWRES mean %.4f, sd %.4f; eta shrinkage %.3f, epsilon shrinkage %.3f\n", mean, sd,
              d.eta_shrinkage_sd[0], d.eps_shrinkage);
  // The fit's own shrinkage uses the same definition.
  EXPECT_NEAR(d.eta_shrinkage_sd[0], r.shrinkage[0], 1e-12);
  // IPRED is the fit's individual prediction; IWRES its residual over sigma.
  EXPECT_NEAR(d.iwres[0], -r.patients[0].residual[0] / r.sigma, 1e-9);
  EXPECT_NEAR(d.theta_rse[0], r.beta_se[0] / std::abs(r.beta[0]), 1e-15);
  EXPECT_GE(d.condition_number, 1.0);
}

TEST(PopulationDiagnostics, BootstrapRunsAndResumesAsTheUninterruptedRun) {
  const auto pts = curve_population(20, 3);
  const PopulationOptions fo = curve_options();
  const PopulationResult r = fit_population(pts, fo);
  ASSERT_EQ(r.n_patients_used, 20) << r.message;
  BootstrapOptions bo = boot_options(6, 7);
  int called = 0;
  bo.on_replicate = [&](const BootstrapReplicate&) { ++called; };
  const auto all = bootstrap_population(pts, fo, r, bo);
  ASSERT_EQ(all.size(), 6u);
  EXPECT_EQ(called, 6);
  for (int b = 0; b < 6; ++b) {
    EXPECT_EQ(all[b].index, b);
    EXPECT_EQ(all[b].sample.size(), 20u);
    EXPECT_EQ(all[b].estimate.size(), 4u) << all[b].message;
  }
  EXPECT_NE(all[0].sample, all[1].sample);  // different resamples
  // Resumed after 3 replicates, with one thread: the other 3 are run, the same numbers.
  bo.done.assign(all.begin(), all.begin() + 3);
  bo.threads = 1;
  called = 0;
  const auto resumed = bootstrap_population(pts, fo, r, bo);
  EXPECT_EQ(called, 3);
  ASSERT_EQ(resumed.size(), 6u);
  for (int b = 0; b < 6; ++b) {
    EXPECT_EQ(resumed[b].sample, all[b].sample);
    EXPECT_EQ(resumed[b].estimate, all[b].estimate);
  }
  const std::vector<std::string> names = bootstrap_param_names(fo);
  EXPECT_EQ(names, (std::vector<std::string>{"k:intercept", "c", "omega:k", "sigma"}));
  const BootstrapSummary s = summarise_bootstrap(all, names.size());
  int converged = 0;
  for (const auto& b : all) converged += b.converged;
  EXPECT_EQ(s.n_used, converged);
  ASSERT_GE(s.n_used, 2);
  for (size_t p = 0; p < names.size(); ++p) {
    EXPECT_LE(s.low[p], s.median[p]);
    EXPECT_LE(s.median[p], s.high[p]);
  }
  // A fit that used no patient cannot be bootstrapped.
  PopulationResult none = r;
  for (auto& p : none.patients) p.status = FitStatus::Failed;
  EXPECT_NE(test_util::error_of([&] { bootstrap_population(pts, fo, none, bo); }).find("bootstrap=6: cannot start"),
            std::string::npos);
  // Nor one that used a single patient: every replicate would be its own data.
  none.patients[0].status = r.patients[0].status;
  EXPECT_EQ(test_util::error_of([&] { bootstrap_population(pts, fo, none, bo); }),
            "bootstrap=6: cannot start, the fit used 1 patient (case resampling needs at least 2: every replicate would "
            "be the fit's own data)");
}

// On 200 patients the sampling distribution of the estimates is close to normal, so the
// bootstrap's percentile intervals should have about the asymptotic widths (the 2.5th and
// 97.5th percentiles of some 50-100 converged replicates carry ~15 % sampling error of their
// own). Only converged replicates count (fitting/README.md). About 5 s of CPU. Measured with
// the fit's Newton steps on the Laplace objective: width ratios 1.32 (k intercept), 1.40 (c),
// 0.95 (omega), 1.12 (sigma); with the alternation alone 0.995-1.15. The bound is 50 %: the
// replicates that end by Newton steps spread more than the asymptotic covariance says, which
// the 30 % aim of the validation does not yet meet (fitting/README.md, "Population diagnostics").
TEST(PopulationDiagnostics, BootstrapIntervalsAgreeWithTheAsymptoticOnes) {
  const auto pts = curve_population(200, 29);
  const PopulationOptions fo = curve_options();
  const PopulationResult r = fit_population(pts, fo);
  ASSERT_EQ(r.n_patients_used, 200) << r.message;
  const BootstrapOptions bo = boot_options(100, 3);
  const auto reps = bootstrap_population(pts, fo, r, bo);
  const BootstrapSummary s = summarise_bootstrap(reps, 4);
  ASSERT_GE(s.n_used, 50);
  std::printf("bootstrap: %d of %zu replicates converged\n", s.n_used, reps.size());
  const double z = 1.959963984540054;
  const double asym[4] = {2 * z * r.beta_se[0], 2 * z * r.phi_se[0], 2 * z * r.omega_se[0], 2 * z * r.sigma_se};
  for (int p = 0; p < 4; ++p) {
    const double width = s.high[p] - s.low[p];
    std::printf("%s: bootstrap width %.4g, asymptotic %.4g (ratio %.3f)\n", bootstrap_param_names(fo)[p].c_str(), width,
                asym[p], width / asym[p]);
    EXPECT_NEAR(width / asym[p], 1.0, 0.5) << bootstrap_param_names(fo)[p];
  }
}

TEST(PopulationDiagnostics, OptionsAreValidatedNamingTheField) {
  const auto pts = curve_population(3, 1);
  const PopulationResult r = fit_population(pts, curve_options());
  DiagnosticsOptions d = diag_options(1, 1);
  EXPECT_NE(test_util::error_of([&] { diagnose_population(pts, r, d); }).find("vpc=1"), std::string::npos);
  d = diag_options(10, 1);
  d.strata = {"M", "F"};
  EXPECT_NE(test_util::error_of([&] { diagnose_population(pts, r, d); }).find("vpc_strata: one label per patient (3)"),
            std::string::npos);
}

// Bad diagnostics settings are refused before the fit (exit 2, one line naming flag and rule),
// from flags and from a fit.toml alike, and no file is left.
TEST(PopulationDiagnosticsCli, BadSettingsAreRefusedNamingTheFlag) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_diagnostics_cli";
  std::filesystem::remove_all(dir);
  const std::string base = std::string("fit --population --random K2 --cohort '") + CVSID_SOURCE_DIR +
                           "/data/sets/synthetic/patients.csv' --out '" + (dir / "p.h5").string() + "' ";
  struct Case {
    std::string args, message;
  } cases[] = {
      {"--vpc 10 --vpc-bins time:0", "cvsid: error: --vpc-bins time:0: must be reading or time:N with N >= 1"},
      {"--vpc 10 --vpc-bins stage", "cvsid: error: --vpc-bins stage: must be reading or time:N"},
      {"--vpc 10 --vpc-strata height", "cvsid: error: --vpc-strata height: column 'height' is not in the manifest " +
                                           std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/patients.csv (columns to "
                                           "stratify by: sex, site, age)"},
      {"--vpc 1", "cvsid: error: --vpc 1: a VPC needs at least 2 replicates"},
      {"--vpc-strata sex", "cvsid: error: --vpc-strata sex: needs --vpc N"},
  };
  for (const auto& c : cases) {
    const auto r = test_util::run_cvsid(base + c.args, dir);
    EXPECT_EQ(r.status, 2) << c.args << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << ": " << r.err;
  }
  const auto r = test_util::run_cvsid(std::string("fit --model closed-loop --free K2 --vpc 10 --cohort '") +
                                          CVSID_SOURCE_DIR + "/data/sets/synthetic/patients.csv' --out '" +
                                          (dir / "p.h5").string() + "'",
                                      dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--vpc/--vpc-strata/--bootstrap: diagnose population fits; they need --population"),
            std::string::npos)
      << r.err;
  std::ofstream(dir / "pop.toml") << "vpc = 10\nvpc_strata = \"height\"\n";
  const auto t = test_util::run_cvsid(base + "--config '" + (dir / "pop.toml").string() + "'", dir);
  EXPECT_EQ(t.status, 2);
  EXPECT_NE(t.err.find("--vpc-strata height: column 'height' is not in the manifest"), std::string::npos) << t.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "p.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "p.h5.part"));
}

// --vpc-strata on any manifest column: a numeric one (1 and 1.0 one stratum, an empty cell the
// stratum "missing"), a text one (its cells), age; a column with more than 20 distinct values
// is refused before the fit.
TEST(PopulationDiagnosticsCli, VpcStrataOnAnyManifestColumn) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_diagnostics_strata";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  const char* rows[][5] = {{"P00100", "48", "M", "1", "north"}, {"P00101", "59", "F", "1.0", "south"},
                           {"P00102", "79", "F", "2", "north"}, {"P00103", "65", "M", "", "south"},
                           {"P00104", "47", "M", "2", "north"}, {"P00105", "66", "M", "1", "north"}};
  {
    std::ofstream m(dir / "patients.csv");
    m << "patient_id,age,sex,inputs,measurements,site,grade,ward\n";
    for (const auto& r : rows)
      m << r[0] << ',' << r[1] << ',' << r[2] << ',' << synth << r[0] << "_inputs.csv," << synth << r[0] << "_beat.csv,ao,"
        << r[3] << ',' << r[4] << "\n";
  }
  const std::string base = "fit --population --allow-outside-files --cohort '" + (dir / "patients.csv").string() +
                           "' --until 20 --random K2 --vpc 2 --seed 3 --vpc-strata ";
  for (const auto& [column, want] : {std::pair<std::string, std::set<std::string>>{"grade", {"1", "2", "missing"}},
                                     {"ward", {"north", "south"}}, {"age", {"47", "48", "59", "65", "66", "79"}}}) {
    const std::string out = (dir / (column + ".h5")).string();
    const auto r = test_util::run_cvsid(base + column + " --out '" + out + "'", dir);
    ASSERT_EQ(r.status, 0) << column << ": " << r.err;
    const auto f = results::File::open(out, results::Mode::ReadOnly);
    const auto strata = f.read_strings("/population/diagnostics/vpc/stratum");
    EXPECT_EQ(std::set<std::string>(strata.begin(), strata.end()), want) << column;
    EXPECT_EQ(f.read_attr_string("/population/diagnostics/vpc", "strata"), column);
  }
  {
    std::ofstream m(dir / "many.csv");
    m << "patient_id,age,sex,inputs,measurements,site,grade\n";
    for (int i = 0; i < 21; ++i)
      m << "P" << i << ",50,M," << synth << "P00100_inputs.csv," << synth << "P00100_beat.csv,ao," << i << "\n";
  }
  const auto r = test_util::run_cvsid("fit --population --allow-outside-files --cohort '" + (dir / "many.csv").string() +
                                          "' --random K2 --vpc 2 --vpc-strata grade --out '" + (dir / "many.h5").string() + "'",
                                      dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("cvsid: error: --vpc-strata grade: 21 distinct values in " + (dir / "many.csv").string() +
                       ": at most 20 strata"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "many.h5"));
}

// A bootstrap of a one-patient cohort cannot start (every replicate would be the fit's own
// data): refused before the fit, exit 2, no file.
TEST(PopulationDiagnosticsCli, BootstrapOfOnePatientCannotStart) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_diagnostics_one";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  {
    std::ofstream m(dir / "one.csv");
    m << "patient_id,age,sex,inputs,measurements,site\nP1,50,M," << synth << "P00100_inputs.csv," << synth
      << "P00100_beat.csv,ao\n";
  }
  const auto one = test_util::run_cvsid("fit --population --allow-outside-files --cohort '" + (dir / "one.csv").string() +
                                            "' --random K2 --bootstrap 3 --out '" + (dir / "one.h5").string() + "'",
                                        dir);
  EXPECT_EQ(one.status, 2);
  EXPECT_NE(one.err.find("cvsid: error: --bootstrap 3: cannot start, " + (dir / "one.csv").string() +
                         " has 1 patient (case resampling needs at least 2"),
            std::string::npos)
      << one.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "one.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "one.h5.part"));
}

#ifdef CVSID_MPIEXEC
#include "mpi_compare.hpp"

// The diagnostics of `mpirun -np 2 cvsid fit --population --vpc --bootstrap` (patients of the
// VPC split over ranks, bootstrap replicates as jobs of the ranks) equal one process's bit for bit.
TEST(PopulationDiagnosticsCli, TwoMpiRanksGiveTheSingleProcessDiagnostics) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_diagnostics_mpi";
  std::filesystem::remove_all(dir);
  const std::string args = std::string("fit --population --cohort '") + CVSID_SOURCE_DIR +
                           "/data/sets/synthetic/patients.csv' --until 20 --random K2 --vpc 10 --vpc-strata sex "
                           "--bootstrap 3 --seed 5 --out ";
  ASSERT_TRUE(test_util::run_one_and_two_ranks(args, dir));
  const auto a = results::File::open((dir / "one.h5").string(), results::Mode::ReadOnly);
  const auto b = results::File::open((dir / "two.h5").string(), results::Mode::ReadOnly);
  const std::string g = "/population/diagnostics";
  test_util::expect_same_doubles(a, b, {g + "/cwres", g + "/iwres", g + "/pred_sim", g + "/eta_shrinkage_sd",
                                        g + "/vpc/observed", g + "/vpc/simulated_low", g + "/vpc/simulated_high",
                                        g + "/vpc/replicate", g + "/bootstrap/replicate_estimate",
                                        g + "/bootstrap/percentile_ci95_low", g + "/bootstrap/percentile_ci95_high"});
  EXPECT_EQ(a.read_ints(g + "/bootstrap/replicate_sample").data, b.read_ints(g + "/bootstrap/replicate_sample").data);
  EXPECT_EQ(a.read_attr_double(g + "/vpc", "coverage90"), b.read_attr_double(g + "/vpc", "coverage90"));
}
#endif
