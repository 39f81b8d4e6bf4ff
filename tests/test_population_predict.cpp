// `cvsid fit --population --predict-from F.h5` (fitting/population_predict.hpp): a cohort evaluated at
// the population values of an earlier fit, without refitting them.
//   - on the fit's own cohort the prediction returns the fit's values unchanged and its -2LL and
//     modes (the same objective at the same values; within the modes' precision);
//   - on part of the cohort the values stay the file's and each patient's mode is the one the
//     fit gave that patient (a mode depends on the population values and its own readings only;
//     a refit on fewer patients would move both);
//   - a population model that differs from the file's (a covariate term, a centre taken from
//     another cohort's median) and options that would refit are one-line errors, exit 2.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "results/h5file.hpp"
#include "test_util.hpp"

using namespace cvsid;

namespace {

// A folder of the running test's own (ctest may run the tests of this file at once).
const std::filesystem::path& dir() {
  static const std::filesystem::path d = [] {
    const std::filesystem::path p = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_predict" /
                                    ::testing::UnitTest::GetInstance()->current_test_info()->name();
    std::filesystem::remove_all(p);
    std::filesystem::create_directories(p);
    return p;
  }();
  return d;
}

// The bundled synthetic cohort's first `n` patients with a made-up numeric column `weight`.
std::string manifest(const std::string& name, int n) {
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  const char* rows[][4] = {{"P00100", "48", "M", "81"}, {"P00101", "59", "F", "64"}, {"P00102", "79", "F", "70"},
                           {"P00103", "65", "M", "92"}, {"P00104", "47", "M", "77"}, {"P00105", "66", "M", "73"}};
  const std::filesystem::path path = dir() / name;
  std::ofstream m(path);
  m << "patient_id,age,sex,inputs,measurements,site,weight\n";
  for (int i = 0; i < n; ++i)
    m << rows[i][0] << ',' << rows[i][1] << ',' << rows[i][2] << ',' << synth << rows[i][0] << "_inputs.csv," << synth
      << rows[i][0] << "_beat.csv,ao," << rows[i][3] << "\n";
  return path.string();
}

// cvsid fit --population on the first 20 s (three beat readings a patient) of `cohort`.
test_util::CliRun population(const std::string& cohort, const std::string& covariates, const std::string& out,
                             const std::string& extra = "") {
  return test_util::run_cvsid("--threads 2 fit --population --allow-outside-files --cohort '" + cohort +
                                  "' --until 20 --random K2 --covariates '" + covariates + "' --out '" +
                                  (dir() / out).string() + "' " + extra,
                              dir());
}

struct Pop {
  std::vector<std::string> ids;
  std::vector<double> theta, omega, sigma, eta, eta_se;
  double m2ll = 0;
  std::int64_t outer = 0, used = 0;
  std::string message;
};
Pop read(const std::string& name) {
  const auto f = results::File::open((dir() / name).string(), results::Mode::ReadOnly);
  Pop p;
  p.ids = f.read_strings("/population/patients/patient_id");
  p.theta = f.read_doubles("/population/theta").data;
  p.omega = f.read_doubles("/population/omega").data;
  p.sigma = f.read_doubles("/population/sigma_mmHg").data;
  p.eta = f.read_doubles("/population/patients/eta").data;
  p.eta_se = f.read_doubles("/population/patients/eta_se").data;
  p.m2ll = f.read_attr_double("/population", "m2ll");
  p.outer = f.read_attr_int("/population", "outer_iterations");
  p.used = f.read_attr_int("/population", "n_patients_used");
  p.message = f.read_attr_string("/population", "message");
  return p;
}

}  // namespace

