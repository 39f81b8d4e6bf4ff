// The fit kernel (core/batch/group_rodas.hpp) and the lanes fit path (fitting/problem.hpp
// FitIntegrator::lanes), against independent references computed here:
//   - model D's held-mode right-hand side equals the state-decided one where the modes agree;
//   - readings on the bundled synthetic cohort vs CVODES at rtol 1e-10 (same reading
//     definition, docs/model.md "Observables"): within 0.05 mmHg;
//   - the Jacobian (lane differences) vs central differences of CVODES runs at rtol 1e-10:
//     within 1e-3 of each column's largest entry;
//   - lanes far apart (events at different times in different lanes, several events in one
//     group step) each equal their own CVODES run;
//   - a failing lane fails the group with a status and a message, and the patient's fit with
//     status 2; pressures outside the plausible band fail the run; a bound holds the estimate.
// CI budget: readings to 60-120 s of the 17 min protocol (the full protocol is
// bench/fit_kernel.cpp's job).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "core/batch/group_rodas.hpp"
#include "core/batch/run_batch.hpp"
#include "core/cvodes.hpp"
#include "core/models/closed_loop.hpp"
#include "core/readings.hpp"
#include "data/cohort.hpp"
#include "data/uci_heart.hpp"
#include "fitting/fit.hpp"

using namespace cvsid;
using M = models::ClosedLoop;
namespace fs = std::filesystem;

