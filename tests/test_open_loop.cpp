// Model A (core/models/open_loop.hpp) against docs/model.md "Model A": the reference values of the
// independent solver at beat 40 and at the periodic steady state (beat 200), the qualitative facts
// docs/model.md lists, the exact dual-number Jacobian against central differences, and tolerance
// convergence. Beat n is [(n-1) T, n T]; its max/min/mean come from core/readings.hpp
// (BeatReadings at reading time n T), exactly as `cvsid simulate` reports them.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include "core/cvodes.hpp"
#include "core/dual.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"

namespace {

using cvsid::BeatReadings;
using cvsid::Cvodes;
using cvsid::CvodesOptions;
using cvsid::Dual;
using cvsid::Observer;
using cvsid::Sampler;
using cvsid::models::OpenLoop;
using cvsid::models::ValveMode;

constexpr double kT = 0.75;  // s, docs/model.md beat period (80 bpm)

struct Stats {
  double max, min, mean;  // mmHg over one beat
};

struct BeatRun {
  std::map<std::string, Stats> beat;  // site -> stats of the last beat
  // Fine samples of the last beat (only when requested): time and observables (T, n_obs).
  std::vector<double> time, states, obs;
  double obs_at(size_t i, const char* name) const {
    static const size_t n = OpenLoop::observable_names().size();
    return obs[i * n + cvsid::observable_index<OpenLoop>(name)];
  }
};

const std::vector<std::string> kSites{"ao", "sa", "sv", "ra", "pa", "par", "pv", "la", "lv"};

// Integrates model A from docs/model.md's initial state to the end of beat n and returns beat n's
// readings at every site (and, with sample_dt > 0, samples of beat n on that grid).
BeatRun integrate(ValveMode mode, int n, double rtol, double atol_ml, double sample_dt = 0) {
  OpenLoop m;
  m.valves = mode;
  const auto p = cvsid::default_params(OpenLoop::params());
  CvodesOptions opt;
  opt.rtol = rtol;
  opt.atol = atol_ml;
  Cvodes<OpenLoop> cv(m, p, nullptr, opt);
  BeatReadings<OpenLoop> br(m, p, nullptr, {n * kT}, kSites, 0.0);
  Sampler<OpenLoop> sm(m, p, nullptr, (n - 1) * kT, n * kT, sample_dt > 0 ? sample_dt : kT);
  std::vector<Observer*> obs{&br};
  if (sample_dt > 0) obs.push_back(&sm);
  const auto out = cv.run(0.0, cv.initial_state(), n * kT, obs);
  EXPECT_TRUE(out.ok()) << out.message;
  EXPECT_TRUE(br.complete());
  BeatRun r;
  for (const auto& s : br.series()) r.beat[s.site] = {s.sbp[0], s.dbp[0], s.map[0]};
  r.time = std::move(sm.time);
  r.states = std::move(sm.states);
  r.obs = std::move(sm.obs);
  return r;
}

// Beat 40 from the initial state (docs/model.md "Reference (independent solver, beat 40 ...)"),
// mmHg max/min, within 0.5 mmHg as issue 2 asks.
TEST(OpenLoop, Beat40ReferenceTimed) {
  const BeatRun r = integrate(ValveMode::Timed, 40, 1e-8, 1e-8);
  const std::map<std::string, std::array<double, 2>> ref{
      {"ao", {119.6, 80.5}}, {"sa", {103.0, 81.1}}, {"pa", {20.8, 7.2}}, {"par", {15.8, 7.2}}};
  for (const auto& [site, mm] : ref) {
    EXPECT_NEAR(r.beat.at(site).max, mm[0], 0.5) << "p_" << site << " max";
    EXPECT_NEAR(r.beat.at(site).min, mm[1], 0.5) << "p_" << site << " min";
  }
}

TEST(OpenLoop, Beat40ReferencePressure) {
  const BeatRun r = integrate(ValveMode::Pressure, 40, 1e-8, 1e-8);
  EXPECT_NEAR(r.beat.at("ao").max, 119.6, 0.5);
  EXPECT_NEAR(r.beat.at("ao").min, 82.6, 0.5);
  EXPECT_NEAR(r.beat.at("sa").max, 103.1, 0.5);
  EXPECT_NEAR(r.beat.at("sa").min, 81.9, 0.5);
}

// Periodic steady state: beat 200 at rtol 1e-9 (docs/model.md's table, two decimals). The tolerance
// 0.01 mmHg is the table's rounding (0.005) plus 0.005 for the reference's 1 ms grid; the engine
// agrees within 0.0049 mmHg (several reference values sit near a rounding boundary, e.g. ao max
// 119.545 printed 119.55).
TEST(OpenLoop, PeriodicSteadyStateTimed) {
  const BeatRun r = integrate(ValveMode::Timed, 200, 1e-9, 1e-9);
  const double tol = 0.01;
  const auto& b = r.beat;
  EXPECT_NEAR(b.at("ao").max, 119.55, tol);
  EXPECT_NEAR(b.at("ao").min, 80.51, tol);
  EXPECT_NEAR(b.at("ao").mean, 94.96, tol);
  EXPECT_NEAR(b.at("sa").max, 102.99, tol);
  EXPECT_NEAR(b.at("sa").min, 81.14, tol);
  EXPECT_NEAR(b.at("sa").mean, 91.10, tol);
  EXPECT_NEAR(b.at("sv").mean, 9.60, tol);
  EXPECT_NEAR(b.at("ra").max, 6.03, tol);
  EXPECT_NEAR(b.at("ra").min, 2.07, tol);
  EXPECT_NEAR(b.at("pa").max, 20.83, tol);
  EXPECT_NEAR(b.at("pa").min, 7.18, tol);
  EXPECT_NEAR(b.at("pa").mean, 11.93, tol);
  EXPECT_NEAR(b.at("par").max, 15.80, tol);
  EXPECT_NEAR(b.at("par").min, 7.15, tol);
  EXPECT_NEAR(b.at("la").max, 6.50, tol);
  EXPECT_NEAR(b.at("la").min, 5.03, tol);
}

TEST(OpenLoop, PeriodicSteadyStatePressure) {
  const BeatRun r = integrate(ValveMode::Pressure, 200, 1e-9, 1e-9);
  const double tol = 0.01;
  const auto& b = r.beat;
  EXPECT_NEAR(b.at("ao").max, 119.55, tol);
  EXPECT_NEAR(b.at("ao").min, 82.62, tol);
  EXPECT_NEAR(b.at("ao").mean, 95.85, tol);
  EXPECT_NEAR(b.at("sa").max, 103.14, tol);
  EXPECT_NEAR(b.at("sa").min, 81.96, tol);
  EXPECT_NEAR(b.at("sa").mean, 91.95, tol);
  EXPECT_NEAR(b.at("sv").mean, 9.50, tol);
}

// docs/model.md's qualitative facts, on beat 40 sampled every 0.1 ms, in both valve modes.
class Qualitative : public ::testing::TestWithParam<ValveMode> {};

TEST_P(Qualitative, DiastolicNear80WhileLvFallsTo5) {
  const BeatRun r = integrate(GetParam(), 40, 1e-8, 1e-8);
  EXPECT_NEAR(r.beat.at("lv").min, 5.0, 1e-9);  // LV source diastole Pd_lv (docs/model.md)
  for (const char* s : {"ao", "sa"}) {
    EXPECT_GT(r.beat.at(s).min, 75.0) << s;
    EXPECT_LT(r.beat.at(s).min, 85.0) << s;
  }
}

TEST_P(Qualitative, PulseShrinksAndLagsFromAoToSa) {
  const BeatRun r = integrate(GetParam(), 40, 1e-8, 1e-8, 1e-4);
  const auto& ao = r.beat.at("ao");
  const auto& sa = r.beat.at("sa");
  EXPECT_LT(sa.max - sa.min, 0.8 * (ao.max - ao.min));  // engine: 21.9 vs 39.0 mmHg (timed)
  size_t iao = 0, isa = 0;
  for (size_t i = 0; i < r.time.size(); ++i) {
    if (r.obs_at(i, "p_ao") > r.obs_at(iao, "p_ao")) iao = i;
    if (r.obs_at(i, "p_sa") > r.obs_at(isa, "p_sa")) isa = i;
  }
  // The sa peak lags the ao peak (engine: tau 0.170 s vs 0.238 s): more than 30 ms.
  EXPECT_GT(r.time[isa] - r.time[iao], 0.030) << "ao peak at " << r.time[iao] << " s, sa peak at " << r.time[isa];
}

TEST_P(Qualitative, PulmonaryFarBelowSystemic) {
  const BeatRun r = integrate(GetParam(), 40, 1e-8, 1e-8);
  EXPECT_LT(r.beat.at("pa").max, 0.25 * r.beat.at("ao").max);
  EXPECT_LT(r.beat.at("par").max, 0.25 * r.beat.at("sa").max);
  EXPECT_LT(r.beat.at("pa").mean, 0.25 * r.beat.at("ao").mean);
}

INSTANTIATE_TEST_SUITE_P(OpenLoop, Qualitative, ::testing::Values(ValveMode::Timed, ValveMode::Pressure),
                         [](const auto& info) { return info.param == ValveMode::Timed ? "timed" : "pressure"; });

// The notch at aortic valve closure (timed mode, av closes at tau = 0.250 s, Table 3.2): before
// closure the open valve lets blood flow back into the relaxing LV and p_ao falls steeply; at
// closure that backflow stops, the inertial backflow Q_ao from the arteries refills the aorta and
// p_ao rises again — a V-shaped incisura with its minimum exactly at tau = 0.250 s.
TEST(OpenLoop, NotchAtAorticValveClosure) {
  const BeatRun r = integrate(ValveMode::Timed, 40, 1e-9, 1e-9, 1e-4);
  const double tb = 39 * kT, close = tb + OpenLoop::av_close;
  auto p_at = [&](double t) {  // p_ao at the sample nearest t (grid 0.1 ms)
    size_t i = std::lround((t - r.time.front()) / 1e-4);
    EXPECT_NEAR(r.time[i], t, 1e-9);
    return r.obs_at(i, "p_ao");
  };
  const double ms = 1e-3;
  const double slope_before = (p_at(close) - p_at(close - 2 * ms)) / (2 * ms);  // mmHg/s
  const double slope_after = (p_at(close + 2 * ms) - p_at(close)) / (2 * ms);
  EXPECT_LT(slope_before, -300.0);  // engine: about -700 mmHg/s
  EXPECT_GT(slope_after, 100.0);    // engine: about +270 mmHg/s
  // Local minimum at closure: within +-5 ms no sample lies lower, and p_ao rises > 5 mmHg after.
  size_t imin = 0;
  for (size_t i = 0; i < r.time.size(); ++i)
    if (std::abs(r.time[i] - close) <= 5 * ms && (imin == 0 || r.obs_at(i, "p_ao") < r.obs_at(imin, "p_ao"))) imin = i;
  EXPECT_NEAR(r.time[imin], close, 0.15e-3);
  EXPECT_GT(p_at(close + 30 * ms) - p_at(close), 5.0);  // engine: 90.4 -> 101.1 mmHg
}

// The exact Jacobian as Cvodes' jac computes it (model rhs on Dual<double>, one seeded state per
// column) against central differences of the double RHS, at states along beat 40 away from
// breakpoints and (pressure mode) valve switches. The RHS is linear in x between valve switches, so the differences carry only
// rounding error: entries agree to 1e-6 relative. The same check for the parameter derivatives
// df/dp (the sensitivity RHS), where the RHS is nonlinear (K V, 1/I, sin(pi tau / Tsys)).
class Jacobian : public ::testing::TestWithParam<ValveMode> {};

TEST_P(Jacobian, DualMatchesCentralDifferences) {
  OpenLoop m;
  m.valves = GetParam();
  const auto p = cvsid::default_params(OpenLoop::params());
  const BeatRun r = integrate(GetParam(), 40, 1e-8, 1e-8, 1e-3);
  constexpr int NX = OpenLoop::NX, NP = OpenLoop::NP;
  int checked = 0;
  for (double tau : {0.02, 0.06, 0.12, 0.2, 0.28, 0.33, 0.37, 0.5, 0.7}) {
    const size_t i = std::lround(tau / 1e-3);
    const double t = r.time[i];
    std::array<double, NX> x;
    std::copy_n(r.states.begin() + i * NX, NX, x.begin());
    auto f = [&](const std::array<double, NX>& xx, const std::vector<double>& pp) {
      std::array<double, NX> dx;
      m.rhs<double, double>(t, t, xx.data(), pp.data(), nullptr, dx.data());
      return dx;
    };
    auto dual = [&](int seed_x, int seed_p) {
      std::array<Dual<double>, NX> xd, dx;
      std::array<Dual<double>, NP> pd;
      for (int k = 0; k < NX; ++k) xd[k] = Dual<double>(x[k], k == seed_x ? 1.0 : 0.0);
      for (int k = 0; k < NP; ++k) pd[k] = Dual<double>(p[k], k == seed_p ? 1.0 : 0.0);
      m.rhs<Dual<double>, double>(t, t, xd.data(), pd.data(), nullptr, dx.data());
      return dx;
    };
    // Which valves have dP > 0 (pressure mode: which are open). A difference pair straddling a
    // valve switch would differentiate across the kink, so the chosen points must not.
    auto sides = [&](const std::array<double, NX>& xx, const std::vector<double>& pp) {
      const auto a = m.aux<double, double>(t, t, xx.data(), pp.data());
      return std::array<bool, 4>{a.P_lv > a.P_ao, a.P_la > a.P_lv, a.P_ra > a.P_rv, a.P_rv > a.P_pa};
    };
    const auto f0 = f(x, p);
    auto compare = [&](const std::array<Dual<double>, NX>& ad, const std::array<double, NX>& xp,
                       const std::vector<double>& pp, const std::array<double, NX>& xm,
                       const std::vector<double>& pm, double h, const std::string& what) {
      if (GetParam() == ValveMode::Pressure) {
        ASSERT_TRUE(sides(xp, pp) == sides(xm, pm)) << what << " at tau " << tau << " straddles a valve switch";
      }
      const auto fp = f(xp, pp), fm = f(xm, pm);
      for (int row = 0; row < NX; ++row) {
        const double fd = (fp[row] - fm[row]) / (2 * h);
        // Rounding bound of the difference quotient: a few ulps of |f| divided by h.
        const double noise = 64 * 2.2e-16 * (std::abs(f0[row]) + std::abs(fp[row])) / h;
        EXPECT_LE(std::abs(ad[row].d - fd), 1e-6 * std::abs(ad[row].d) + noise)
            << what << " row " << row << " tau " << tau << ": dual " << ad[row].d << " fd " << fd;
        ++checked;
      }
    };
    for (int j = 0; j < NX; ++j) {
      const double h = 1e-6 * (std::abs(x[j]) + cvsid::units::ml);
      auto xp = x, xm = x;
      xp[j] += h;
      xm[j] -= h;
      compare(dual(j, -1), xp, p, xm, p, h, std::string("d/d") + OpenLoop::state_names()[j]);
    }
    for (int j = 0; j < NP; ++j) {
      const double h = 1e-6 * std::abs(p[j]);
      auto pp = p, pm = p;
      pp[j] += h;
      pm[j] -= h;
      compare(dual(-1, j), x, pp, x, pm, h, std::string("d/d") + OpenLoop::params()[j].name);
    }
  }
  EXPECT_EQ(checked, 9 * (NX + NP) * NX);
}

INSTANTIATE_TEST_SUITE_P(OpenLoop, Jacobian, ::testing::Values(ValveMode::Timed, ValveMode::Pressure),
                         [](const auto& info) { return info.param == ValveMode::Timed ? "timed" : "pressure"; });

// Tolerance convergence (issue 2): halving rtol (1e-7 -> 5e-8) changes beat 40's max/min by less
// than 0.01 mmHg at every reported site.
class Convergence : public ::testing::TestWithParam<ValveMode> {};

TEST_P(Convergence, HalvingRtolChangesBeat40ByLessThan10uHg) {
  const BeatRun a = integrate(GetParam(), 40, 1e-7, 1e-8);
  const BeatRun b = integrate(GetParam(), 40, 5e-8, 1e-8);
  for (const char* s : {"ao", "sa", "pa", "par"}) {
    EXPECT_LT(std::abs(a.beat.at(s).max - b.beat.at(s).max), 0.01) << s;
    EXPECT_LT(std::abs(a.beat.at(s).min - b.beat.at(s).min), 0.01) << s;
  }
}

INSTANTIATE_TEST_SUITE_P(OpenLoop, Convergence, ::testing::Values(ValveMode::Timed, ValveMode::Pressure),
                         [](const auto& info) { return info.param == ValveMode::Timed ? "timed" : "pressure"; });

}  // namespace
