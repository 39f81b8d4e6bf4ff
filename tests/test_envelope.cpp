// Envelope following (core/batch/envelope.hpp) against full integration of every beat:
//   - the Bruce test's readings (17 min, every 5 s) within 0.1 mmHg, beats skipped;
//   - a fit's Jacobian (lane differences) over P00100's full protocol;
//   - the CLI: `fit --integrator envelope` records integrator and envelope_tol, bad values exit 2.
// The fits of the 6 synthetic patients against the full kernel take minutes: bench_envelope
// --cohort (docs/benchmarks.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "core/batch/envelope.hpp"
#include "core/batch/group_rodas.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/readings.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"
#include "fitting/fit.hpp"
#include "results/h5file.hpp"
#include "tests/test_util.hpp"

using namespace cvsid;
using M = models::ClosedLoop;

namespace {

InputSignals signals(const data::InputSeries& s) {
  InputSignals in;
  in.channels = {PiecewiseLinear{s.time_s, s.hr_bpm}, PiecewiseLinear{s.time_s, s.workload}};
  return in;
}

batch::BatchOptions kernel_tol(double r) {
  batch::BatchOptions o;
  o.rtol = o.atol = r;
  o.max_steps = 50'000'000;
  return o;
}

// Every beat on the fit kernel: lane 0's readings at `times`.
ReadingSeries full_readings(const std::vector<double>& p, const InputSignals& in, double t0, const std::vector<double>& times,
                            double rtol) {
  const M m;
  auto k = std::make_unique<batch::GroupRodas<M>>(m, kernel_tol(rtol));
  BeatReadings<M> br(m, p, &in, times, {"ao"}, t0, 1e-3, false, BeatReadings<M>::Extrema::Exact);
  std::vector<std::vector<double>> lanes{p};
  std::vector<std::vector<Observer*>> obs{{&br}};
  const SimOutcome o = k->run(lanes, &in, t0, times.back(), obs);
  EXPECT_TRUE(o.ok()) << o.message;
  return br.series()[0];
}

}  // namespace

TEST(Envelope, BruceReadingsMatchFullIntegration) {
  // Source: the fit kernel integrating every beat at rtol 1e-7 (at 1e-5 its readings are
  // already within 2e-3 mmHg of CVODES at 1e-10, docs/benchmarks.md). The envelope at the fit's default kernel
  // tolerance (1e-5) and its own default tolerance: every reading of the 17 min Bruce test
  // (every 5 s, aorta) within 0.1 mmHg, for the default and the legacy-exercise parameters; and
  // it must skip beats (or it would be the full integration again).
  const data::InputSeries bruce = data::bruce_protocol();
  const InputSignals in = signals(bruce);
  const double t0 = bruce.time_s.front();
  std::vector<double> times;
  for (double t = t0 + 5; t <= bruce.time_s.back(); t += 5) times.push_back(t);
  for (const char* set : {"default", "legacy-exercise"}) {
    const auto p = models::set_defaults(M::params(), M::name, set);
    const ReadingSeries ref = full_readings(p, in, t0, times, 1e-7);
    for (double rtol : {1e-5}) {
      batch::EnvelopeRodas<M> env(M{}, kernel_tol(rtol), batch::EnvelopeOptions{});
      std::vector<ReadingSeries> out;
      std::vector<std::vector<double>> lanes{p};
      const SimOutcome o = env.run(lanes, &in, t0, times, "ao", out);
      ASSERT_TRUE(o.ok()) << o.message;
      double worst = 0;
      size_t at = 0;
      for (size_t j = 0; j < times.size(); ++j) {
        const double e = std::max(std::abs(out[0].sbp[j] - ref.sbp[j]), std::abs(out[0].dbp[j] - ref.dbp[j]));
        if (e > worst) worst = e, at = j;
      }
      const auto& s = env.stats();
      std::printf("%s rtol %g: exact %ld skipped %ld jumps %ld steps %ld (%.1f per exact beat); worst %.4f mmHg at t=%g\n",
                  set, rtol, s.exact_beats, s.skipped_beats, s.jumps, s.steps, double(s.steps) / s.exact_beats, worst,
                  times[at]);
      EXPECT_LT(worst, 0.1);
      EXPECT_GT(s.skipped_beats, s.exact_beats / 2);
    }
  }
}

namespace {

const std::filesystem::path kSynth = std::filesystem::path(CVSID_SOURCE_DIR) / "data/sets/synthetic";

// Kernel tolerances as a fit passes them (CvodesOptions' rtol and atol).
CvodesOptions fit_tol(double r) {
  CvodesOptions o;
  o.rtol = r;
  o.atol = r;
  return o;
}

int idx(const char* n) { return find_param(M::params(), n); }

}  // namespace