namespace {

const fs::path kSynth = fs::path(CVSID_SOURCE_DIR) / "data/sets/synthetic";

struct Patient {
  data::PatientData d;
  std::string site;
};

Patient patient(size_t i) {
  const auto c = data::read_cohort(kSynth / "patients.csv");
  return {data::load_patient(c.patients.at(i), c.source), c.patients.at(i).site};
}

CvodesOptions tol(double r) {
  CvodesOptions o;
  o.rtol = o.atol = r;
  return o;
}

InputSignals inputs(const data::PatientData& d) {
  InputSignals s;
  s.channels = {PiecewiseLinear{d.inputs.time_s, d.inputs.hr_bpm}, PiecewiseLinear{d.inputs.time_s, d.inputs.workload}};
  return s;
}

std::vector<double> times_until(const data::PatientData& d, double until) {
  std::vector<double> t;
  for (double x : d.measurements.time_s)
    if (x <= until) t.push_back(x);
  return t;
}

// Readings of CVODES at rtol with the fit's reading definition (exact extrema).
ReadingSeries cvodes_readings(const Patient& pt, const std::vector<double>& p, double until, double rtol) {
  M model;
  const InputSignals in = inputs(pt.d);
  Cvodes<M> cv(model, p, &in, tol(rtol));
  const auto times = times_until(pt.d, until);
  BeatReadings<M> br(model, p, &in, times, {pt.site}, pt.d.inputs.time_s.front(), 1e-3, false,
                     BeatReadings<M>::Extrema::Exact);
  Observer* obs[] = {&br};
  const auto o = cv.run(pt.d.inputs.time_s.front(), cv.initial_state(), times.back(), obs);
  EXPECT_TRUE(o.ok()) << o.message;
  EXPECT_TRUE(br.complete());
  return br.series()[0];
}

TEST(FitKernel, HeldModeRhsEqualsStateDecidedRhs) {
  // Source: the held-mode form is the same equations (closed_loop.hpp); where the held states
  // are those the state implies, every derivative is equal.
  const M m;
  const auto p = default_params(M::params());
  std::array<double, M::NX> x{};
  M::initial_state(p.data(), x.data());
  const double u[2] = {95.0, 0.3};
  for (double phi : {0.05, 0.2, 0.55, 1.3}) {
    x[M::phi] = phi;
    x[M::V_lv] = 0.9e-4 + 0.4e-4 * phi;  // valves in different states across phi
    double held[M::NH], dx_held[M::NX], dx[M::NX];
    m.held_init(0.0, x.data(), p.data(), u, held);
    m.rhs_held<double, double>(0.0, x.data(), p.data(), u, held, dx_held);
    m.rhs<double, double>(0.0, 0.0, x.data(), p.data(), u, dx);
    for (int i = 0; i < M::NX; ++i) EXPECT_DOUBLE_EQ(dx_held[i], dx[i]) << "state " << i << " phi " << phi;
    double g[M::NE];
    m.events(0.0, x.data(), p.data(), u, held, g);
    for (int c = 0; c < M::NE; ++c) EXPECT_GE(g[c], 0.0) << "event " << c << " already due at phi " << phi;
  }
}

TEST(FitKernel, ReadingsMatchTightCvodesOnTheSyntheticCohort) {
  // Source: CVODES at rtol = atol = 1e-10 is the reference solution of the same equations; the
  // acceptance bound is 0.05 mmHg (max over readings), at rtol 1e-6 and 1e-4 (either side of
  // the default fit tolerance 1e-5).
  const auto c = data::read_cohort(kSynth / "patients.csv");
  for (size_t i = 0; i < c.patients.size(); ++i) {
    const Patient pt = patient(i);
    const auto p = default_params(M::params());
    const ReadingSeries ref = cvodes_readings(pt, p, 60, 1e-10);
    for (double r : {1e-6, 1e-4}) {
      auto prob = fitting::make_closed_loop_problem(pt.d, pt.site, tol(r), 60, fitting::FitIntegrator::lanes);
      fitting::Prediction pr;
      const auto o = prob->simulate(p, {}, pr);
      ASSERT_TRUE(o.ok()) << o.message;
      ASSERT_EQ(pr.sbp.size(), ref.sbp.size());
      for (size_t k = 0; k < ref.sbp.size(); ++k) {
        EXPECT_NEAR(pr.sbp[k], ref.sbp[k], 0.05) << c.patients[i].id << " rtol " << r << " reading " << k;
        EXPECT_NEAR(pr.dbp[k], ref.dbp[k], 0.05) << c.patients[i].id << " rtol " << r << " reading " << k;
      }
    }
  }
}

TEST(FitKernel, JacobianMatchesCentralDifferencesOfTightCvodes) {
  // Source: central differences (steps 1e-3 and 2e-3 in ln p) of CVODES runs at rtol 1e-10.
  // Entries where the two steps disagree are not smooth there (an extremum at its window's
  // edge) and are left out; at most a few are.
  const Patient pt = patient(0);
  const auto p = default_params(M::params());
  const std::vector<int> free = {find_param(M::params(), "K2"), find_param(M::params(), "T1"),
                                 find_param(M::params(), "T2")};
  const double until = 120;
  auto prob = fitting::make_closed_loop_problem(pt.d, pt.site, tol(1e-6), until, fitting::FitIntegrator::lanes);
  fitting::Prediction pr;
  ASSERT_TRUE(prob->simulate(p, free, pr).ok());
  const size_t R = pr.sbp.size(), ns = free.size();
  size_t left_out = 0;
  for (size_t q = 0; q < ns; ++q) {
    std::vector<std::vector<double>> jref(2);
    for (int s = 0; s < 2; ++s) {
      const double h = s == 0 ? 1e-3 : 2e-3;
      auto up = p, dn = p;
      up[free[q]] *= std::exp(h);
      dn[free[q]] *= std::exp(-h);
      const ReadingSeries a = cvodes_readings(pt, up, until, 1e-10), b = cvodes_readings(pt, dn, until, 1e-10);
      for (size_t k = 0; k < R; ++k) {
        jref[s].push_back((a.sbp[k] - b.sbp[k]) / (2 * h));
        jref[s].push_back((a.dbp[k] - b.dbp[k]) / (2 * h));
      }
    }
    double cmax = 0;
    for (double v : jref[0]) cmax = std::max(cmax, std::abs(v));
    ASSERT_GT(cmax, 0);
    for (size_t k = 0; k < R; ++k)
      for (int w = 0; w < 2; ++w) {
        const size_t row = 2 * k + w;
        if (std::abs(jref[0][row] - jref[1][row]) > 5e-4 * cmax) {
          ++left_out;
          continue;
        }
        const double lanes = (w == 0 ? pr.dsbp : pr.ddbp)[k * ns + q] * p[free[q]];
        EXPECT_NEAR(lanes, jref[0][row], 1e-3 * cmax) << M::params()[free[q]].name << " reading " << k << " " << w;
      }
  }
  EXPECT_LE(left_out, 2 * R * ns / 10);
}

TEST(FitKernel, LanesWithDifferentEventTimesEachMatchTheirOwnCvodesRun) {
  // Lanes some percent apart (more than a fit's perturbations) have their valve and phase
  // events at different times: every group step that locates one event locates it in every
  // lane at that lane's own time, and different events of different lanes fall into one group
  // step. Each lane must still be its own solution (reference: CVODES at rtol 1e-10, 0.05 mmHg).
  const Patient pt = patient(1);
  const auto p0 = default_params(M::params());
  std::vector<std::vector<double>> lanes;
  const int k2 = find_param(M::params(), "K2"), t1 = find_param(M::params(), "T1"),
            tm = find_param(M::params(), "tau_map"), rs = find_param(M::params(), "R_Sar");
  for (auto [f2, f1, fm, fr] : {std::array{1.0, 1.0, 1.0, 1.0}, std::array{1.05, 1.1, 1.0, 1.0},
                                std::array{0.95, 0.9, 0.97, 1.0}, std::array{1.0, 1.0, 1.03, 1.02},
                                std::array{1.02, 1.0, 1.0, 0.98}}) {
    auto p = p0;
    p[k2] *= f2, p[t1] *= f1, p[tm] *= fm, p[rs] *= fr;
    lanes.push_back(p);
  }
  const double until = 40;
  const auto times = times_until(pt.d, until);
  const InputSignals in = inputs(pt.d);
  const double t0 = pt.d.inputs.time_s.front();
  M model;
  batch::BatchOptions bo;
  bo.rtol = bo.atol = 1e-6;
  auto kernel = std::make_unique<batch::GroupRodas<M>>(model, bo);
  const size_t n = std::min(lanes.size(), static_cast<size_t>(kernel->L));
  lanes.resize(n);
  std::vector<std::unique_ptr<BeatReadings<M>>> br;
  std::vector<std::vector<Observer*>> obs;
  for (const auto& lp : lanes) {
    br.push_back(std::make_unique<BeatReadings<M>>(model, lp, &in, times, std::vector<std::string>{pt.site}, t0, 1e-3,
                                                   false, BeatReadings<M>::Extrema::Exact));
    obs.push_back({br.back().get()});
  }
  const auto o = kernel->run(lanes, &in, t0, times.back(), obs);
  ASSERT_TRUE(o.ok()) << o.message;
  EXPECT_GT(kernel->stats().events, 0);
  for (size_t l = 0; l < n; ++l) {
    ASSERT_TRUE(br[l]->complete());
    const ReadingSeries ref = cvodes_readings(pt, lanes[l], until, 1e-10);
    for (size_t k = 0; k < times.size(); ++k) {
      EXPECT_NEAR(br[l]->series()[0].sbp[k], ref.sbp[k], 0.05) << "lane " << l << " reading " << k;
      EXPECT_NEAR(br[l]->series()[0].dbp[k], ref.dbp[k], 0.05) << "lane " << l << " reading " << k;
    }
  }
}

TEST(FitKernel, AFailingLaneFailsTheGroupWithAStatus) {
  // A non-finite parameter (Emax_rv = NaN) makes the right-hand side non-finite: the group stops
  // with a failure status and a message, not a throw, and a fit of that patient is a status-2
  // result naming the failure.
  const Patient pt = patient(0);
  auto p = default_params(M::params());
  p[find_param(M::params(), "Emax_rv")] = std::numeric_limits<double>::quiet_NaN();
  auto prob = fitting::make_closed_loop_problem(pt.d, pt.site, tol(1e-6), 30, fitting::FitIntegrator::lanes);
  fitting::Prediction pr;
  const auto o = prob->simulate(p, {find_param(M::params(), "K2")}, pr);
  EXPECT_EQ(o.status, SimStatus::NonFinite);
  EXPECT_NE(o.message.find("non-finite"), std::string::npos) << o.message;
  fitting::FitOptions fo;
  fo.free = {find_param(M::params(), "K2")};
  const auto res = fitting::fit_patient(*prob, p, 3.0, fo);
  EXPECT_EQ(res.summary.status, cvsid::FitStatus::Failed);
  EXPECT_NE(res.summary.message.find("simulation at the start failed"), std::string::npos) << res.summary.message;
}

TEST(FitKernel, PressuresOutsideThePlausibleBandFailTheRun) {
  // L1 = 100 mmHg/ml (Emax about 124 mmHg/ml) against a systemic resistance 1000 times the
  // default: the heart pumps the blood into the arteries and the pressures leave the band
  // [-50, 400] mmHg (closed_loop.hpp kPlausibleLow/High); the run fails with the pressure named
  // instead of returning readings of thousands of mmHg.
  const Patient pt = patient(0);
  auto p = default_params(M::params());
  p[find_param(M::params(), "L1")] = 100;
  p[find_param(M::params(), "R_Sar")] *= 1000;
  auto prob = fitting::make_closed_loop_problem(pt.d, pt.site, tol(1e-6), 30, fitting::FitIntegrator::lanes);
  fitting::Prediction pr;
  const auto o = prob->simulate(p, {}, pr);
  EXPECT_EQ(o.status, SimStatus::NonFinite);
  EXPECT_NE(o.message.find("left the plausible band"), std::string::npos) << o.message;
}

TEST(FitKernel, FitEqualsTheCvodesPathAndRespectsBounds) {
  // Source: the CVODES path (forward sensitivities) on the same data; the lanes fit must reach
  // the same K2 within 0.3 % and its standard error within 5 %. With an upper bound below that
  // estimate the estimate sits on the bound.
  const Patient pt = patient(0);
  const auto p = default_params(M::params());
  const int k2 = find_param(M::params(), "K2");
  fitting::FitOptions fo;
  fo.free = {k2};
  fo.lower = {0.048};
  fo.upper = {4.8};
  auto lanes = fitting::make_closed_loop_problem(pt.d, pt.site, tol(1e-6), 120, fitting::FitIntegrator::lanes);
  auto cv = fitting::make_closed_loop_problem(pt.d, pt.site, tol(1e-6), 120, fitting::FitIntegrator::cvodes);
  const auto a = fitting::fit_patient(*lanes, p, 3.0, fo);
  const auto b = fitting::fit_patient(*cv, p, 3.0, fo);
  ASSERT_EQ(a.summary.status, cvsid::FitStatus::Converged) << a.summary.message;
  ASSERT_EQ(b.summary.status, cvsid::FitStatus::Converged) << b.summary.message;
  EXPECT_NEAR(a.estimate[0], b.estimate[0], 3e-3 * b.estimate[0]);
  EXPECT_NEAR(a.std_error[0], b.std_error[0], 0.05 * b.std_error[0]);
  fo.upper = {0.8 * a.estimate[0]};
  const auto c = fitting::fit_patient(*lanes, p, 3.0, fo);
  EXPECT_NEAR(c.estimate[0], fo.upper[0], 1e-9 * fo.upper[0]);
  EXPECT_EQ(c.identifiable[0], 0);
}

TEST(FitKernel, BeatsStartingOnInputKnotsMatchTightCvodes) {
  // HR 60 bpm on a 1 s input grid (as `cvsid import uci-heart` writes rest phases): every beat
  // starts on an input knot, so the beat event's zero lies at the very start of the step after
  // the knot, or exactly on the knot (at 80 bpm every fourth beat). Source: CVODES at rtol = atol = 1e-10 on the same equations; bound 0.05 mmHg at
  // the default (1e-5) and a tenfold looser kernel tolerance (at 1e-3, the coarse stage's,
  // the start transient at 20 s is off by 1.2 mmHg, 0.07 mmHg at 30 s). A kernel that switches such an
  // event at the end of the next step instead starts those systoles a step late and is off by
  // 0.3-1 mmHg here.
  for (double bpm : {60.0, 80.0}) {  // 80: every fourth beat on a knot (the rest of --protocol bruce)
  InputSignals in;
  std::vector<double> t, hr, w;
  for (int k = 0; k <= 70; ++k) t.push_back(k), hr.push_back(bpm), w.push_back(0);
  in.channels = {PiecewiseLinear{t, hr}, PiecewiseLinear{t, w}};
  const std::vector<double> times = {20, 30.4, 45, 50, 55, 60};
  const auto p = default_params(M::params());
  M model;
  Cvodes<M> cv(model, p, &in, tol(1e-10));
  BeatReadings<M> br(model, p, &in, times, {"ao"}, 0.0, 1e-3, false, BeatReadings<M>::Extrema::Exact);
  Observer* obs[] = {&br};
  ASSERT_TRUE(cv.run(0.0, cv.initial_state(), times.back(), obs).ok());
  const ReadingSeries& ref = br.series()[0];
  for (double r : {1e-4, 1e-5, 1e-6}) {
    fitting::Readings data{times, std::vector<double>(times.size(), 120.0), std::vector<double>(times.size(), 80.0)};
    auto prob = fitting::make_closed_loop_problem(in, 0.0, data, "ao", tol(r), fitting::FitIntegrator::lanes);
    fitting::Prediction pr;
    const auto o = prob->simulate(p, {}, pr);
    ASSERT_TRUE(o.ok()) << o.message;
    for (size_t k = 0; k < times.size(); ++k) {
      EXPECT_NEAR(pr.sbp[k], ref.sbp[k], 0.05) << bpm << " bpm, rtol " << r << " t " << times[k];
      EXPECT_NEAR(pr.dbp[k], ref.dbp[k], 0.05) << bpm << " bpm, rtol " << r << " t " << times[k];
    }
  }
  }
}

TEST(FitKernel, AnEventStepLongerThanItsDetectingAttemptIsNotRetriedForever) {
  // A point a fit of UCI0001 (cvsid import uci-heart, bundled Cleveland file) visited: K2 and
  // k_v near their upper bounds, rtol 1e-4. A lane's valve zero extrapolated past the step made
  // the event step longer than the attempt that found it; rejected, it came back to the same h
  // and the same detection, without end. The run must finish (it takes about 110 000 steps).
  const fs::path dir = fs::temp_directory_path() / "cvsid_fit_kernel_uci";
  fs::remove_all(dir);
  data::import_uci_heart(fs::path(CVSID_SOURCE_DIR) / "data/sets/uci_heart/cleveland.data", dir);
  const auto c = data::read_cohort(dir / "patients.csv");
  ASSERT_EQ(c.patients.at(0).id, "UCI0001");
  const auto d = data::load_patient(c.patients[0], c.source);
  auto p = default_params(M::params());
  p[find_param(M::params(), "K2")] = 1.0140965911110675;
  p[find_param(M::params(), "k_v")] = 9.6776489507957457;
  auto prob = fitting::make_closed_loop_problem(d, "ao", tol(1e-4), INFINITY, fitting::FitIntegrator::lanes);
  fitting::Prediction pr;
  const auto o = prob->simulate(p, {find_param(M::params(), "K2")}, pr);
  EXPECT_TRUE(o.ok()) << o.message;
  EXPECT_LT(o.steps, 300000);
  fs::remove_all(dir);
}

}  // namespace

