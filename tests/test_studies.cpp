// Parameter studies (studies/, results/study_io, `cvsid study`). Sources of the numbers:
//   Sobol sequence   Joe & Kuo's direction numbers (new-joe-kuo-6.21201): points 1..8 in 5
//                    dimensions as their reference generator (Gray-code order) lists them; the same
//                    values are SciPy 1.10's qmc.Sobol(5, scramble=False) rows 1..8.
//   Ishigami         f = sin x1 + a sin^2 x2 + b x3^4 sin x1, x ~ U(-pi, pi)^3, a = 7, b = 0.1:
//                    S1 = 0.3139, 0.4424, 0; ST = 0.5576, 0.4424, 0.2437 (Ishigami & Homma 1990;
//                    Saltelli et al. 2008, "Global Sensitivity Analysis: The Primer").
//   linear model     y = sum c_i x_i with independent x_i: S1_i = ST_i = c_i^2 Var(x_i) / sum_j
//                    c_j^2 Var(x_j); every Morris elementary effect is exactly c_i (dy/dx_i).
//   LHS              McKay et al. 1979: every column has one point in each of the M strata.
//   covariates       docs/model.md "Age and sex": K2 = K2_ref exp(-0.03 (age - 40)) f_sex, f_sex = 0.7
//                    for women under 50, else 1.
//   model D outputs  docs/model.md "Model D": at HR 80, w 0 the aorta reads about 115.6/76.5 mmHg and
//                    Emax about 1.968 mmHg/ml after 60 s.
//   resume, threads  the contract of studies/study.hpp: /study datasets bit-identical for any
//                    thread count, batch size or resume point.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <numbers>
#include <regex>
#include <set>
#include <thread>

#include "base/error.hpp"
#include "core/models/closed_loop.hpp"
#include "studies/covariates.hpp"
#include "studies/design.hpp"
#include "studies/sensitivity.hpp"
#include "studies/study.hpp"
#include "test_study_common.hpp"

extern char** environ;

namespace {

using namespace cvsid::studies;
using namespace study_test;
constexpr double pi = std::numbers::pi;

Factor uniform(const char* name, double lo, double hi) {
  Factor f;
  f.name = name;
  f.a = lo, f.b = hi;
  return f;
}

// ---- designs ---------------------------------------------------------------------------------

TEST(StudyDesign, SobolSequenceFirstPointsAreJoeKuos) {
  const double expect[8][5] = {{0.5, 0.5, 0.5, 0.5, 0.5},           {0.75, 0.25, 0.25, 0.25, 0.75},
                               {0.25, 0.75, 0.75, 0.75, 0.25},      {0.375, 0.375, 0.625, 0.875, 0.375},
                               {0.875, 0.875, 0.125, 0.375, 0.875}, {0.625, 0.125, 0.875, 0.625, 0.625},
                               {0.125, 0.625, 0.375, 0.125, 0.125}, {0.1875, 0.3125, 0.9375, 0.4375, 0.5625}};
  const auto x = sobol_points(8, 5);
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 5; ++j) EXPECT_EQ(x[i * 5 + j], expect[i][j]) << "point " << i + 1 << " dim " << j + 1;
  // Balance: the first 2^k - 1 points plus the origin put one point in every 1/2^k interval.
  const auto y = sobol_points(1023, 7);
  for (int j = 0; j < 7; ++j) {
    std::set<int> cells{0};
    for (int i = 0; i < 1023; ++i) cells.insert(static_cast<int>(y[i * 7 + j] * 1024));
    EXPECT_EQ(cells.size(), 1024u) << "dim " << j + 1;
  }
}

