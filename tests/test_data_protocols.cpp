// Built-in protocols (data/protocols.hpp). The lag must be the exact solution of
// tau y' = u - y for piecewise-constant targets: checked against the closed form at chosen
// times and, independently, against a fine-step RK4 integration of the ODE.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>

#include "base/error.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"

namespace fs = std::filesystem;
using namespace cvsid::data;

namespace {

// RK4 with step h of tau y' = u(t) - y; stage boundaries at whole seconds are hit exactly by
// h = 1/1000 s steps, and u is evaluated right-continuously (at t + 0 inside a step).
std::vector<double> rk4_lag(const std::function<double(double)>& target, double y0, double tau,
                            double t_end) {
  const int per_s = 1000;
  const double h = 1.0 / per_s;
  std::vector<double> out{y0};
  double y = y0;
  const long n = std::lround(t_end * per_s);
  for (long k = 0; k < n; ++k) {
    const double u = target((k + 0.5) * h);  // constant within the step
    auto f = [&](double v) { return (u - v) / tau; };
    const double k1 = f(y), k2 = f(y + 0.5 * h * k1), k3 = f(y + 0.5 * h * k2), k4 = f(y + h * k3);
    y += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
    if ((k + 1) % per_s == 0) out.push_back(y);
  }
  return out;
}

// docs/model.md's Bruce-like test targets (before the lags).
double bruce_hr_target(double t) {
  if (t < 120) return 80;
  if (t < 840) return 100 + 20 * std::floor((t - 120) / 180);
  return 95;
}
double bruce_w_target(double t) {
  if (t < 120) return 0;
  if (t < 840) return 0.25 * (1 + std::floor((t - 120) / 180));
  return 0;
}

}  // namespace

TEST(DataProtocols, BruceShapeAndClosedForm) {
  const InputSeries b = bruce_protocol();
  // 2 + 4 x 3 + 3 = 17 min on a 1 s grid, both ends included.
  ASSERT_EQ(b.time_s.size(), 1021u);
  for (std::size_t i = 0; i < b.time_s.size(); ++i) ASSERT_EQ(b.time_s[i], static_cast<double>(i));
  // Rest: exactly 80 bpm, w 0 (lags start in steady state).
  for (int i = 0; i <= 120; ++i) {
    EXPECT_EQ(b.hr_bpm[i], 80);
    EXPECT_EQ(b.workload[i], 0);
  }
  // Stage 1 (t 120..300): HR = 100 - 20 exp(-(t-120)/30), w = 0.25 (1 - exp(-(t-120)/20)).
  for (int s : {1, 30, 60, 179}) {
    EXPECT_NEAR(b.hr_bpm[120 + s], 100 - 20 * std::exp(-s / 30.0), 1e-12) << s;
    EXPECT_NEAR(b.workload[120 + s], 0.25 * (1 - std::exp(-s / 20.0)), 1e-15) << s;
  }
  // Stage 2 starts from the stage-1 state at t = 300.
  const double hr300 = 100 - 20 * std::exp(-6.0);
  EXPECT_NEAR(b.hr_bpm[300], hr300, 1e-12);
  EXPECT_NEAR(b.hr_bpm[330], 120 + (hr300 - 120) * std::exp(-1.0), 1e-12);
  // End of the last stage and recovery: HR falls toward 95 with the 30 s lag.
  EXPECT_GT(b.hr_bpm[839], 159.8);
  EXPECT_LT(b.hr_bpm[839], 160);
  EXPECT_NEAR(b.hr_bpm[1020], 95 + (b.hr_bpm[840] - 95) * std::exp(-6.0), 1e-9);
  EXPECT_NEAR(b.workload[1020], b.workload[840] * std::exp(-9.0), 1e-12);
}

TEST(DataProtocols, BruceMatchesIndependentOdeIntegration) {
  const InputSeries b = bruce_protocol();
  const auto hr = rk4_lag(bruce_hr_target, 80, 30, 1020);
  const auto w = rk4_lag(bruce_w_target, 0, 20, 1020);
  ASSERT_EQ(hr.size(), b.hr_bpm.size());
  double max_hr = 0, max_w = 0;
  for (std::size_t i = 0; i < hr.size(); ++i) {
    max_hr = std::max(max_hr, std::abs(hr[i] - b.hr_bpm[i]));
    max_w = std::max(max_w, std::abs(w[i] - b.workload[i]));
  }
  // RK4 with 1 ms steps has a local error ~ (h/tau)^5 / 120 ~ 1e-23: what is left is the
  // rounding of a million steps. An inexact lag (e.g. forward Euler at 1 s) is off by ~0.1 bpm.
  EXPECT_LT(max_hr, 1e-8);
  EXPECT_LT(max_w, 1e-10);
}