namespace {
// Jobs of eight model-D instances spread tens of percent around the defaults (a study's spread,
// far more than a fit's perturbations), sharing the patient's inputs, each with beat readings.
struct PackedJobs {
  Patient pt = patient(2);
  InputSignals in = inputs(pt.d);
  std::vector<double> times = times_until(pt.d, 40);
  std::vector<std::vector<double>> params;
  std::vector<std::unique_ptr<BeatReadings<M>>> readings;
  std::vector<std::vector<Observer*>> observers;
  std::vector<batch::BatchJob> jobs;
  explicit PackedJobs(int n) {
    M model;
    const char* names[] = {"K2", "T1", "T2", "K1", "k_w", "R_Sar"};
    for (int i = 0; i < n; ++i) {
      auto p = default_params(M::params());
      for (int k = 0; k < 6; ++k) p[find_param(M::params(), names[k])] *= 1.0 + 0.3 * std::sin(1.3 * i + 0.7 * k);
      params.push_back(p);
    }
    for (int i = 0; i < n; ++i) {
      readings.push_back(std::make_unique<BeatReadings<M>>(model, params[i], &in, times,
                                                           std::vector<std::string>{pt.site}, t0(), 1e-3, false,
                                                           BeatReadings<M>::Extrema::Exact));
      observers.push_back({readings.back().get()});
    }
    for (int i = 0; i < n; ++i) jobs.push_back(batch::BatchJob{params[i], &in, t0(), times.back(), {}, observers[i]});
  }
  double t0() const { return pt.d.inputs.time_s.front(); }
};
}  // namespace

