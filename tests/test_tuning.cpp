// Controller-gain tuning study (studies/tuning.hpp, `cvsid tune`): metrics against Eq 4.1 in
// closed form, the NLopt optimum against the analytic gain bound and a grid check, config
// errors, and the bundled example end to end (HDF5 /tune and its plots).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <complex>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "base/error.hpp"
#include "core/models/controller.hpp"
#include "results/h5file.hpp"
#include "studies/tuning.hpp"

namespace {

using cvsid::models::Controller;
using C = Controller;
namespace st = cvsid::studies;

std::filesystem::path out_dir() {
  auto d = std::filesystem::path(CVSID_BINARY_DIR) / "test_tuning_out";
  std::filesystem::create_directories(d);
  return d;
}

// A reference file and a config around it, parsed as `cvsid tune` would.
st::TuneConfig config(const std::string& body, const std::string& ref_csv = "time_s,p_ref_mmHg\n0,100\n20,100\n") {
  // One reference file per process: ctest runs the tests of this file in parallel processes.
  const auto d = out_dir();
  const std::string name = "ref_" + std::to_string(getpid()) + ".csv";
  std::ofstream(d / name) << ref_csv;
  return st::parse_tune_config("[reference]\nfile = \"" + name + "\"\n" + body, "test.toml", d);
}

int metric(const char* name) {
  auto names = st::metric_names();
  for (size_t q = 0; q < names.size(); ++q)
    if (std::string(names[q]) == name) return static_cast<int>(q);
  ADD_FAILURE() << name;
  return -1;
}

// Unit-step response of Eq 4.1 in closed form: Y(s) = G(s)/s with simple poles p_i gives
// y(t) = G(0) + sum_i N / (p_i D'(p_i)) e^{p_i t}, N = alpha K_r K_c, D = T1 + alpha T2.
double step_response(const std::vector<double>& p, double t) {
  const auto c = C::characteristic(p.data());
  const double N = p[C::alpha] * p[C::K_r] * p[C::K_c];
  std::complex<double> y = C::dc_gain(p.data());
  for (auto z : C::poles(p.data())) {
    const auto dD = c[1] + 2.0 * c[2] * z + 3.0 * c[3] * z * z + 4.0 * c[4] * z * z * z;
    y += N / (z * dD) * std::exp(z * t);
  }
  return y.real();
}

TEST(Tuning, MetricsMatchEq41InClosedForm) {
  // A constant reference of 100 mmHg held for 20 s: the loop sits at its steady state, so the
  // tracking error is (1 - G(0)) 100 mmHg throughout and u = (1 + K_p/K_r) G(0) 100 mmHg
  // (docs/model.md). The unit step's steady-state error is 1 - G(0); its overshoot and 2% settling
  // time equal those of the closed-form step response above.
  auto c = config(
      "[simulation]\nduration_s = 20\nsample_every_s = 0.5\nrtol = 1e-10\natol = 1e-10\n"
      "[grid]\nalpha = [3, 8.5, 19.42, 40, 120]\nK_c = [1e10, 3e10]\n");
  const auto r = st::run_tune(c, 2);
  ASSERT_EQ(r.param_names, (std::vector<std::string>{"alpha", "K_c"}));
  ASSERT_EQ(r.stable.size(), 10u);
  const size_t Q = r.metric_names.size();
  for (size_t i = 0; i < r.stable.size(); ++i) {
    auto p = c.params;
    p[C::alpha] = r.grid[2 * i];
    p[C::K_c] = r.grid[2 * i + 1];
    const double G0 = p[C::alpha] / (p[C::alpha] + 1 + p[C::K_p] / p[C::K_r]);
    const bool stable = p[C::alpha] < C::alpha_critical(p.data());
    ASSERT_EQ(r.stable[i], stable ? 1 : 0) << i;
    auto m = [&](const char* n) { return r.metrics[i * Q + metric(n)]; };
    if (!stable) {  // alpha = 120 > alpha_crit(K_c = 1e10) = 94.6: not simulated
      EXPECT_TRUE(std::isnan(m("steady_state_error"))) << i;
      continue;
    }
    ASSERT_EQ(r.status[i], 0) << r.message[i];
    EXPECT_NEAR(m("steady_state_error"), 1 - G0, 1e-8) << i;
    EXPECT_NEAR(m("rms_error_mmHg"), (1 - G0) * 100, 1e-6) << i;
    EXPECT_NEAR(m("max_error_mmHg"), (1 - G0) * 100, 1e-6) << i;
    EXPECT_NEAR(m("peak_u_mmHg"), (1 + p[C::K_p] / p[C::K_r]) * G0 * 100, 1e-6) << i;
    // Closed-form step on the same grid as the study (default: 25 slowest time constants).
    const double Ts = std::clamp(25.0 / -C::max_pole_real(p.data()), 1.0, 3600.0), dt = Ts / c.step_samples;
    double ymax = 0, settle = 0;
    for (int k = 0; k <= c.step_samples; ++k) {
      const double y = step_response(p, k * dt);
      ymax = std::max(ymax, y);
      if (std::abs(y - G0) > 0.02 * G0) settle = (k + 1) * dt;
    }
    EXPECT_NEAR(m("overshoot_pct"), 100 * std::max(0.0, ymax - G0) / G0, 1e-5) << i;
    EXPECT_NEAR(m("settling_time_s"), settle, 1.01 * dt) << i;
    EXPECT_GT(m("settling_time_s"), 0.0);
  }
}

TEST(Tuning, OptimumMeetsTheSteadyStateBoundAtTheAnalyticMinimalAlpha) {
  // Smallest alpha with 1 - G(0) <= 0.05: Eq 4.1 gives alpha >= 0.95 (1 + K_p/K_r) / 0.05
  // = 19.42117 for the defaults. Loose overshoot / actuator bounds stay inactive.
  auto c = config(
      "[simulation]\nduration_s = 10\n"
      "[optimize]\nminimize = \"alpha\"\n[optimize.free]\nalpha = { lower = 1, upper = 90 }\n"
      "[optimize.constraints]\nsteady_state_error = 0.05\novershoot_pct = 60\npeak_u_mmHg = 200\n");
  const auto r = st::run_tune(c, 1);
  ASSERT_TRUE(r.optimum.has_value());
  const auto& o = *r.optimum;
  const double analytic = 0.95 * (1 + c.params[C::K_p] / c.params[C::K_r]) / 0.05;
  EXPECT_NEAR(analytic, 19.42117, 1e-5);
  ASSERT_EQ(o.param_names, std::vector<std::string>{"alpha"});
  EXPECT_NEAR(o.param_values[0], analytic, 1e-4 * analytic) << o.result;
  EXPECT_TRUE(o.feasible);
  EXPECT_TRUE(o.stable);
  EXPECT_LE(o.metrics[metric("steady_state_error")], 0.05 * (1 + 1e-4));
  // Active: exactly the steady-state bound.
  for (size_t k = 0; k < o.constraint_names.size(); ++k)
    EXPECT_EQ(o.active[k], o.constraint_names[k] == "steady_state_error" ? 1 : 0) << o.constraint_names[k];
  // Grid check: 0.1% below the optimum the bound is violated, at and above it holds.
  auto p = c.params;
  for (double f : {0.999, 1.001, 1.5}) {
    p[C::alpha] = f * o.param_values[0];
    const auto e = st::evaluate(c, p);
    EXPECT_EQ(e.metrics[metric("steady_state_error")] <= 0.05, f > 1) << f;
  }
  EXPECT_FALSE(o.time_s.empty());
  EXPECT_EQ(o.time_s.size(), o.p_sa.size());
}

TEST(Tuning, OvershootBoundLimitsTheTrackingOptimum) {
  // Minimal RMS tracking error on a ramp-and-hold reference: RMS falls as alpha grows, the step
  // overshoot rises, so the optimum sits on overshoot_pct = 10 — confirmed on a grid: no grid
  // point meeting the bound tracks better than the optimum.
  const std::string ref = "time_s,p_ref_mmHg\n0,90\n2,120\n4,120\n";
  auto c = config(
      "[simulation]\nsample_every_s = 0.01\n"
      "[optimize]\nminimize = \"rms_error_mmHg\"\n[optimize.free]\nalpha = { lower = 1, upper = 80, scale = \"log\" }\n"
      "[optimize.constraints]\novershoot_pct = 10\n",
      ref);
  const auto r = st::run_tune(c, 1);
  ASSERT_TRUE(r.optimum.has_value());
  const auto& o = *r.optimum;
  ASSERT_TRUE(o.feasible) << o.result;
  const double a_opt = o.param_values[0];
  const double os = o.metrics[metric("overshoot_pct")];
  EXPECT_NEAR(os, 10.0, 1e-2) << "alpha " << a_opt;
  EXPECT_EQ(o.active[0], 1);
  EXPECT_EQ(o.constraint_names[0], "overshoot_pct");
  auto p = c.params;
  for (double a = 2; a <= 80; a *= 1.05) {
    p[C::alpha] = a;
    const auto e = st::evaluate(c, p);
    if (e.stable && e.metrics[metric("overshoot_pct")] <= 10.0) {
      EXPECT_GE(e.metrics[metric("rms_error_mmHg")], o.objective * (1 - 1e-6)) << "alpha " << a;
    }
  }
}

TEST(Tuning, BatchIntegratorGivesTheSameMetrics) {
  // [simulation] integrator = "batch" (RODAS4, core/batch): the steady-state error is Eq 4.1's
  // 1 - G(0), and every metric agrees with the CVODES run of the same grid.
  const std::string body =
      "duration_s = 20\nsample_every_s = 0.5\nrtol = 1e-9\natol_ml = 1e-9\nstep_samples = 2000\n"
      "[grid]\nalpha = [3, 8.5, 19.42, 40]\n";
  const auto rc = st::run_tune(config("[simulation]\nintegrator = \"cvodes\"\n" + body), 2);
  auto cb = config("[simulation]\nintegrator = \"batch\"\n" + body);
  const auto rb = st::run_tune(cb, 2);
  ASSERT_EQ(rb.stable.size(), 4u);
  const size_t Q = rb.metric_names.size();
  for (size_t i = 0; i < 4; ++i) {
    ASSERT_EQ(rb.status[i], 0) << rb.message[i];
    auto p = cb.params;
    p[C::alpha] = rb.grid[i];
    EXPECT_NEAR(rb.metrics[i * Q + metric("steady_state_error")], 1 - C::dc_gain(p.data()), 1e-6) << i;
    for (size_t q = 0; q < Q; ++q) {
      const double b = rb.metrics[i * Q + q], c = rc.metrics[i * Q + q];
      const double tol = rb.metric_names[q] == "settling_time_s" ? 1.01 * (c / 2000 + 1e-3) : 1e-4 * (1 + std::abs(c));
      EXPECT_NEAR(b, c, tol) << rb.metric_names[q] << " alpha " << rb.grid[i];
    }
  }
}

TEST(Tuning, DeprecatedAtolMlReadsAsAtolWithAWarning) {
  // [simulation] atol_ml is the old name of atol (the name [solver] of a study and --atol use).
  testing::internal::CaptureStderr();
  const auto old = config("[simulation]\natol_ml = 3e-9\n[grid]\nalpha = [5]\n");
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_EQ(err, "cvsid: warning: test.toml:4: simulation.atol_ml is deprecated, write simulation.atol\n");
  const auto now = config("[simulation]\natol = 3e-9\n[grid]\nalpha = [5]\n");
  EXPECT_EQ(old.tol.atol, 3e-9);
  EXPECT_EQ(old.resolved, now.resolved);  // the resolved configuration names it atol
  EXPECT_NE(now.resolved.find("\natol = 3e-09\n"), std::string::npos) << now.resolved;
  try {
    config("[simulation]\natol = 1e-9\natol_ml = 1e-9\n[grid]\nalpha = [5]\n");
    ADD_FAILURE() << "both spellings accepted";
  } catch (const cvsid::InputError& e) {
    EXPECT_EQ(std::string(e.what()), "test.toml:5: simulation.atol_ml: give simulation.atol only (simulation.atol_ml is its deprecated name)");
  }
}

TEST(Tuning, ConfigErrorsNameTheKeyAndTheRule) {
  auto expect_error = [](const std::string& body, std::vector<std::string> parts) {
    try {
      config(body);
      ADD_FAILURE() << "accepted:\n" << body;
    } catch (const cvsid::InputError& e) {
      const std::string m = e.what();
      for (const auto& s : parts) EXPECT_NE(m.find(s), std::string::npos) << "'" << s << "' not in: " << m;
    }
  };
  const std::string grid = "[grid]\nalpha = [5]\n";
  expect_error("[simulation]\nrtoll = 1e-8\n" + grid, {"test.toml:4:", "simulation.rtoll", "unknown key", "rtol"});
  expect_error("[simulation]\nrtol = 2\n" + grid, {"simulation.rtol", "within (0, 0.1]"});
  expect_error("[simulation]\nintegrator = \"rk4\"\n" + grid, {"test.toml:4:", "simulation.integrator", "\"rk4\" must be one of cvodes, batch"});
  expect_error("[grid]\nalpha = [5, -1]\n", {"test.toml:4:", "grid.alpha", "alpha=-1", "must be > 0"});
  expect_error("[grid]\nK_x = [5]\n", {"grid.K_x", "not a model C parameter", "alpha,R_c"});
  expect_error("[grid]\nalpha = { from = 1, to = 10 }\n", {"grid.alpha.count", "missing"});
  expect_error("[grid]\nalpha = { from = 1, to = 10, count = 3, scale = \"cubic\" }\n", {"grid.alpha.scale", "linear"});
  expect_error("[params]\nR_c = \"big\"\n" + grid, {"params.R_c", "must be a number"});
  expect_error("[optimize]\n[optimize.free]\nalpha = { lower = 5, upper = 2 }\n", {"optimize.free.alpha", "must be < upper"});
  expect_error("[optimize]\n[optimize.free]\nalpha = { lower = 1, upper = 9 }\n[optimize.constraints]\nerror = 1\n",
               {"optimize.constraints.error", "not a metric", "rms_error_mmHg"});
  expect_error("[optimize]\nminimize = \"speed\"\n[optimize.free]\nalpha = { lower = 1, upper = 9 }\n",
               {"optimize.minimize", "speed"});
  expect_error("", {"test.toml", "grid", "nothing to do"});
  expect_error("[grid\nalpha = [5]\n", {"test.toml:3:"});  // TOML syntax: toml++'s message and line
  expect_error("[simulation]\nduration_s = 0\n" + grid, {"simulation.duration_s", "must be > 0"});
  expect_error("[simulation]\nsample_every_s = 30\n" + grid, {"simulation.sample_every_s", "must be <= duration_s = 20"});
  // Non-finite numbers are refused naming the key and the rule, for every kind of numeric key.
  for (const std::string v : {"inf", "-inf", "nan"}) {
    expect_error("[simulation]\nrtol = " + v + "\n" + grid, {"test.toml:4:", "simulation.rtol", "must be finite"});
    expect_error("[simulation]\natol = " + v + "\n" + grid, {"simulation.atol", "must be finite"});
    expect_error("[simulation]\natol_ml = " + v + "\n" + grid, {"simulation.atol", "must be finite"});
    expect_error("[simulation]\nduration_s = " + v + "\n" + grid, {"simulation.duration_s", "must be finite"});
    expect_error("[simulation]\nstep_duration_s = " + v + "\n" + grid, {"simulation.step_duration_s", "must be finite"});
    expect_error("[params]\nK_c = " + v + "\n" + grid, {"test.toml:4:", "params.K_c", "must be finite"});
    expect_error("[grid]\nalpha = [5, " + v + "]\n", {"grid.alpha", "must be finite"});
    expect_error("[grid]\nalpha = { from = 1, to = " + v + ", count = 3 }\n", {"grid.alpha.to", "must be finite"});
    expect_error("[optimize]\nxtol_rel = " + v + "\n[optimize.free]\nalpha = { lower = 1, upper = 9 }\n",
                 {"optimize.xtol_rel", "must be finite"});
    expect_error("[optimize]\n[optimize.free]\nalpha = { lower = 1, upper = " + v + " }\n",
                 {"optimize.free.alpha.upper", "must be finite"});
    expect_error("[optimize]\n[optimize.free]\nalpha = { lower = 1, upper = 9 }\n[optimize.constraints]\novershoot_pct = " +
                     v + "\n",
                 {"optimize.constraints.overshoot_pct", "must be finite"});
  }
  // The reference (20 s) must cover the run; a one-sample reference is a constant set-point.
  expect_error("[simulation]\nduration_s = 25\n" + grid,
               {"simulation.duration_s", "duration_s=25", "beyond the end of the reference", "spans 20 s"});
  EXPECT_EQ(config("[simulation]\nduration_s = 20\n" + grid).duration_s, 20.0);
  try {
    config(grid, "time_s,p_ref_mmHg\n0,100\n");
    ADD_FAILURE() << "a one-sample reference without duration_s was accepted";
  } catch (const cvsid::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("single reference sample"), std::string::npos) << e.what();
  }
  EXPECT_EQ(config("[simulation]\nduration_s = 7\n" + grid, "time_s,p_ref_mmHg\n0,100\n").duration_s, 7.0);
  // Reference problems are reported by the data/ readers with file and line.
  try {
    config(grid, "time_s,p_ref_mmHg\n0,100\n5,400\n");
    ADD_FAILURE();
  } catch (const cvsid::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("ref_" + std::to_string(getpid()) + ".csv:3:"), std::string::npos) << e.what();
  }
  try {
    config(grid, "time_s,pressure\n0,100\n");
    ADD_FAILURE();
  } catch (const cvsid::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("time_s,p_ref_mmHg or time_s,sbp_mmHg,dbp_mmHg"), std::string::npos) << e.what();
  }
  try {
    st::parse_tune_config("[reference]\nfile = \"nope.csv\"\n" + grid, "t.toml", out_dir());
    ADD_FAILURE();
  } catch (const cvsid::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.csv"), std::string::npos) << e.what();
  }
}

