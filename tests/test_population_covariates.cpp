// Population-fit covariates from manifest columns (studies/population_covariates.hpp):
//   - a population of patient means measured 4 times each, the mean rising 0.04 per unit of a
//     made-up manifest column `weight`: the fitted slope equals the closed-form ML estimate
//     (balanced design, patient-level covariate: GLS = OLS of the patient means on the centred
//     column, for any variances) and lies within 3 standard errors of the true 0.04;
//   - the centring rules (median of a continuous column, none for a 0/1 column, formulas as
//     written) against values computed here from the manifest;
//   - a missing, non-numeric or constant column is a one-line error naming column and rule; an
//     empty cell excludes that patient with the reason (also through `cvsid fit --population`).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "base/error.hpp"
#include "base/format.hpp"
#include "data/cohort.hpp"
#include "fitting/population.hpp"
#include "results/h5file.hpp"
#include "studies/population_covariates.hpp"
#include "test_util.hpp"

using namespace cvsid;
using cvsid::shortest;
using test_util::error_of;

namespace {

// Readings y_j = psi, psi the patient's log-mean parameter (no shared parameter): the model of a
// patient-level mean measured n times.
class MeanModel final : public fitting::PatientModel {
 public:
  explicit MeanModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.assign(y_.size(), 0.0);
    jac.assign(y_.size(), 1.0);
    for (size_t j = 0; j < y_.size(); ++j) r[j] = p[0] - y_[j];
    return true;
  }

 private:
  std::vector<double> y_;
};

// A manifest of n patients with the extra columns given per patient (cells as text).
data::Cohort manifest(const std::string& header_extra, const std::vector<std::string>& cells) {
  std::ostringstream s;
  s << "patient_id,age,sex,inputs,measurements,site," << header_extra << "\n";
  for (size_t i = 0; i < cells.size(); ++i)
    s << "P" << i << "," << 40 + i % 30 << "," << (i % 3 ? 'M' : 'F') << ",a.csv,b.csv,ao," << cells[i] << "\n";
  return data::parse_cohort(s.str(), "m.csv", "");
}

}  // namespace

TEST(PopulationCovariates, KnownSlopeOnAManifestColumnIsRecovered) {
  const int N = 60, n = 4;
  const double slope = 0.04, intercept = 2.0;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> weight(50, 110);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<double> w(N);
  std::vector<std::string> cells;
  for (int i = 0; i < N; ++i) w[i] = std::round(weight(rng) * 10) / 10, cells.push_back(shortest(w[i]));
  const data::Cohort c = manifest("weight", cells);
  const studies::PopulationCovariates cov("a: weight", {"a"}, "a", c);

  // Centred at the median of the column (even N: the mean of the two middle values).
  std::vector<double> sorted = w;
  std::sort(sorted.begin(), sorted.end());
  const double med = 0.5 * (sorted[N / 2 - 1] + sorted[N / 2]);
  ASSERT_EQ(cov.terms(0).size(), 1u);
  EXPECT_EQ(cov.terms(0)[0].label, "weight");
  EXPECT_EQ(cov.terms(0)[0].formula.text(), "weight - " + shortest(med));
  EXPECT_EQ(cov.n_coefficients(), 2u);

  std::vector<fitting::PopulationPatient> pts;
  std::vector<double> ybar(N, 0.0);
  for (int i = 0; i < N; ++i) {
    const std::vector<double> X = cov.design(i);
    ASSERT_EQ(X.size(), 2u);
    EXPECT_EQ(X[0], 1.0);
    EXPECT_DOUBLE_EQ(X[1], w[i] - med);
    const double a = intercept + slope * (w[i] - med) + 0.3 * z(rng);
    std::vector<double> y;
    for (int j = 0; j < n; ++j) y.push_back(a + 0.2 * z(rng)), ybar[i] += y.back() / n;
    pts.push_back({[y] { return std::make_unique<MeanModel>(y); }, X});
  }
  // One random parameter, no shared one; tight tolerances so the estimate meets the closed form.
  fitting::PopulationOptions o;
  o.random_names = {"a"}, o.beta_names = {"a:intercept", "a:weight"}, o.beta0 = {0.0, 0.0};
  o.omega0 = {1.0}, o.sigma0 = 1.0, o.psi_lo = {-100}, o.psi_hi = {100};
  o.param_tolerance = 1e-4, o.ll_tolerance = 1e-8;
  const fitting::PopulationResult r = fitting::fit_population(pts, o);
  ASSERT_TRUE(r.converged) << r.message;

  // OLS of the patient means on (1, weight - median): the ML fixed effects of this design.
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (int i = 0; i < N; ++i) {
    const double x = w[i] - med;
    sx += x, sy += ybar[i], sxx += x * x, sxy += x * ybar[i];
  }
  const double b1 = (N * sxy - sx * sy) / (N * sxx - sx * sx), b0 = (sy - b1 * sx) / N;
  EXPECT_NEAR(r.beta[1], b1, 1e-6);
  EXPECT_NEAR(r.beta[0], b0, 1e-6);
  EXPECT_LT(std::abs(r.beta[1] - slope), 3 * r.beta_se[1]) << r.beta[1] << " +- " << r.beta_se[1];
  EXPECT_GT(r.beta_se[1], 0);
}