TEST(FitKernel, InstancesPackedIntoLanesEachMatchTheirOwnCvodesRun) {
  // run_lanes puts consecutive jobs with the same inputs into one pack: eight instances share
  // one step sequence and each locates its own events. Reference: each instance's CVODES run
  // at rtol 1e-10, within 0.05 mmHg (the kernel's accuracy bound above).
  PackedJobs pj(8);
  M model;
  batch::BatchOptions bo;
  bo.rtol = bo.atol = 1e-6;
  const auto out = batch::run_lanes(model, std::span<const batch::BatchJob>(pj.jobs), bo, 1);
  for (size_t i = 0; i < out.size(); ++i) {
    ASSERT_TRUE(out[i].ok()) << "instance " << i << ": " << out[i].message;
    ASSERT_TRUE(pj.readings[i]->complete()) << "instance " << i;
    const ReadingSeries ref = cvodes_readings(pj.pt, pj.params[i], 40, 1e-10);
    for (size_t k = 0; k < pj.times.size(); ++k) {
      EXPECT_NEAR(pj.readings[i]->series()[0].sbp[k], ref.sbp[k], 0.05) << "instance " << i << " reading " << k;
      EXPECT_NEAR(pj.readings[i]->series()[0].dbp[k], ref.dbp[k], 0.05) << "instance " << i << " reading " << k;
    }
  }
}