TEST(StudyDesign, LatinHypercubeHasOnePointPerStratumInEveryColumn) {
  const std::size_t M = 50, P = 4;
  const auto u = lhs_unit(M, P, 42);
  for (std::size_t j = 0; j < P; ++j) {
    std::set<long> strata;
    for (std::size_t i = 0; i < M; ++i) {
      ASSERT_GT(u[i * P + j], 0.0);
      ASSERT_LT(u[i * P + j], 1.0);
      strata.insert(static_cast<long>(std::floor(u[i * P + j] * M)));
    }
    EXPECT_EQ(strata.size(), M) << "column " << j;
    EXPECT_EQ(*strata.begin(), 0);
    EXPECT_EQ(*strata.rbegin(), static_cast<long>(M) - 1);
  }
  EXPECT_EQ(lhs_unit(M, P, 42), u);  // keyed streams: same seed, same design
  EXPECT_NE(lhs_unit(M, P, 43), u);
}

TEST(StudyDesign, SaltelliBlocksAndMorrisTrajectoriesHaveTheirStructure) {
  const std::size_t N = 16, P = 3;
  const auto s = saltelli_unit(N, P);
  const auto ab = sobol_points(N, 2 * P);
  ASSERT_EQ(s.size(), N * (P + 2) * P);
  for (std::size_t i = 0; i < N; ++i)
    for (std::size_t j = 0; j < P; ++j) {
      const double a = ab[i * 2 * P + j], b = ab[i * 2 * P + P + j];
      EXPECT_EQ(s[(i * (P + 2)) * P + j], a);              // A_i
      EXPECT_EQ(s[(i * (P + 2) + P + 1) * P + j], b);      // B_i
      for (std::size_t k = 0; k < P; ++k)                  // AB_i^(k): column k from B
        EXPECT_EQ(s[(i * (P + 2) + 1 + k) * P + j], j == k ? b : a);
    }
  const int levels = 4;
  const double delta = levels / (2.0 * (levels - 1));
  const std::size_t r = 20;
  const auto m = morris_unit(r, P, levels, 7);
  for (std::size_t t = 0; t < r; ++t) {
    std::set<std::size_t> moved;
    for (std::size_t k = 0; k < P; ++k) {
      const double* x0 = &m[(t * (P + 1) + k) * P];
      const double* x1 = x0 + P;
      int changes = 0;
      for (std::size_t j = 0; j < P; ++j) {
        EXPECT_NEAR(x1[j] * (levels - 1), std::round(x1[j] * (levels - 1)), 1e-12);  // on the level grid
        if (x1[j] == x0[j]) continue;
        ++changes;
        moved.insert(j);
        EXPECT_NEAR(std::abs(x1[j] - x0[j]), delta, 1e-15);
      }
      EXPECT_EQ(changes, 1);
    }
    EXPECT_EQ(moved.size(), P) << "every factor moves once per trajectory";
  }
}

TEST(StudyDesign, GridIsAFullFactorialInCOrder) {
  const int lv[] = {3, 2};
  const char cat[] = {0, 1};
  const auto u = grid_unit(lv, cat);
  const std::vector<double> expect = {0, 0.25, 0, 0.75, 0.5, 0.25, 0.5, 0.75, 1, 0.25, 1, 0.75};
  EXPECT_EQ(u, expect);
}

TEST(StudyDesign, DistributionsMapThroughTheirInverseCdf) {
  Factor f = uniform("K2", 0.3, 0.6);
  EXPECT_EQ(f.value(0), 0.3);
  EXPECT_EQ(f.value(1), 0.6);
  EXPECT_DOUBLE_EQ(f.value(0.5), 0.45);
  f.dist = Dist::LogUniform;
  f.a = 2, f.b = 8;
  EXPECT_EQ(f.value(0), 2.0);
  EXPECT_EQ(f.value(1), 8.0);
  EXPECT_NEAR(f.value(0.5), 4.0, 1e-14);  // geometric midpoint sqrt(2 * 8)
  f.dist = Dist::Normal;
  f.a = 10, f.b = 2;
  EXPECT_NEAR(f.value(0.975), 10 + 2 * 1.959963984540054, 1e-12);  // z_0.975 (standard normal tables)
  EXPECT_NEAR(f.value(0.5), 10.0, 1e-14);
  f.dist = Dist::LogNormal;
  f.a = 10, f.b = 0.5;
  EXPECT_NEAR(f.value(0.5), 10.0, 1e-13);  // median
  EXPECT_NEAR(f.value(0.8413447460685429), 10 * std::exp(0.5), 1e-9);  // Phi(1)
  f.dist = Dist::Categorical;
  f.values = {0, 1};
  EXPECT_EQ(f.value(0.25), 0.0);
  EXPECT_EQ(f.value(0.75), 1.0);
  EXPECT_EQ(f.value(1.0), 1.0);
}