TEST(Tuning, BundledExampleWritesTuneAndPlots) {
  // studies/examples/tune.toml (thesis TMT reference): /tune as docs/schema.md documents it, the
  // optimum at the analytic 19.42, and scripts/plot.py's two /tune figures.
  const auto d = out_dir();
  const std::string h5 = (d / "example.h5").string(), err = (d / "stderr.txt").string();
  const std::string cmd = std::string(CVSID_EXE) + " --threads 2 tune --config " + CVSID_SOURCE_DIR +
                          "/studies/examples/tune.toml --out " + h5 + " 2> " + err;
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  auto f = cvsid::results::File::open(h5, cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(f.read_strings("/tune/param_names"), (std::vector<std::string>{"alpha", "K_c"}));
  EXPECT_EQ(f.shape("/tune/grid"), (std::vector<size_t>{120, 2}));
  const auto names = f.read_strings("/tune/metric_names");
  EXPECT_EQ(f.shape("/tune/metrics"), (std::vector<size_t>{120, names.size()}));
  EXPECT_EQ(f.shape("/tune/stable"), (std::vector<size_t>{120}));
  const double alpha = f.read_attr_double("/tune/optimum", "alpha");
  EXPECT_NEAR(alpha, 0.95 * (1 + 1.33e6 / 6e7) / 0.05, 1e-3);
  EXPECT_EQ(f.read_attr_int("/tune/optimum", "feasible"), 1);
  const auto cn = f.read_strings("/tune/optimum/constraint_names");
  const auto act = f.read_ints("/tune/optimum/active_constraints").data;
  ASSERT_EQ(cn.size(), act.size());
  for (size_t k = 0; k < cn.size(); ++k) EXPECT_EQ(act[k], cn[k] == "steady_state_error" ? 1 : 0) << cn[k];
  EXPECT_EQ(f.shape("/tune/optimum/p_sa"), (std::vector<size_t>{721}));  // 0..720 s every 1 s
  const std::string figs = (d / "figs").string();
  ASSERT_EQ(std::system((std::string(CVSID_EXE) + " plot " + h5 + " --out " + figs + " > " + err).c_str()), 0);
  EXPECT_TRUE(std::filesystem::exists(figs + "/tune_metrics.png"));
  EXPECT_TRUE(std::filesystem::exists(figs + "/tune_optimum_tracking.png"));
}

}  // namespace