TEST(Envelope, FitJacobianMatchesFullIntegration) {
  // Source: the lanes kernel integrating every beat at rtol 1e-7 (its lane differences are the
  // derivatives of the discrete solution, tests/test_fit_kernel.cpp). The envelope's lane
  // differences at the fit's default tolerances over the full 17 min protocol of P00100, per
  // column against its largest entry: measured 2.3e-3 to 2.5e-3 for T1 and T2, 2.7e-4 (SBP) and
  // 7.6e-3 (DBP) for K2. The bound is 1e-2: the 1e-3 the lanes kernel meets is NOT met (the
  // derivative's curvature in time is not part of the envelope's error estimate), which is why
  // the envelope is not the fits' default.
  const auto cohort = data::read_cohort(kSynth / "patients.csv");
  const data::PatientData d = data::load_patient(cohort.patients.at(0), cohort.source);
  const std::string& site = cohort.patients.at(0).site;
  const auto p = models::set_defaults(M::params(), M::name, "legacy-exercise");
  const std::vector<int> sens{idx("K2"), idx("T1"), idx("T2")};
  auto ref = fitting::make_closed_loop_problem(d, site, fit_tol(1e-7), INFINITY, fitting::FitIntegrator::lanes);
  auto env = fitting::make_closed_loop_problem(d, site, fit_tol(1e-5), INFINITY, fitting::FitIntegrator::envelope);
  fitting::Prediction a, b;
  ASSERT_TRUE(ref->simulate(p, sens, a).ok());
  ASSERT_TRUE(env->simulate(p, sens, b).ok());
  const size_t R = a.sbp.size(), ns = sens.size();
  for (size_t q = 0; q < ns; ++q)
    for (auto which : {&fitting::Prediction::dsbp, &fitting::Prediction::ddbp}) {
      double big = 0, err = 0;
      size_t at = 0;
      for (size_t k = 0; k < R; ++k) {
        big = std::max(big, std::abs((a.*which)[k * ns + q]));
        const double e = std::abs((a.*which)[k * ns + q] - (b.*which)[k * ns + q]);
        if (e > err) err = e, at = k;
      }
      std::printf("%s %s: largest %.4g, error %.3g (%.2e relative) at t=%g s\n", M::params()[sens[q]].name,
                  which == &fitting::Prediction::dsbp ? "dSBP" : "dDBP", big, err, err / big, env->data().time_s[at]);
      EXPECT_LT(err, 1e-2 * big);
    }
}

TEST(EnvelopeCli, FitRecordsTheIntegratorAndRefusesBadTolerances) {
  // Source: docs/schema.md (/fit attributes integrator, envelope_tol) and docs/limits.md (bad
  // input: one line naming the option, value and rule; exit code 2).
  const auto dir = std::filesystem::temp_directory_path() / ("cvsid_envelope_cli_" + std::to_string(getpid()));
  const std::string cohort = " --cohort '" + (kSynth / "patients.csv").string() + "' --until 20 ";
  const std::string out = (dir / "env.h5").string();
  auto r = test_util::run_cvsid("fit --model closed-loop --free K2" + cohort + "--integrator envelope --envelope-tol 0.005 --out '" +
                                    out + "'",
                                dir);
  ASSERT_EQ(r.status, 0) << r.err;
  {
    const auto f = results::File::open(out, results::Mode::ReadOnly);
    EXPECT_EQ(f.read_attr_string("/fit", "integrator"), "envelope");
    EXPECT_DOUBLE_EQ(f.read_attr_double("/fit", "envelope_tol"), 0.005);
  }
  r = test_util::run_cvsid("fit --model closed-loop --free K2" + cohort + "--envelope-tol 0.005 --out '" + out + "x'", dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--envelope-tol 0.005: applies to --integrator envelope only"), std::string::npos) << r.err;
  r = test_util::run_cvsid("fit --model closed-loop --free K2" + cohort + "--integrator envelope --envelope-tol 0 --out '" + out +
                               "x'",
                           dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--envelope-tol 0: must be finite and > 0"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

TEST(EnvelopeCli, PopulationFitsRefuseTheEnvelope) {
  // Source: docs/limits.md (--envelope-tol: per-patient fits; bad input exits 2 with one line).
  const auto dir = std::filesystem::temp_directory_path() / ("cvsid_envelope_pop_" + std::to_string(getpid()));
  const std::string cohort = " --cohort '" + (kSynth / "patients.csv").string() + "' --until 20 --out '" +
                             (dir / "pop.h5").string() + "' ";
  for (const char* opt : {"--integrator envelope", "--envelope-tol 0.01"}) {
    const auto r = test_util::run_cvsid("fit --population --model closed-loop --random K2" + cohort + opt, dir);
    EXPECT_EQ(r.status, 2) << opt;
    EXPECT_NE(r.err.find("--integrator envelope/--envelope-tol: per-patient fits only"), std::string::npos) << r.err;
  }
  std::filesystem::remove_all(dir);
}