TEST(PopulationPredict, OwnCohortKeepsTheValuesAndReproducesTheLikelihoodAndModes) {
  const std::string all = manifest("all.csv", 6);
  const auto fit = population(all, "K2: age", "fit.h5");
  ASSERT_EQ(fit.status, 0) << fit.err;
  const auto pred = population(all, "K2: age", "own.h5", "--predict-from '" + (dir() / "fit.h5").string() + "'");
  ASSERT_EQ(pred.status, 0) << pred.err;
  const Pop f = read("fit.h5"), p = read("own.h5");
  ASSERT_GT(f.outer, 0);
  EXPECT_EQ(p.outer, 0);  // no outer iteration: nothing was refitted
  EXPECT_EQ(p.theta, f.theta);
  ASSERT_EQ(p.omega.size(), f.omega.size());
  for (size_t j = 0; j < f.omega.size(); ++j) EXPECT_NEAR(p.omega[j], f.omega[j], 1e-12 * f.omega[j]);  // via its log
  EXPECT_NEAR(p.sigma.at(0), f.sigma.at(0), 1e-12 * f.sigma.at(0));
  EXPECT_NE(p.message.find("population values of " + (dir() / "fit.h5").string() + " (not fitted to this cohort)"),
            std::string::npos)
      << p.message;
  // The modes start at eta = 0 and stop within half the parameter tolerance (0.005) in
  // conditional sds of the fit's; the -2LL differs by the modes' precision (1.25e-5 each).
  EXPECT_NEAR(p.m2ll, f.m2ll, 0.01);
  ASSERT_EQ(p.eta.size(), f.eta.size());
  for (size_t i = 0; i < f.eta.size(); ++i) EXPECT_NEAR(p.eta[i], f.eta[i], 0.02 * f.eta_se[i]) << f.ids[i];
}

TEST(PopulationPredict, PartOfTheCohortGetsTheFitsModesAtTheFilesValues) {
  const std::string all = manifest("all.csv", 6), four = manifest("four.csv", 4);
  ASSERT_EQ(population(all, "K2: age", "fit.h5").status, 0);
  const auto pred = population(four, "K2: age", "four.h5", "--predict-from '" + (dir() / "fit.h5").string() + "'");
  ASSERT_EQ(pred.status, 0) << pred.err;
  const Pop f = read("fit.h5"), p = read("four.h5");
  EXPECT_EQ(p.used, 4);
  EXPECT_EQ(p.theta, f.theta);
  ASSERT_EQ(p.eta.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(p.ids[i], f.ids[i]);
    EXPECT_NEAR(p.eta[i], f.eta[i], 0.02 * f.eta_se[i]) << f.ids[i];
  }
  // A refit of the four would not keep the six patients' values: theirs moves.
  const auto refit = population(four, "K2: age", "four_refit.h5");
  ASSERT_EQ(refit.status, 0) << refit.err;
  EXPECT_GT(std::abs(read("four_refit.h5").theta.at(0) - f.theta.at(0)), 1e-6);
}

TEST(PopulationPredict, AnotherModelOrARefittingOptionIsRefused) {
  const std::string all = manifest("all.csv", 6), four = manifest("four.csv", 4);
  ASSERT_EQ(population(all, "K2: age", "fit.h5").status, 0);
  const std::string from = (dir() / "fit.h5").string();
  const std::string pf = "--predict-from '" + from + "'";
  const auto sex = population(all, "K2: age, sex", "x.h5", pf);
  EXPECT_EQ(sex.status, 2);
  EXPECT_NE(sex.err.find("cvsid: error: " + from +
                         ": --predict-from: population parameter 3 is none in the file but 'K2:sex' here"),
            std::string::npos)
      << sex.err;
  // weight is centred at each cohort's median: 75 of the six, 75.5 of the first four.
  ASSERT_EQ(population(all, "K2: weight", "w.h5").status, 0);
  const auto centre = population(four, "K2: weight", "x.h5", "--predict-from '" + (dir() / "w.h5").string() + "'");
  EXPECT_EQ(centre.status, 2);
  EXPECT_NE(centre.err.find("term 2 is 'weight - 75' in the file but 'weight - 75.5' here"), std::string::npos)
      << centre.err;
  for (const std::string opt : {"--bootstrap 10", "--candidates 'K2,k_v'", "--laplace-check"}) {
    const auto r = population(all, "K2: age", "x.h5", pf + " " + opt);
    EXPECT_EQ(r.status, 2) << opt;
    EXPECT_NE(r.err.find("cvsid: error: --predict-from " + from + ": "), std::string::npos) << opt << ": " << r.err;
  }
  const auto alone = test_util::run_cvsid("fit --cohort '" + all + "' --allow-outside-files --model closed-loop --free K2 " +
                                              pf + " --out '" + (dir() / "x.h5").string() + "'",
                                          dir());
  EXPECT_EQ(alone.status, 2);
  EXPECT_NE(alone.err.find("--predict-from: needs --population"), std::string::npos) << alone.err;
  EXPECT_FALSE(std::filesystem::exists(dir() / "x.h5"));
}