TEST(FitKernel, AFailingInstanceRetiresFromItsPackAndTheOthersFinish) {
  // Instance 3 of a pack has L1 = 100 mmHg/ml against 1000 times the systemic resistance (its
  // pressures leave the plausible band, as in PressuresOutsideThePlausibleBandFailTheRun) and
  // instance 5 a non-finite Emax_rv: both fail with their own status and message, and the other
  // six finish with the readings they have without them (equal to a pack of those six alone up
  // to the integration tolerance: 0.05 mmHg, the bound against CVODES above).
  PackedJobs pj(8), alone(8);
  pj.params[3][find_param(M::params(), "L1")] = 100;
  pj.params[3][find_param(M::params(), "R_Sar")] *= 1000;
  pj.params[5][find_param(M::params(), "Emax_rv")] = std::numeric_limits<double>::quiet_NaN();
  M model;
  batch::BatchOptions bo;
  bo.rtol = bo.atol = 1e-6;
  const auto out = batch::run_lanes(model, std::span<const batch::BatchJob>(pj.jobs), bo, 1);
  EXPECT_EQ(out[3].status, SimStatus::NonFinite);
  EXPECT_NE(out[3].message.find("left the plausible band"), std::string::npos) << out[3].message;
  EXPECT_EQ(out[5].status, SimStatus::NonFinite);
  EXPECT_NE(out[5].message.find("non-finite"), std::string::npos) << out[5].message;
  std::vector<batch::BatchJob> six;
  for (int i : {0, 1, 2, 4, 6, 7}) six.push_back(alone.jobs[i]);
  const auto ref = batch::run_lanes(model, std::span<const batch::BatchJob>(six), bo, 1);
  int r = 0;
  for (int i : {0, 1, 2, 4, 6, 7}) {
    ASSERT_TRUE(out[i].ok()) << "instance " << i << ": " << out[i].message;
    ASSERT_TRUE(ref[r].ok()) << ref[r].message;
    for (size_t k = 0; k < pj.times.size(); ++k)
      EXPECT_NEAR(pj.readings[i]->series()[0].sbp[k], alone.readings[i]->series()[0].sbp[k], 0.05)
          << "instance " << i << " reading " << k;
    ++r;
  }
}