TEST(PopulationCovariates, CentringRulesAndFormulasOverColumns) {
  const data::Cohort c = manifest("smoker,thalach,thalrest", {"0,150,60", "1,170,70", "1,160,80", "0,140,50"});
  const studies::PopulationCovariates cov("a: smoker, thalach, (thalach - thalrest) / 10, age, sex; b: thalrest", {"a", "b"},
                                          "a,b", c);
  ASSERT_EQ(cov.terms(0).size(), 5u);
  EXPECT_EQ(cov.terms(0)[0].formula.text(), "smoker");          // 0/1: an indicator, not centred
  EXPECT_EQ(cov.terms(0)[1].formula.text(), "thalach - 155");   // median of 140, 150, 160, 170
  EXPECT_EQ(cov.terms(0)[3].formula.text(), "age - 40");
  EXPECT_EQ(cov.terms(1)[0].formula.text(), "thalrest - 65");
  // Patient 1: smoker 1, thalach 170, thalrest 70, age 41, male.
  EXPECT_EQ(cov.value(1, 0, 0), 1.0);
  EXPECT_EQ(cov.value(1, 0, 1), 15.0);
  EXPECT_DOUBLE_EQ(cov.value(1, 0, 2), 10.0);
  EXPECT_EQ(cov.value(1, 0, 3), 1.0);
  EXPECT_EQ(cov.value(1, 0, 4), 0.0);
  EXPECT_EQ(cov.value(0, 0, 4), 1.0);  // patient 0 is a woman
  // Design: 2 random parameters x (1 + 5) + (1 + 1) coefficients; b's row holds its block only.
  const std::vector<double> X = cov.design(1);
  ASSERT_EQ(X.size(), 2u * 8u);
  EXPECT_EQ(std::vector<double>(X.begin(), X.begin() + 8), (std::vector<double>{1, 1, 15, 10, 1, 0, 0, 0}));
  EXPECT_EQ(std::vector<double>(X.begin() + 8, X.end()), (std::vector<double>{0, 0, 0, 0, 0, 0, 1, 5}));
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(cov.missing(i), "");
}