// ---- sensitivity -----------------------------------------------------------------------------

TEST(StudySensitivity, SobolIndicesOfIshigamiMatchTheAnalyticValues) {
  const Factor fx[] = {uniform("x1", -pi, pi), uniform("x2", -pi, pi), uniform("x3", -pi, pi)};
  DesignSpec spec;
  spec.kind = DesignKind::Saltelli;
  spec.n = 8192;
  const Design d = make_design(spec, fx);
  ASSERT_EQ(d.M, 8192u * 5);
  std::vector<double> y(d.M);
  for (std::size_t i = 0; i < d.M; ++i) {
    const double* x = &d.values[i * 3];
    y[i] = std::sin(x[0]) + 7 * std::sin(x[1]) * std::sin(x[1]) + 0.1 * std::pow(x[2], 4) * std::sin(x[0]);
  }
  const SobolIndices s = sobol_indices(y, 8192, 3, 1, 200, 0.95, 1);
  const double S1[] = {0.3139, 0.4424, 0.0}, ST[] = {0.5576, 0.4424, 0.2437};
  for (int j = 0; j < 3; ++j) {
    EXPECT_NEAR(s.S1[j], S1[j], 0.02) << "S1 of x" << j + 1;
    EXPECT_NEAR(s.ST[j], ST[j], 0.02) << "ST of x" << j + 1;
    EXPECT_GT(s.S1_conf[j], 0.0);
    EXPECT_LT(s.S1_conf[j], 0.05);  // bootstrap half-width at N = 8192
    EXPECT_LT(s.ST_conf[j], 0.05);
  }
  // Seeded bootstrap: the same seed gives the same intervals, another seed other ones.
  EXPECT_EQ(sobol_indices(y, 8192, 3, 1, 200, 0.95, 1).S1_conf, s.S1_conf);
  EXPECT_NE(sobol_indices(y, 8192, 3, 1, 200, 0.95, 2).S1_conf, s.S1_conf);
}

TEST(StudySensitivity, LinearModelSobolIndicesAreTheVarianceShares) {
  const double c[] = {1.0, -2.0, 3.0, 0.5};
  const Factor fx[] = {uniform("a", 0, 1), uniform("b", 0, 1), uniform("c", 0, 1), uniform("d", 0, 1)};
  DesignSpec spec;
  spec.kind = DesignKind::Saltelli;
  spec.n = 4096;
  const Design d = make_design(spec, fx);
  std::vector<double> y(d.M * 2);
  for (std::size_t i = 0; i < d.M; ++i) {
    double s = 0;
    for (int j = 0; j < 4; ++j) s += c[j] * d.values[i * 4 + j];
    y[i * 2] = s;
    y[i * 2 + 1] = NAN;  // a second output that failed everywhere: NaN indices, the first unaffected
  }
  const SobolIndices s = sobol_indices(y, 4096, 4, 2, 100, 0.95, 3);
  const double sum = 1 + 4 + 9 + 0.25;
  for (int j = 0; j < 4; ++j) {
    EXPECT_NEAR(s.S1[j * 2], c[j] * c[j] / sum, 0.002) << j;  // estimator error at N = 4096: ~1e-4
    EXPECT_NEAR(s.ST[j * 2], c[j] * c[j] / sum, 0.002) << j;
    EXPECT_TRUE(std::isnan(s.S1[j * 2 + 1]));
  }
}

