// Validation of population fits on model D (fitting/README.md "Population fits", validation):
// the CI-sized version of `data/sets/population/generate.py --correlated` (tests/population_synth.hpp:
// 60 s protocol, two cuff readings per patient, noise 5 mmHg), K2 and k_w random, each sd 0.3,
// correlation 0.5, ln K2 with its age and sex effects. The fit with a full Omega (`--omega
// full`) recovers every value within its 95 % interval; the sds within the bound stated in the
// test (the full-size, 200-patient run and its numbers: fitting/README.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/models/closed_loop.hpp"
#include "fitting/population.hpp"
#include "population_synth.hpp"

using namespace cvsid;
using namespace cvsid::fitting;

TEST(PopulationValidation, ModelDCorrelatedK2AndKwAreRecoveredWithAFullOmega) {
  test_synth::Truth truth;
  truth.theta_sex = -0.3;
  truth.omega_kw = 0.3;
  truth.correlation = 0.5;
  const int n = 60;
  const auto pop = test_synth::population(n, truth, 20261222);
  std::vector<double> p;
  for (const auto& q : models::ClosedLoop::params()) p.push_back(q.value);
  std::vector<PopulationPatient> pts;
  for (const auto& s : pop)
    pts.push_back({[&s, p] { return make_problem_model(test_synth::problem(s), p, {models::ClosedLoop::K2, models::ClosedLoop::k_w}); },
                   {1.0, s.age - 40, s.female, 0.0, 0.0, 0.0, 0.0, 1.0}});
  PopulationOptions o;
  o.random_names = {"K2", "k_w"};
  o.beta_names = {"K2:intercept", "K2:age", "K2:sex", "k_w:intercept"};
  o.beta0 = {std::log(0.48), 0, 0, std::log(3.25)};
  o.omega0 = {0.5, 0.5};
  o.omega_block = {0, 0};  // --omega full
  o.psi_lo = {std::log(0.48 / 100), std::log(3.25 / 100)};
  o.psi_hi = {std::log(0.48 * 100), std::log(3.25 * 100)};
  o.threads = 2;
  const PopulationResult r = fit_population(pts, o);
  std::printf("n %d: K2:age %.4f (se %.4f), K2:sex %.3f (se %.3f), k_w:intercept %.3f (se %.3f), omega K2 %.3f (se %.3f), "
              "omega k_w %.3f (se %.3f), correlation %.3f (se %.3f), sigma %.2f (se %.2f), shrinkage %.2f %.2f, "
              "%d iterations, %ld runs, %.0f s\n",
              n, r.beta[1], r.beta_se[1], r.beta[2], r.beta_se[2], r.beta[3], r.beta_se[3], r.omega[0], r.omega_se[0],
              r.omega[1], r.omega_se[1], r.omega_corr[1], r.omega_corr_se[1], r.sigma, r.sigma_se, r.shrinkage[0],
              r.shrinkage[1], r.outer_iterations, r.simulations, r.wall_s);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.n_patients_used, n);
  const double beta_true[] = {truth.theta0, truth.theta_age, truth.theta_sex, std::log(truth.k_w0)};
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(r.beta[k], beta_true[k], 1.96 * r.beta_se[k]) << o.beta_names[k];
  for (int j = 0; j < 2; ++j) {
    EXPECT_NEAR(r.omega[j], 0.3, 1.96 * r.omega_se[j]) << o.random_names[j];
    EXPECT_NEAR(r.omega[j], 0.3, 0.25 * 0.3) << o.random_names[j];
  }
  EXPECT_NEAR(r.omega_corr[1], truth.correlation, 1.96 * r.omega_corr_se[1]);
  EXPECT_NEAR(r.sigma, truth.noise, 1.96 * r.sigma_se);
}

namespace {

// y_j = psi_a + 0.1 j: the readings depend on the first random parameter only; the second (b)
// enters nothing, like an exercise parameter on readings at rest.
class OneParameterModel final : public PatientModel {
 public:
  explicit OneParameterModel(std::vector<double> y) : y_(std::move(y)) {}
  bool eval(const std::vector<double>& p, std::vector<double>& r, std::vector<double>& jac, std::string&) const override {
    r.clear();
    jac.clear();
    for (size_t j = 0; j < y_.size(); ++j) {
      r.push_back(p[0] + 0.1 * static_cast<double>(j) - y_[j]);
      jac.push_back(1.0);
      jac.push_back(0.0);
    }
    return true;
  }

 private:
  std::vector<double> y_;
};

}  // namespace

// A random effect on a parameter the readings do not depend on is named in the fit's message,
// without a standard error (its sd is not an estimate); the informative one is estimated.
TEST(PopulationValidation, RandomEffectWithoutInformationIsNamed) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<PopulationPatient> pts;
  for (int i = 0; i < 30; ++i) {
    const double a = 1 + 0.5 * z(rng);
    std::vector<double> y;
    for (int j = 0; j < 4; ++j) y.push_back(a + 0.1 * j + 0.2 * z(rng));
    pts.push_back({[y] { return std::make_unique<OneParameterModel>(y); }, {1, 0, 0, 1}});
  }
  PopulationOptions o;
  o.random_names = {"a", "b"};
  o.beta_names = {"a:intercept", "b:intercept"};
  o.beta0 = {0, 0};
  o.omega0 = {1, 0.5};
  o.sigma0 = 1;
  o.psi_lo = {-100, -100};
  o.psi_hi = {100, 100};
  const PopulationResult r = fit_population(pts, o);
  EXPECT_NE(r.message.find("b: random effect without information in the readings (they do not depend on it): its sd "),
            std::string::npos)
      << r.message;
  EXPECT_EQ(r.message.find("a: random effect without information"), std::string::npos) << r.message;
  EXPECT_TRUE(std::isnan(r.omega_se[1]));
  EXPECT_TRUE(std::isfinite(r.omega_se[0]));
  EXPECT_NEAR(r.omega[0], 0.5, 3 * r.omega_se[0]);  // the truth of the simulation
}