TEST(PopulationCovariates, BadColumnsAreOneLineErrorsAndEmptyCellsExcludeThePatient) {
  const data::Cohort c = manifest("weight,database,visits", {"70,cleveland,3", "80,cleveland,3", ",hungarian,3"});
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: height", {"K2"}, "K2", c); }),
            "--covariates K2: \"height\": m.csv: column 'height' is not in the manifest (extra columns: weight, database, "
            "visits)");
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: database", {"K2"}, "K2", c); }),
            "m.csv:2: column database='cleveland' is not a number (a covariate of --covariates K2 must be numeric)");
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: visits", {"K2"}, "K2", c); }),
            "--covariates K2: term visits (visits - 3) is constant (0 in all 3 patients with a value in m.csv): its "
            "coefficient cannot be estimated");
  // A formula naming a non-numeric column is refused alike; an unknown name lists the known ones.
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: database * 2", {"K2"}, "K2", c); }),
            "m.csv:2: column database='cleveland' is not a number (a covariate of --covariates K2 must be numeric)");
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: weight +", {"K2"}, "K2", c); }),
            "--covariates K2: \"weight +\" at character 9: expected a number, a name or '('");
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("T1: weight", {"K2"}, "K2", c); }),
            "--covariates T1: weight: T1 is not a random-effect parameter (--random K2)");
  // P0 (F) and P1 (M) have a weight, so `sex` and weight vary among them; P2 has none and is
  // excluded with the reason.
  const studies::PopulationCovariates cov("K2: weight, sex", {"K2"}, "K2", c);
  EXPECT_EQ(cov.missing(0), "");
  EXPECT_EQ(cov.missing(2), "covariate weight: empty cell at m.csv:4");
  EXPECT_TRUE(std::isnan(cov.value(2, 0, 0)));
  EXPECT_EQ(cov.design(2), (std::vector<double>{1, 0, 0}));
  EXPECT_EQ(cov.terms(0)[0].formula.text(), "weight - 75");  // median of the non-empty cells
  // A single-sex subset makes `sex` constant among the patients that are used.
  const data::Cohort men = manifest("weight", {"", "70", "80"});  // P0 (the woman) has no weight
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: weight, sex", {"K2"}, "K2", men); }),
            "--covariates K2: term sex (sex_female) is constant (0 in all 2 patients with a value in m.csv): its "
            "coefficient cannot be estimated");
  // A column named like a built-in covariate, or a case-only variant of a manifest column.
  EXPECT_EQ(error_of([&] { studies::PopulationCovariates("K2: age", {"K2"}, "K2", manifest("sex_female", {"1", "0"})); }),
            "m.csv: column sex_female: an extra column may not be named like the built-in covariate sex_female (1 for "
            "women, from the sex column)");
  EXPECT_EQ(studies::PopulationCovariates("", {"K2"}, "K2", manifest("sex_female", {"1", "0"})).n_coefficients(), 1u);
  EXPECT_NE(error_of([&] { manifest("Sigma_mmHg", {"1"}); }).find("m.csv:1: unexpected column 'Sigma_mmHg' (did you mean sigma_mmHg?"),
            std::string::npos);
}

TEST(PopulationCovariatesCli, ManifestColumnsReachTheFitAndBadOnesAreRefused) {
  // The bundled synthetic cohort (6 patients) with a made-up numeric column `weight` (patient 6's
  // cell empty) and a text column, beat readings of the first 20 s.
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_population_covariates_cli";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string synth = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/";
  {
    std::ofstream m(dir / "patients.csv");
    m << "patient_id,age,sex,inputs,measurements,site,weight,ward\n";
    const char* rows[][4] = {{"P00100", "48", "M", "81"}, {"P00101", "59", "F", "64"}, {"P00102", "79", "F", "70"},
                             {"P00103", "65", "M", "92"}, {"P00104", "47", "M", "77"}, {"P00105", "66", "M", ""}};
    for (const auto& r : rows)
      m << r[0] << ',' << r[1] << ',' << r[2] << ',' << synth << r[0] << "_inputs.csv," << synth << r[0] << "_beat.csv,ao,"
        << r[3] << ",north\n";
  }
  const std::string base = "fit --population --allow-outside-files --cohort '" + (dir / "patients.csv").string() + "' --until 20 --random K2 --out '" +
                           (dir / "p.h5").string() + "' --covariates ";
  const auto bad = test_util::run_cvsid(base + "'K2: ward'", dir);
  EXPECT_EQ(bad.status, 2) << bad.err;
  EXPECT_NE(bad.err.find("cvsid: error: " + (dir / "patients.csv").string() +
                         ":2: column ward='north' is not a number (a covariate of --covariates K2 must be numeric)"),
            std::string::npos)
      << bad.err;
  const auto absent = test_util::run_cvsid(base + "'K2: height'", dir);
  EXPECT_EQ(absent.status, 2);
  EXPECT_NE(absent.err.find("column 'height' is not in the manifest (extra columns: weight, ward)"), std::string::npos) << absent.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "p.h5"));

  const auto r = test_util::run_cvsid("--threads 2 " + base + "'K2: weight'", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto f = results::File::open((dir / "p.h5").string(), results::Mode::ReadOnly);
  EXPECT_EQ(f.read_strings("/population/theta_names"), (std::vector<std::string>{"K2:intercept", "K2:weight"}));
  EXPECT_EQ(f.read_strings("/population/theta_term").at(1), "weight - 77");  // median of 64, 70, 77, 81, 92
  EXPECT_EQ(f.read_attr_int("/population", "n_patients_used"), 5);
  const auto status = f.read_ints("/population/patients/status").data;
  const auto message = f.read_strings("/population/patients/message");
  EXPECT_EQ(status.at(5), 2);
  EXPECT_EQ(message.at(5), "excluded: covariate weight: empty cell at " + (dir / "patients.csv").string() + ":7");
  for (size_t i = 0; i < 5; ++i) EXPECT_NE(status.at(i), 2) << message.at(i);
}