TEST(StudySensitivity, LinearModelMorrisMuStarIsTheAbsoluteCoefficient) {
  const double c[] = {1.5, -0.25, 40.0};
  // Different units and ranges (one log-uniform): elementary effects are per parameter unit.
  Factor fx[] = {uniform("a", 0, 10), uniform("b", -3, 3), uniform("c", 0.01, 0.02)};
  fx[0].dist = Dist::LogUniform, fx[0].a = 0.1;
  DesignSpec spec;
  spec.kind = DesignKind::Morris;
  spec.r = 12;
  spec.levels = 6;
  spec.seed = 5;
  const Design d = make_design(spec, fx);
  ASSERT_EQ(d.M, 12u * 4);
  std::vector<double> y(d.M);
  for (std::size_t i = 0; i < d.M; ++i) y[i] = 7 + c[0] * d.values[i * 3] + c[1] * d.values[i * 3 + 1] + c[2] * d.values[i * 3 + 2];
  const MorrisIndices m = morris_indices(d.unit, d.values, y, 12, 3, 1);
  for (int j = 0; j < 3; ++j) {
    EXPECT_NEAR(m.mu_star[j], std::abs(c[j]), 1e-9 * std::abs(c[j])) << j;
    EXPECT_NEAR(m.mu[j], c[j], 1e-9 * std::abs(c[j])) << j;
    EXPECT_LT(m.sigma[j], 1e-9 * std::abs(c[j])) << j;
  }
}

// ---- covariates ------------------------------------------------------------------------------

TEST(StudyCovariates, DefaultModelIsModelReferencesK2OfAgeAndSex) {
  using cvsid::models::ClosedLoop;
  const CovariateModel cm = CovariateModel::model_default(ClosedLoop::params());
  struct Case {
    double age;
    int female;
  };
  for (const Case k : {Case{40, 0}, Case{20, 0}, Case{20, 1}, Case{49, 1}, Case{50, 1}, Case{60, 0}, Case{80, 1}, Case{45.5, 1}}) {
    auto p = cvsid::default_params(ClosedLoop::params());
    p[ClosedLoop::K2] = 0.48;
    cm.apply(k.age, k.female, p);
    const double f_sex = (k.female && k.age < 50) ? 0.7 : 1.0;
    EXPECT_DOUBLE_EQ(p[ClosedLoop::K2], 0.48 * std::exp(-0.03 * (k.age - 40)) * f_sex) << k.age << " " << k.female;
  }
  auto p = cvsid::default_params(ClosedLoop::params());
  cm.apply(20, 0, p);
  EXPECT_NEAR(p[ClosedLoop::K2], 0.874617, 1e-6);  // 0.48 e^0.6; at 60 a third of it (Gribbin 1971)
  cm.apply(60, 0, p = cvsid::default_params(ClosedLoop::params()));
  EXPECT_NEAR(p[ClosedLoop::K2] / 0.874617, 0.301, 1e-3);
}

