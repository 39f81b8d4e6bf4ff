// Model C (overwhelming controller) against its transfer function, Eq 4.1 of the thesis
// (docs/model.md "Model C"): steady-state gain, frequency response, the thesis' printed expansion of
// T1(s), closed-loop poles and Routh-Hurwitz stability, parameter sensitivities, and the
// `cvsid simulate --model controller` command.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <complex>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/models/controller.hpp"
#include "core/models/open_loop.hpp"
#include "results/h5file.hpp"

namespace {

using cvsid::models::Controller;
using C = Controller;
using cd = std::complex<double>;
constexpr double kMmHg = 133.322368;  // docs/model.md "Units"

std::vector<double> defaults() { return cvsid::default_params(C::params()); }

cvsid::CvodesOptions tight() {
  cvsid::CvodesOptions o;
  o.rtol = 1e-11;
  o.atol = 1e-11;  // ml, ml/s
  return o;
}

cvsid::PiecewiseLinear constant(double v) { return {{0.0}, {v}}; }

double obs(const cvsid::SimulationResult& r, size_t row, const char* name) {
  const size_t q = r.obs_names.size();
  for (size_t j = 0; j < q; ++j)
    if (r.obs_names[j] == name) return r.obs[row * q + j];
  ADD_FAILURE() << "no observable " << name;
  return NAN;
}

TEST(Controller, ParameterTableIsTheModelReference) {
  // Table 4.2 (controller) and docs/model.md's plant mapping onto model A's table.
  const auto p = defaults();
  const auto names = cvsid::param_names(C::params());
  EXPECT_EQ(names, "alpha,R_c,K_c,I_c,I_p,R_p,K_p,K_r");
  EXPECT_EQ(p[C::alpha], 8.5);
  EXPECT_EQ(p[C::R_c], 1e7);
  EXPECT_EQ(p[C::K_c], 1e10);
  EXPECT_EQ(p[C::I_c], 1e4);
  EXPECT_EQ(p[C::I_p], 1e5);     // I_Sao
  EXPECT_EQ(p[C::R_p], 60e5);    // R_Sao
  EXPECT_EQ(p[C::K_p], 1.33e6);  // K_Svn
  EXPECT_EQ(p[C::K_r], 6.0e7);   // K_Sar
  const auto a = cvsid::default_params(cvsid::models::OpenLoop::params());
  using A = cvsid::models::OpenLoop;
  EXPECT_EQ(p[C::I_p], a[A::I_Sao]);
  EXPECT_EQ(p[C::R_p], a[A::R_Sao]);
  EXPECT_EQ(p[C::K_p], a[A::K_Svn]);
  EXPECT_EQ(p[C::K_r], a[A::K_Sar]);
}

TEST(Controller, InitialStateIsTheSteadyStateOfTheModelReference) {
  // docs/model.md: q = G(0) P_ref / K_r, q_c = (K_p + K_r) q / (alpha K_c), f = g = 0 is an
  // equilibrium; there P_sa = G(0) P_ref and u = (1 + K_p/K_r) P_sa.
  const auto p = defaults();
  C m;
  m.p_ref0 = 100.0;
  double x[C::NX], dx[C::NX], out[7];
  const double u[1] = {100.0};
  m.initial_state(p.data(), x);
  m.rhs(0.0, 0.0, x, p.data(), u, dx);
  // Each derivative is a difference of terms of size ~P/I (Pa / (Ns^2/m^5)); rounding only.
  EXPECT_LE(std::abs(dx[C::f]), 1e-13 * 100 * kMmHg / p[C::I_p]);
  EXPECT_LE(std::abs(dx[C::g]), 1e-13 * 100 * kMmHg / p[C::I_c]);
  EXPECT_EQ(dx[C::q], 0.0);
  EXPECT_EQ(dx[C::q_c], 0.0);
  m.observables(0.0, 0.0, x, p.data(), u, out);
  const double G0 = 8.5 / (8.5 + 1 + 1.33e6 / 6e7);
  EXPECT_NEAR(G0, 0.8927, 5e-5);  // docs/model.md: "the steady-state gain is 0.8927"
  EXPECT_NEAR(out[0], G0 * 100, 1e-12 * 100);
  EXPECT_NEAR(out[1], (1 + 1.33e6 / 6e7) * out[0], 1e-12 * 100);
  EXPECT_EQ(out[2], 100.0);
}

TEST(Controller, SteadyStateGainIsEq41AtZeroFrequency) {
  // From rest (x = 0) under a constant P_ref of 100 mmHg, P_sa settles at G(0) P_ref with
  // G(0) = alpha / (alpha + 1 + K_p / K_r) (Eq 4.1 at s = 0) — to 1e-8 relative. Several
  // (alpha, K_c) pairs: G(0) does not depend on K_c (docs/model.md note).
  for (auto [alpha, K_c] : {std::pair{8.5, 1e10}, {3.0, 1e10}, {40.0, 1e11}, {8.5, 1e9}}) {
    auto p = defaults();
    p[C::alpha] = alpha;
    p[C::K_c] = K_c;
    ASSERT_LT(C::max_pole_real(p.data()), 0) << alpha << " " << K_c;
    const double t_end = 40.0 / -C::max_pole_real(p.data());  // transient down to e^-40
    auto r = cvsid::models::simulate_controller(p, constant(100.0), 0.0, t_end, t_end / 100, tight(), 0.0);
    ASSERT_TRUE(r.outcome.ok()) << r.outcome.message;
    const size_t last = r.time.size() - 1;
    const double G0 = alpha / (alpha + 1 + p[C::K_p] / p[C::K_r]);
    EXPECT_NEAR(obs(r, last, "p_sa") / 100.0, G0, 1e-8 * G0) << "alpha=" << alpha << " K_c=" << K_c;
    EXPECT_NEAR(obs(r, last, "u") / obs(r, last, "p_sa"), 1 + p[C::K_p] / p[C::K_r], 1e-8);
    EXPECT_NEAR(C::dc_gain(p.data()), G0, 1e-15);
    EXPECT_NEAR(std::abs(C::transfer(p.data(), 0.0) - G0), 0.0, 1e-15);
  }
}

TEST(Controller, FrequencyResponseMatchesEq41) {
  // P_ref = 100 + 10 sin(w t) mmHg, given as a piecewise-linear input through 200 knots a
  // period. After the transient (40 time constants of the slowest pole) the fundamentals of
  // P_sa and of the input actually applied are projected out over whole periods (256 samples a
  // period: discrete orthogonality; the interpolant's harmonics 200k+-1 do not alias onto it).
  // Their ratio — amplitude ratio and phase — must equal |G(jw)| and arg G(jw) of Eq 4.1 within
  // 1e-4. (The interpolant's own fundamental is 10 sinc^2(pi/200) = 0.99992 x 10 mmHg.) The
  // frequencies span the loop's bandwidth: G(0) = 0.893, resonance near 65 rad/s (|G| = 1.32),
  // |G| = 0.15 at 200 rad/s.
  const auto p = defaults();
  const double decay = -C::max_pole_real(p.data());
  for (double w : {2.0, 10.0, 30.0, 65.0, 150.0}) {
    const double T = 2 * cvsid::units::pi / w;
    const int settle = static_cast<int>(std::ceil(40.0 / decay / T)), periods = 4, per = 256, knots = 200;
    const double t_end = (settle + periods) * T;
    cvsid::PiecewiseLinear ref;
    const long nk = static_cast<long>(std::ceil(t_end / T * knots)) + 1;
    for (long k = 0; k < nk; ++k) {
      const double t = k * (T / knots);
      ref.t.push_back(t);
      ref.y.push_back(100 + 10 * std::sin(w * t));
    }
    auto r = cvsid::models::simulate_controller(p, ref, 0.0, t_end, T / per, tight());
    ASSERT_TRUE(r.outcome.ok()) << r.outcome.message;
    const size_t k0 = static_cast<size_t>(settle) * per, n = static_cast<size_t>(periods) * per;
    ASSERT_GE(r.time.size(), k0 + n);
    auto phasor = [&](const char* name) {  // y = a sin(wt) + b cos(wt) + ...  ->  a + j b
      cd z = 0;
      for (size_t k = k0; k < k0 + n; ++k)
        z += 2.0 / n * obs(r, k, name) * cd(std::sin(w * r.time[k]), std::cos(w * r.time[k]));
      return z;
    };
    const cd H = phasor("p_sa") / phasor("p_ref"), G = C::transfer(p.data(), cd(0, w));
    EXPECT_NEAR(std::abs(H), std::abs(G), 1e-4) << "w=" << w;
    EXPECT_NEAR(std::remainder(std::arg(H) - std::arg(G), 2 * cvsid::units::pi), 0.0, 1e-4) << "w=" << w;
    EXPECT_NEAR(std::abs(phasor("p_ref")), 10 * std::pow(std::sin(cvsid::units::pi / knots) / (cvsid::units::pi / knots), 2), 1e-6);
  }
}

TEST(Controller, ThesisExpansionOfT1EqualsFactoredForm) {
  // The 12 terms of T1(s) as printed in thesis Eq 4.1 (section 4.2.3), with parameters that
  // differ by decades so that a wrong term cannot hide, against docs/model.md's factored form.
  std::vector<double> p(C::NP);
  p[C::I_p] = 1.7e5, p[C::R_p] = 3.1e6, p[C::K_p] = 2.3e6, p[C::K_r] = 4.1e7;
  p[C::I_c] = 1.3e4, p[C::R_c] = 7.0e6, p[C::K_c] = 5.0e9, p[C::alpha] = 8.5;
  const double Ip = p[C::I_p], Rp = p[C::R_p], Kp = p[C::K_p], Kr = p[C::K_r];
  const double Ic = p[C::I_c], Rc = p[C::R_c], Kc = p[C::K_c];
  for (cd s : {cd(0.3, 0.7), cd(-5, 40), cd(0, 100), cd(1e3, -2e2), cd(7, 0), cd(-0.01, 1e4)}) {
    const cd s2 = s * s, s3 = s2 * s, s4 = s3 * s;
    const cd thesis = Ip * Ic * s4 + Ip * Rc * s3 + Ic * Rp * s3 + Ip * Kc * s2 + Ic * Kp * s2 + Ic * Kr * s2 +
                      Rp * Rc * s2 + Kp * Rc * s + Kr * Rc * s + Rp * Kc * s + Kp * Kc + Kr * Kc;
    const cd factored = C::T1(p.data(), s);
    EXPECT_LE(std::abs(thesis - factored), 1e-12 * std::abs(factored)) << s;
    // characteristic() is T1 + alpha T2 with T2 = K_r K_c (Eq 4.1).
    const auto c = C::characteristic(p.data());
    const cd poly = c[0] + c[1] * s + c[2] * s2 + c[3] * s3 + c[4] * s4;
    EXPECT_LE(std::abs(poly - (thesis + 8.5 * Kr * Kc)), 1e-12 * std::abs(poly)) << s;
  }
}

TEST(Controller, ClosedLoopPolesAndRouthHurwitz) {
  auto p = defaults();
  // Default: stable. numpy.roots on the same quartic gives -27.44192458 +- 70.43977468j and
  // -502.55807542 +- 864.38950511j.
  auto r = C::poles(p.data());
  for (auto z : r) EXPECT_LT(z.real(), 0);
  EXPECT_NEAR(r[0].real(), -27.44192458, 1e-7);
  EXPECT_NEAR(std::abs(r[0].imag()), 70.43977468, 1e-7);
  EXPECT_NEAR(r[3].real(), -502.55807542, 1e-6);
  EXPECT_NEAR(std::abs(r[3].imag()), 864.38950511, 1e-6);
  for (auto z : r) EXPECT_LE(std::abs(1.0 / C::transfer(p.data(), z)), 1e-9);  // roots of T1 + alpha T2
  // Routh-Hurwitz: the critical alpha (derived in controller.hpp) is 94.6087463632 for the
  // defaults; there a pole pair sits on the imaginary axis at +-j sqrt(c1/c3) = +-239.128 rad/s.
  const double ac = C::alpha_critical(p.data());
  EXPECT_NEAR(ac, 94.6087463632, 1e-8);
  p[C::alpha] = ac;
  const auto c = C::characteristic(p.data());
  r = C::poles(p.data());
  EXPECT_LE(std::abs(r[0].real()), 1e-6 * std::abs(r[0].imag()));
  EXPECT_NEAR(std::abs(r[0].imag()), std::sqrt(c[1] / c[3]), 1e-6 * std::sqrt(c[1] / c[3]));
  EXPECT_NEAR(std::sqrt(c[1] / c[3]), 239.12833059, 1e-6);  // numpy.roots at alpha_crit
  p[C::alpha] = 0.98 * ac;
  EXPECT_LT(C::max_pole_real(p.data()), 0);
  p[C::alpha] = 1.02 * ac;
  EXPECT_GT(C::max_pole_real(p.data()), 0);
  // A weaker controller stiffness lowers the critical gain: K_c = 1e9 is unstable at alpha = 20.
  p = defaults();
  p[C::K_c] = 1e9;
  EXPECT_LT(C::alpha_critical(p.data()), 20);
  p[C::alpha] = 20;
  EXPECT_GT(C::max_pole_real(p.data()), 0);
}

TEST(Controller, SimulatedGrowthRateIsTheDominantPolesRealPart) {
  // Just below and above the Routh-Hurwitz gain the simulated oscillation decays / grows at the
  // rate Re(p) of the dominant pole pair (the other pair decays ~170 times faster).
  for (double f : {0.9, 1.1}) {
    auto p = defaults();
    p[C::alpha] = f * C::alpha_critical(p.data());
    const double re = C::max_pole_real(p.data());
    const double w = std::abs(C::poles(p.data())[0].imag()), T = 2 * cvsid::units::pi / w;
    // From the steady state of 100 mmHg, P_ref = 101 mmHg: the error oscillates at w.
    const double t_end = 2.5;
    auto r = cvsid::models::simulate_controller(p, constant(101.0), 0.0, t_end, 1e-4, tight(), 100.0);
    ASSERT_TRUE(r.outcome.ok()) << r.outcome.message;
    const double y_inf = 101.0 * C::dc_gain(p.data());
    auto envelope = [&](double t_a) {  // max |P_sa - y_inf| over one period from t_a
      double m = 0;
      for (size_t k = 0; k < r.time.size(); ++k)
        if (r.time[k] >= t_a && r.time[k] < t_a + T) m = std::max(m, std::abs(obs(r, k, "p_sa") - y_inf));
      return m;
    };
    const double t1 = 0.5, t2 = t_end - 1.5 * T;
    const double rate = std::log(envelope(t2) / envelope(t1)) / (t2 - t1);
    EXPECT_NEAR(rate, re, 0.02 * std::abs(re)) << "alpha = " << f << " alpha_crit";
  }
}

TEST(Controller, AlphaSensitivityIsTheDerivativeOfG0) {
  // CVODES forward sensitivities with the dual-number RHS: at steady state,
  // dP_sa/dalpha = P_ref dG0/dalpha = P_ref c / (alpha + c)^2, c = 1 + K_p/K_r.
  struct Last final : cvsid::Observer {
    double s_q = NAN, t = NAN;
    bool on_step(double, double t_hi, double, const cvsid::DenseView& d) override {
      double s[C::NX];
      d.sensitivity(t_hi, 0, s);
      s_q = s[C::q], t = t_hi;
      return true;
    }
  };
  const auto p = defaults();
  C m;
  m.p_ref0 = 100.0;
  cvsid::InputSignals in{{constant(110.0)}};
  cvsid::Cvodes<C> cv(m, p, &in, tight());
  cv.enable_sensitivities({C::alpha});
  Last last;
  cvsid::Observer* o[] = {&last};
  auto out = cv.run(0.0, cv.initial_state(), 3.0, o);
  ASSERT_TRUE(out.ok()) << out.message;
  const double c = 1 + p[C::K_p] / p[C::K_r], a = p[C::alpha];
  EXPECT_NEAR(last.s_q * p[C::K_r] / kMmHg, 110.0 * c / ((a + c) * (a + c)), 1e-7 * 110 * c / ((a + c) * (a + c)));
}

// ---- the `cvsid simulate --model controller` command ----

std::filesystem::path out_dir() {
  auto d = std::filesystem::path(CVSID_BINARY_DIR) / "test_controller_out";
  std::filesystem::create_directories(d);
  return d;
}

int run(const std::string& args, std::string* err = nullptr) {
  static int calls = 0;  // per process and call: ctest runs these tests in parallel processes
  const auto e = out_dir() / ("stderr_" + std::to_string(getpid()) + "_" + std::to_string(++calls) + ".txt");
  const int rc = std::system((std::string(CVSID_EXE) + " " + args + " 2> " + e.string()).c_str());
  if (err) {
    std::ifstream f(e);
    std::stringstream ss;
    ss << f.rdbuf();
    *err = ss.str();
  }
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(ControllerCli, TracksTheTmtMapAndAcceptsBothReferenceFormats) {
  // thesis TMT readings (data/sets/thesis/tmt.csv): 128/85 at 0 s ... 160/100 at 720 s.
  // MAP = DBP + (SBP - DBP)/3 (docs/model.md model B): 99.333 at 0 s, 104 at 180 s.
  const std::string tmt = std::string(CVSID_SOURCE_DIR) + "/data/sets/thesis/tmt.csv";
  const auto d = out_dir();
  {
    std::ofstream f(d / "pref.csv");
    f << "time_s,p_ref_mmHg\n0,99.33333333333333\n180,104\n360,109.66666666666667\n540,114.66666666666667\n720,120\n";
  }
  std::string err;
  ASSERT_EQ(run("simulate --model controller --inputs " + tmt + " --out " + (d / "bp.h5").string(), &err), 0) << err;
  ASSERT_EQ(run("simulate --model controller --inputs " + (d / "pref.csv").string() + " --set alpha=8.5 --out " +
                    (d / "pref.h5").string(), &err), 0) << err;
  auto f = cvsid::results::File::open((d / "bp.h5").string(), cvsid::results::Mode::ReadOnly);
  auto g = cvsid::results::File::open((d / "pref.h5").string(), cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(f.read_attr_string("/simulation", "model"), "controller");
  const auto t = f.read_doubles("/simulation/time_s").data;
  ASSERT_EQ(t.size(), 721u);  // 0..720 s at the model's default 1 s sampling
  EXPECT_EQ(t[90], 90.0);
  const auto pref = f.read_doubles("/simulation/observables/p_ref").data;
  const auto psa = f.read_doubles("/simulation/observables/p_sa").data;
  const auto psa2 = g.read_doubles("/simulation/observables/p_sa").data;
  EXPECT_NEAR(pref[0], 99.0 + 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(pref[90], (99.0 + 1.0 / 3.0 + 104.0) / 2, 1e-12);
  const double G0 = C::dc_gain(defaults().data());
  EXPECT_NEAR(psa[0], G0 * pref[0], 1e-6);  // starts at the steady state of P_ref(t0)
  // Over 180 s ramps the loop (time constants < 0.04 s) tracks G(0) P_ref quasi-statically.
  for (size_t k : {100u, 400u, 720u}) EXPECT_NEAR(psa[k] / pref[k], G0, 1e-4) << k;
  ASSERT_EQ(psa.size(), psa2.size());
  for (size_t k = 0; k < psa.size(); ++k) EXPECT_NEAR(psa[k], psa2[k], 1e-6) << k;
}

TEST(ControllerCli, BadReferenceFileIsAOneLineErrorNamingFileAndLine) {
  const auto d = out_dir();
  {
    std::ofstream f(d / "bad_pref.csv");
    f << "time_s,p_ref_mmHg\n0,100\n10,-5\n";
    std::ofstream g(d / "good_pref.csv");
    g << "time_s,p_ref_mmHg\n0,100\n10,105\n";
  }
  std::string err;
  EXPECT_EQ(run("simulate --model controller --inputs " + (d / "bad_pref.csv").string() + " --out " +
                    (d / "bad.h5").string(), &err), 2);
  EXPECT_NE(err.find("bad_pref.csv:3:"), std::string::npos) << err;
  EXPECT_NE(err.find("p_ref_mmHg"), std::string::npos) << err;
  EXPECT_EQ(run("simulate --model controller --out " + (d / "bad.h5").string(), &err), 2);
  EXPECT_NE(err.find("--inputs"), std::string::npos) << err;
  EXPECT_EQ(run("simulate --model controller --inputs " + (d / "good_pref.csv").string() + " --set K_x=3 --out " +
                    (d / "bad.h5").string(), &err), 2);
  EXPECT_NE(err.find("K_x"), std::string::npos) << err;
}

}  // namespace