TEST(FitKernel, PackedResultsAreTheSameForAnyThreadCount) {
  // Packs are cut in job order (11 jobs: full packs of the build's lane count and a partial
  // one), never by thread, so 1 and 2 threads give bitwise the same readings.
  PackedJobs a(11), b(11);
  M model;
  batch::BatchOptions bo;
  bo.rtol = bo.atol = 1e-5;
  const auto oa = batch::run_lanes(model, std::span<const batch::BatchJob>(a.jobs), bo, 1);
  const auto ob = batch::run_lanes(model, std::span<const batch::BatchJob>(b.jobs), bo, 2);
  for (size_t i = 0; i < oa.size(); ++i) {
    ASSERT_TRUE(oa[i].ok() && ob[i].ok()) << i;
    EXPECT_EQ(oa[i].steps, ob[i].steps) << i;
    EXPECT_EQ(a.readings[i]->series()[0].sbp, b.readings[i]->series()[0].sbp) << i;
    EXPECT_EQ(a.readings[i]->series()[0].dbp, b.readings[i]->series()[0].dbp) << i;
  }
}

TEST(FitKernel, DeclaredJacobianPatternIsTheProbedOne) {
  // The kernel compiles its elimination plan from ClosedLoop::kJacobianRows. Reference: dual-
  // number derivatives of rhs_held at the initial state perturbed, in systole, with the valves
  // open and closed in turn; an entry is non-zero in some probe exactly where it is declared.
  M model;
  const auto p = default_params(M::params());
  std::array<double, M::NX> x0{};
  model.initial_state<double>(p.data(), x0.data());
  const double u[2] = {75, 0.3};
  std::array<std::uint32_t, M::NX> probed{};
  for (int probe = 0; probe < 4; ++probe) {
    std::array<Dual<double>, M::NP> pd;
    for (int k = 0; k < M::NP; ++k) pd[k] = Dual<double>(p[k]);
    std::array<double, M::NH> held{};
    for (int k = 0; k < M::NH; ++k) held[k] = (probe + k) % 2;
    held[M::kSystole] = 1;
    held[M::kBeat] = 0;
    std::array<double, M::NX> xs = x0;
    for (int i = 0; i < M::NX; ++i) {
      const double f = 1.0 + 0.1 * std::sin(1.7 * i + 2.3 * probe);
      xs[i] = x0[i] != 0 ? x0[i] * f : f * 1e-5 * M::state_scale(i);
    }
    xs[M::phi] = 0.1 + 0.05 * probe;
    for (int j = 0; j < M::NX; ++j) {
      std::array<Dual<double>, M::NX> xd, dxd;
      for (int i = 0; i < M::NX; ++i) xd[i] = Dual<double>(xs[i], i == j ? 1.0 : 0.0);
      model.rhs_held<Dual<double>, double>(0.0, xd.data(), pd.data(), u, held.data(), dxd.data());
      for (int i = 0; i < M::NX; ++i)
        if (dxd[i].d != 0) probed[i] |= 1u << j;
    }
  }
  for (int i = 0; i < M::NX; ++i) EXPECT_EQ(probed[i], M::kJacobianRows[i]) << "row " << M::state_names()[i];
}