TEST(StudyCovariates, UserFormulasEvaluateAndErrorsNameTheKey) {
  using cvsid::models::ClosedLoop;
  const auto T = ClosedLoop::params();
  const CovariateModel cm(T, {{"T2", "ref + 0.1*(age-40) + 2^3^2/256 - -1 + min(K1, 3) * !sex_female"}, {"K1", "max(ref, T1) ? 1.5 : 0"}},
                          "cfg:3: covariate_model");
  auto p = cvsid::default_params(T);
  cm.apply(50, 0, p);
  EXPECT_DOUBLE_EQ(p[ClosedLoop::T2], 10 + 1 + 2 + 1 + 2);  // rules see the values before the model (K1 = 2)
  EXPECT_EQ(p[ClosedLoop::K1], 1.5);
  auto msg = [&](const char* text) {
    try {
      CovariateModel(T, {{"K2", text}}, "cfg:9: covariate_model");
    } catch (const cvsid::InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(msg("ref * agee").find("cfg:9: covariate_model.K2: \"ref * agee\" at character 7: unknown name 'agee'"), std::string::npos);
  EXPECT_NE(msg("exp(1, 2)").find("exp() takes 1 argument"), std::string::npos);
  EXPECT_NE(msg("(ref").find("expected ')'"), std::string::npos);
  EXPECT_NE(msg("ref 2").find("at character 5: unexpected '2'"), std::string::npos);
  EXPECT_THROW(CovariateModel(T, {{"K9", "1"}}, "c"), cvsid::InputError);
}

// ---- configuration ---------------------------------------------------------------------------

const std::string kBase = R"(
model = "closed-loop"
[protocol]
builtin = "rest"
duration_s = 20
[parameters]
K2 = { dist = "uniform", min = 0.3, max = 0.6 }
[design]
type = "lhs"
N = 4
[[outputs]]
kind = "peak_sbp"
)";

std::string config_error(const std::string& text) {
  try {
    parse_study_config(text, "s.toml", out_dir());
  } catch (const cvsid::InputError& e) {
    return e.what();
  }
  return "no error";
}
std::string with(std::string text, const std::string& from, const std::string& to) {
  const auto i = text.find(from);
  EXPECT_NE(i, std::string::npos) << from;
  return text.replace(i, from.size(), to);
}

TEST(StudyConfig, ErrorsNameTheKeyAndTheRule) {
  EXPECT_NO_THROW(parse_study_config(kBase, "s.toml", out_dir()));
  struct Case {
    std::string text, expect;
  };
  const Case cases[] = {
      {with(kBase, "type = \"lhs\"", "type = \"lhs\"\ntypo = 1"), "s.toml:10: design.typo: unknown key (known: type, N)"},
      {with(kBase, "K2 = {", "K9 = {"), "s.toml:7: parameters.K9: not a parameter of model closed-loop (known: K_Sao,"},
      {with(kBase, "min = 0.3, max = 0.6", "min = 0.6, max = 0.3"), "parameters.K2: min=0.6 must be < max=0.3"},
      {with(kBase, "min = 0.3", "min = -0.3"), "parameters.K2: range: K2=-0.3 must be >= 0"},
      {with(kBase, "kind = \"peak_sbp\"", "kind = \"max\"\nobservable = \"p_xx\""), "outputs[0].observable: unknown observable \"p_xx\""},
      {with(kBase, "kind = \"peak_sbp\"", "kind = \"peak_sbp\"\nwindow = \"stage9\""), "outputs[0].window: \"stage9\" is not a phase"},
      {with(kBase, "kind = \"peak_sbp\"", "kind = \"sbp\"\nat_s = 25"), "outputs[0]: reading time 25 s must lie within (0, 20]"},
      {with(kBase, "kind = \"peak_sbp\"", "kind = \"recovery_time\""), "outputs[0].kind: recovery_time needs an exercise phase"},
      {with(kBase, "type = \"lhs\"\nN = 4", "type = \"morris\"\nr = 4\nlevels = 5"), "design.levels: 5 must be even"},
      {with(kBase, "{ dist = \"uniform\", min = 0.3, max = 0.6 }", "{ dist = \"normal\", mean = 0.48, sd = 0.05 }") +
           "", "no error"},
      {with(with(kBase, "{ dist = \"uniform\", min = 0.3, max = 0.6 }", "{ dist = \"normal\", mean = 0.48, sd = 0.05 }"),
            "type = \"lhs\"\nN = 4", "type = \"grid\""), "design.type: \"grid\" needs bounded factors (uniform, log-uniform): K2 is normal"},
      {with(kBase, "duration_s = 20", "duration_s = -20"), "protocol: RestOptions: duration_s=-20 must be finite and > 0"},
      {with(kBase, "builtin = \"rest\"", "builtin = \"jog\""), "protocol.builtin: \"jog\" must be one of rest, walk, run, bruce"},
      {kBase + "[solver]\nrtol = 2\n", "solver: rtol=2: must be within [1e-14, 0.1]"},
      {kBase + "[covariates]\nsex = [\"M\", \"X\"]\n", "covariates.sex: \"X\" must be \"M\" or \"F\""},
      {kBase + "[covariates]\nage = 40\n[covariate_model]\nK2 = \"ref * agee\"\n", "covariate_model.K2: \"ref * agee\" at character 7: unknown name 'agee'"},
      {kBase + "[[outputs]]\nkind = \"peak_sbp\"\n", "outputs: two outputs are named \"peak_sbp_ao\""},
      {with(kBase, "[design]\ntype = \"lhs\"\nN = 4\n", ""), "s.toml: design: missing table [design]"},
  };
  for (const Case& k : cases) EXPECT_NE(config_error(k.text).find(k.expect), std::string::npos) << config_error(k.text) << "\nexpected: " << k.expect;
  // Through the executable: exit status 2, one line naming the key.
  const fs::path bad = write("bad.toml", with(kBase, "type = \"lhs\"", "type = \"lhs\"\ntypo = 1"));
  const CliRun r = run_cvsid("study --config '" + bad.string() + "' --out '" + (out_dir() / "bad.h5").string() + "'");
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(r.err.rfind("cvsid: error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find("design.typo: unknown key"), std::string::npos) << r.err;
}

// The resolved configuration (to_toml): every key with its value, defaults included, numbers in
// their shortest exact text; read back it is the same study (to_toml's fixpoint).
TEST(StudyConfig, ResolvedConfigurationListsEveryKeyAndReadsBackAsTheSameStudy) {
  const std::string open_loop = R"(model = "open-loop"
valves = "pressure"
seed = 7
[protocol]
duration_s = 3.5
[solver]
integrator = "cvodes"
rtol = 1e-7
[parameters]
R_Sar = { dist = "log-uniform", min = 1e8, max = 2e8, levels = 3 }
K_Sao = [4e8, 5e8]
[design]
type = "grid"
levels = 2
[[outputs]]
kind = "mean"
observable = "p_ao"
from_s = 1
to_s = 2.5
name = "mid"
[[outputs]]
kind = "sbp"
at_s = [1.5, 3]
)";
  const cvsid::studies::StudyConfig c = parse_study_config(open_loop, "s.toml", out_dir());
  EXPECT_EQ(c.resolved, to_toml(c));
  for (const char* part :
       {"# cvsid study: resolved configuration\nmodel = \"open-loop\"\nvalves = \"pressure\"\nseed = 7\noutput_dt_s = 0.001\n",
        "\n[protocol]\nduration_s = 3.5\n",
        "\n[solver]\nintegrator = \"cvodes\"\nrtol = 1e-07\natol = 1e-06\nh_max = 0.0\nmax_steps = 5000000\n",
        "\nT = 0.75  # s\nTsys = 0.34  # s\n",  // [fixed]: the docs/model.md defaults
        // table order (K_Sao before R_Sar), whatever the file's order
        "\n[parameters]\nK_Sao = { dist = \"uniform\", min = 4e+08, max = 5e+08 }  # N/m^5\n"
        "R_Sar = { dist = \"log-uniform\", min = 1e+08, max = 2e+08, levels = 3 }  # Ns/m^5\n",
        "\n[design]\ntype = \"grid\"\nlevels = 2\n",
        "\n[[outputs]]\nname = \"mid\"\nkind = \"mean\"\nobservable = \"p_ao\"\nfrom_s = 1.0\nto_s = 2.5\n",
        "\n[[outputs]]\nname = \"sbp_ao_t1.5s\"\nkind = \"sbp\"\nsite = \"ao\"\nat_s = 1.5\n"})
    EXPECT_NE(c.resolved.find(part), std::string::npos) << part << "\nnot in:\n" << c.resolved;
  const std::string bruce = R"toml([protocol]
builtin = "bruce"
n_stages = 3
hr_peak_bpm = 150
[parameters]
K2 = { dist = "normal", mean = 0.48, sd = 0.05 }
[covariates]
age = { min = 30, max = 70 }
sex = ["F", "M"]
[covariate_model]
K2 = "ref * (1 - 0.002 * (age - 40))"
[design]
type = "sobol"
N = 4
[[outputs]]
kind = "recovery_time"
)toml";
  for (const std::string& text : {open_loop, bruce}) {
    const cvsid::studies::StudyConfig a = parse_study_config(text, "s.toml", out_dir());
    const cvsid::studies::StudyConfig b = parse_study_config(a.resolved, "resolved.toml", out_dir());
    EXPECT_EQ(b.resolved, a.resolved);
    EXPECT_EQ(factor_names(b), factor_names(a));
    EXPECT_EQ(output_names(b), output_names(a));
    EXPECT_EQ(b.base, a.base);
  }
  const cvsid::studies::StudyConfig b = parse_study_config(bruce, "s.toml", out_dir());
  EXPECT_NE(b.resolved.find("builtin = \"bruce\"\nrest_s = 120.0\nn_stages = 3\nstage_s = 180.0\n"), std::string::npos) << b.resolved;
  EXPECT_NE(b.resolved.find("hr_peak_bpm = 150.0\n"), std::string::npos);
  EXPECT_NE(b.resolved.find("age = { min = 30.0, max = 70.0 }  # years\nsex = [\"F\", \"M\"]\n"), std::string::npos);
  EXPECT_NE(b.resolved.find("[covariate_model]\nK2 = \"ref * (1 - 0.002 * (age - 40))\"\n"), std::string::npos);
}

// ---- model D through the study pipeline --------------------------------------------------------

TEST(StudyOutputs, ModelDRestingReadingsMatchModelReference) {
  const StudyConfig c = parse_study_config(R"(
[protocol]
builtin = "rest"
duration_s = 60
[parameters]
K2 = { min = 0.48, max = 0.6, levels = 2 }
[design]
type = "grid"
[[outputs]]
kind = "sbp"
at_s = 60
[[outputs]]
kind = "dbp"
at_s = 60
[[outputs]]
kind = "max"
observable = "emax"
from_s = 59
to_s = 60
[[outputs]]
kind = "peak_sbp"
from_s = 59
to_s = 60
)",
                                           "rest.toml", out_dir());
  const Design d = make_design(c.design, c.factors);
  ASSERT_EQ(d.M, 2u);
  EXPECT_EQ(d.values[0], 0.48);  // grid end points are exact: sample 0 is docs/model.md's default
  const std::vector<std::size_t> rows{0, 1};
  std::vector<double> y(2 * 4);
  std::vector<cvsid::RowStatus> st(2);
  evaluate_samples(c, d, rows, 1, y, st);
  EXPECT_EQ(st[0], cvsid::RowStatus::Ok);
  EXPECT_EQ(st[1], cvsid::RowStatus::Ok);
  EXPECT_NEAR(y[0], 115.6, 0.5);   // SBP
  EXPECT_NEAR(y[1], 76.5, 0.5);    // DBP
  EXPECT_NEAR(y[2], 1.968, 0.003); // Emax
  EXPECT_LE(y[0], y[3]);           // beat SBP at 60 s <= highest pressure in [59, 60] s
  EXPECT_NEAR(y[0], y[3], 0.5);    // and the last beat's maximum is about the highest
  EXPECT_LT(y[4 + 2], y[2]);       // larger K2 -> lower Emax (Emax = L1 D0 - K2 S)
}