TEST(DataProtocols, BruceIsParameterised) {
  BruceOptions o;
  o.stage_s = 120;
  o.hr_rest_bpm = 70;
  o.hr_peak_bpm = 170;
  o.hr_recovery_bpm = 90;
  o.hr_lag_s = 0;  // no lag: the samples are the targets
  o.workload_lag_s = 0;
  const InputSeries b = bruce_protocol(o);
  ASSERT_EQ(b.time_s.size(), 120u + 4 * 120 + 180 + 1);
  EXPECT_EQ(b.hr_bpm[119], 70);
  EXPECT_EQ(b.hr_bpm[120], 95);   // 70 + 100/4; right-continuous at the boundary
  EXPECT_EQ(b.workload[120], 0.25);
  EXPECT_EQ(b.hr_bpm[240], 120);
  EXPECT_EQ(b.hr_bpm[599], 170);
  EXPECT_EQ(b.workload[599], 1);
  EXPECT_EQ(b.hr_bpm[600], 90);
  EXPECT_EQ(b.workload[600], 0);
  const StagedProtocol p = o.staged();
  ASSERT_EQ(p.stages.size(), 6u);
  EXPECT_EQ(p.stages[4].hr_bpm, 170);
}

TEST(DataProtocols, RestWalkRun) {
  const InputSeries r = rest_protocol();
  ASSERT_EQ(r.time_s.size(), 301u);  // 5 min
  for (std::size_t i = 0; i < r.time_s.size(); ++i) {
    EXPECT_EQ(r.hr_bpm[i], 80);
    EXPECT_EQ(r.workload[i], 0);
  }
  const InputSeries w = walk_protocol();
  ASSERT_EQ(w.time_s.size(), 1801u);  // 30 min, as the thesis' walking record
  EXPECT_EQ(w.hr_bpm[0], 80);
  EXPECT_NEAR(w.hr_bpm[30], 100 - 20 * std::exp(-1.0), 1e-12);
  EXPECT_NEAR(w.hr_bpm[1800], 100, 1e-9);
  EXPECT_NEAR(w.workload[1800], 0.25, 1e-12);
  const InputSeries run = run_protocol();
  EXPECT_NEAR(run.hr_bpm[1800], 140, 1e-9);
  EXPECT_NEAR(run.workload[1800], 0.75, 1e-12);
  EXPECT_EQ(protocol_by_name("bruce").hr_bpm, bruce_protocol().hr_bpm);
  EXPECT_EQ(protocol_by_name("walk").hr_bpm, w.hr_bpm);
  try {
    protocol_by_name("swim");
    FAIL() << "no throw";
  } catch (const cvsid::InputError& e) {
    EXPECT_STREQ(e.what(), "unknown protocol 'swim' (expected rest, walk, run or bruce)");
  }
}

TEST(DataProtocols, NonIntegerStageBoundariesStayExact) {
  // A boundary between grid points: the sample after it must follow the new target from the
  // state at the boundary, not from the previous sample.
  StagedProtocol p;
  p.stages = {{2.5, 80, 0}, {2.5, 120, 1}};
  p.dt_s = 0.5;
  const InputSeries s = make_protocol(p);
  ASSERT_EQ(s.time_s.size(), 11u);
  EXPECT_NEAR(s.hr_bpm[6], 120 - 40 * std::exp(-0.5 / 30), 1e-12);  // t = 3.0, 0.5 s into stage 2
  p.dt_s = 1.0;  // 5 s total is still a multiple; boundary at 2.5 falls between samples
  const InputSeries t = make_protocol(p);
  ASSERT_EQ(t.time_s.size(), 6u);
  EXPECT_EQ(t.hr_bpm[2], 80);
  EXPECT_NEAR(t.hr_bpm[3], 120 - 40 * std::exp(-0.5 / 30), 1e-12);
}

TEST(DataProtocols, OptionsValidate) {
  auto msg = [](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const cvsid::InputError& e) {
      return e.what();
    }
    return "no throw";
  };
  BruceOptions o;
  o.hr_peak_bpm = 300;
  EXPECT_EQ(msg([&] { o.validate(); }), "BruceOptions: hr_peak_bpm=300 must be within 20-250 bpm");
  o = {};
  o.stage_s = 0;
  EXPECT_EQ(msg([&] { bruce_protocol(o); }), "BruceOptions: stage_s=0 must be finite and > 0");
  o = {};
  o.stage_s = 180.5;
  o.n_stages = 3;  // 120 + 3 x 180.5 + 180 = 841.5 s: not on the 1 s grid
  EXPECT_EQ(msg([&] { bruce_protocol(o); }),
            "StagedProtocol 'bruce': total duration=841.5 must be a whole number of dt_s=1");
  StagedProtocol p;
  EXPECT_EQ(msg([&] { make_protocol(p); }), "StagedProtocol 'custom': stages must not be empty");
  p.stages = {{10, 80, 1.5}};
  EXPECT_EQ(msg([&] { make_protocol(p); }), "StagedProtocol 'custom': stages[0].workload=1.5 must be within [0,1]");
  RestOptions r;
  r.hr_bpm = 10;
  EXPECT_EQ(msg([&] { rest_protocol(r); }), "RestOptions: hr_bpm=10 must be within 20-250 bpm");
}

TEST(DataProtocols, WrittenProtocolReadsBackExactly) {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_data" / "protocols";
  fs::create_directories(d);
  const InputSeries b = bruce_protocol();
  write_inputs(d / "bruce_inputs.csv", b);
  const InputSeries r = read_inputs(d / "bruce_inputs.csv");  // also passes every inputs rule
  EXPECT_EQ(r.time_s, b.time_s);
  EXPECT_EQ(r.hr_bpm, b.hr_bpm);
  EXPECT_EQ(r.workload, b.workload);
}