// ---- crash-safe resume and thread invariance (through the executable) --------------------------

const std::string kResumeStudy = R"(
model = "closed-loop"
seed = 11
[protocol]
builtin = "rest"
duration_s = 20
[parameters]
K2 = [0.3, 0.6]
G_R = [2.0, 6.0]
[covariates]
age = { min = 20, max = 80 }
sex = ["M", "F"]
[design]
type = "sobol"
N = 8
bootstrap = 50
[[outputs]]
kind = "peak_sbp"
[[outputs]]
kind = "range"
observable = "emax"
[[outputs]]
kind = "dbp"
at_s = [10, 20]
)";

TEST(StudyResume, KilledRunResumesToTheUninterruptedResult) {
  const fs::path cfg = write("resume.toml", kResumeStudy);
  const std::string ref = (out_dir() / "resume_ref.h5").string(), part = (out_dir() / "resume_part.h5").string();
  const CliRun r0 = run_cvsid("study --config '" + cfg.string() + "' --out '" + ref + "'");
  ASSERT_EQ(r0.status, 0) << r0.err;

  // Child with 2-sample batches; SIGKILL as soon as it reports committed rows.
  fs::remove(part);
  fs::remove(part + ".part");
  const fs::path err = out_dir() / "resume_child.txt";
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<std::string> args{CVSID_EXE, "study", "--config", cfg.string(), "--out", part, "--batch", "2"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, CVSID_EXE, &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  const std::regex progress(R"(cvsid study: (\d+)/48 samples)");
  int status = 0;
  bool exited = false;
  for (auto t0 = std::chrono::steady_clock::now(); std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120);) {
    std::smatch m;
    const std::string text = slurp(err);
    if (std::regex_search(text, m, progress) && std::stoi(m[1]) >= 2) break;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_FALSE(exited) << "the child ended before it could be killed: " << slurp(err);
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status));

  // The killed file opens; some rows are committed, others not (status -1), no indices yet.
  {
    using cvsid::results::File;
    // The in-progress rows are in <out>.part; <out> itself does not exist until the study completes.
    EXPECT_FALSE(fs::exists(part));
    const File f = File::open(part + ".part", cvsid::results::Mode::ReadOnly);
    const auto s = f.read_ints("/study/status").data;
    ASSERT_EQ(s.size(), 48u);
    const auto done = std::count_if(s.begin(), s.end(), [](auto v) { return v >= 0; });
    EXPECT_GE(done, 2);
    EXPECT_LT(done, 48);
    EXPECT_FALSE(f.exists("/study/sobol/S1"));
  }
  const CliRun r1 = run_cvsid("--threads 2 study --config '" + cfg.string() + "' --out '" + part + "' --resume --batch 5");
  ASSERT_EQ(r1.status, 0) << r1.err;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r1.err, m, std::regex(R"(resuming: (\d+) done)"))) << r1.err;
  EXPECT_GE(std::stoi(m[1]), 2);
  EXPECT_LT(std::stoi(m[1]), 48);
  EXPECT_FALSE(fs::exists(part + ".part"));  // renamed onto <out> on completion
  expect_same_study(ref, part);
  const auto f = cvsid::results::File::open(ref, cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(f.shape("/study/sobol/S1"), (std::vector<std::size_t>{4, 5}));  // K2, G_R, age, sex x 5 outputs
  EXPECT_EQ(f.read_strings("/study/covariates/sex").size(), 48u);

  // A file of another configuration is refused.
  const fs::path other = write("resume_other.toml", with(kResumeStudy, "seed = 11", "seed = 12"));
  const CliRun r2 = run_cvsid("study --config '" + other.string() + "' --out '" + part + "' --resume");
  EXPECT_EQ(r2.status, 2);
  EXPECT_NE(r2.err.find("--resume: the file was written by a different configuration"), std::string::npos) << r2.err;
}

TEST(StudyThreads, OneAndTwoThreadsGiveIdenticalDatasets) {
  const fs::path cfg = write("threads.toml", R"(
[protocol]
builtin = "walk"
duration_s = 15
[parameters]
K2 = [0.3, 0.6]
T2 = { dist = "log-uniform", min = 5, max = 20 }
k_v = [0.5, 1.5]
[design]
type = "morris"
r = 5
levels = 4
[[outputs]]
kind = "peak_sbp"
[[outputs]]
kind = "mean"
observable = "esp"
window = "exercise"
[[outputs]]
kind = "map"
at_s = 15
)");
  const std::string a = (out_dir() / "threads1.h5").string(), b = (out_dir() / "threads2.h5").string();
  ASSERT_EQ(run_cvsid("--threads 1 study --config '" + cfg.string() + "' --out '" + a + "'").status, 0);
  const CliRun r = run_cvsid("--threads 2 study --config '" + cfg.string() + "' --out '" + b + "' --batch 3");
  ASSERT_EQ(r.status, 0) << r.err;
  expect_same_study(a, b);
  const auto f = cvsid::results::File::open(a, cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(f.shape("/study/morris/mu_star"), (std::vector<std::size_t>{3, 3}));
  const auto mu = f.read_doubles("/study/morris/mu_star").data;
  for (double v : mu) EXPECT_TRUE(std::isfinite(v));
}

}  // namespace
