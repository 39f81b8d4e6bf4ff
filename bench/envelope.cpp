// Envelope following (core/batch/envelope.hpp, `fit --integrator envelope`) beside the fit
// kernel integrating every beat (`--integrator lanes`), in the same run:
//   simulate  model D on the 17 min Bruce protocol (data/protocols.hpp, default parameters),
//             one instance, readings every 5 s: simulated beats per CPU second, the largest
//             reading difference to the full kernel, and where the envelope's time goes (steps
//             per exact beat, CPU per step, fraction of beats skipped per stage);
//   fit       one patient's full-protocol fit (K2, T1, T2 free from the legacy-exercise set, the
//             first synthetic patient P00100, beat data every 5 s): CPU seconds and estimates.
//
//   cohort    with --cohort: the 6 synthetic patients fitted both ways (K2, T1, T2 free), the
//             envelope's estimates in standard errors of the full kernel's (target 0.05).
//
//   bench_envelope [--rtol 1e-5] [--envelope-tol T] [--repeat N] [--no-fit] [--cohort]
//
// CPU time of this process. Lines starting with '|' are the summary table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "core/batch/envelope.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/readings.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"
#include "fitting/fit.hpp"

namespace {

using M = cvsid::models::ClosedLoop;
using cvsid::bench::cpu_now;
namespace batch = cvsid::batch;

struct SimRow {
  double cpu = 0, beats = 0;
  long steps = 0;
  std::vector<double> sbp, dbp;
};

SimRow simulate_full(const std::vector<double>& p, const cvsid::InputSignals& in, double t0, const std::vector<double>& times,
                     const batch::BatchOptions& bo, int repeat) {
  SimRow r;
  const M m;
  for (int k = 0; k < repeat; ++k) {
    auto kernel = std::make_unique<batch::GroupRodas<M>>(m, bo);
    cvsid::BeatReadings<M> br(m, p, &in, times, {"ao"}, t0, 1e-3, false, cvsid::BeatReadings<M>::Extrema::Exact);
    std::vector<std::vector<double>> lanes{p};
    std::vector<std::vector<cvsid::Observer*>> obs{{&br}};
    const double c0 = cpu_now();
    const auto o = kernel->run(lanes, &in, t0, times.back(), obs);
    r.cpu += cpu_now() - c0;
    r.steps = o.steps;
    r.beats = o.x_end[M::phi];
    r.sbp = br.series()[0].sbp, r.dbp = br.series()[0].dbp;
  }
  r.cpu /= repeat;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  double rtol = 1e-5, env_tol = batch::EnvelopeOptions{}.tol;
  int repeat = 3;
  bool do_fit = true, do_cohort = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--rtol" && i + 1 < argc) rtol = std::stod(argv[++i]);
    else if (a == "--envelope-tol" && i + 1 < argc) env_tol = std::stod(argv[++i]);
    else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::stoi(argv[++i]));
    else if (a == "--no-fit") do_fit = false;
    else if (a == "--cohort") do_cohort = true;
    else {
      std::fprintf(stderr, "usage: bench_envelope [--rtol R] [--envelope-tol T] [--repeat N] [--no-fit] [--cohort]\n");
      return 2;
    }
  }
  batch::BatchOptions bo;
  bo.rtol = bo.atol = rtol;
  bo.max_steps = 50'000'000;
  batch::EnvelopeOptions eo;
  eo.tol = env_tol;
  const cvsid::data::InputSeries bruce = cvsid::data::bruce_protocol();
  cvsid::InputSignals in;
  in.channels = {cvsid::PiecewiseLinear{bruce.time_s, bruce.hr_bpm}, cvsid::PiecewiseLinear{bruce.time_s, bruce.workload}};
  const double t0 = bruce.time_s.front();
  std::vector<double> times;
  for (double t = t0 + 5; t <= bruce.time_s.back(); t += 5) times.push_back(t);
  const auto p = cvsid::default_params(M::params());

  const SimRow full = simulate_full(p, in, t0, times, bo, repeat);
  batch::EnvelopeRodas<M> env(M{}, bo, eo);
  double cpu_env = 0;
  std::vector<cvsid::ReadingSeries> out;
  std::vector<std::vector<double>> lanes{p};
  for (int k = 0; k < repeat; ++k) {
    const double c0 = cpu_now();
    const auto o = env.run(lanes, &in, t0, times, "ao", out);
    cpu_env += cpu_now() - c0;
    if (!o.ok()) {
      std::fprintf(stderr, "envelope run failed: %s\n", o.message.c_str());
      return 3;
    }
  }
  cpu_env /= repeat;
  double worst = 0;
  for (size_t j = 0; j < times.size(); ++j)
    worst = std::max({worst, std::abs(out[0].sbp[j] - full.sbp[j]), std::abs(out[0].dbp[j] - full.dbp[j])});
  const auto& s = env.stats();
  std::printf("model D, Bruce protocol %.0f s, %.0f beats, rtol %g, envelope tol %g, %d repeats\n", times.back() - t0,
              full.beats, rtol, env_tol, repeat);
  std::printf("| path | CPU s | beats / CPU s | steps | steps / integrated beat | us / step |\n|---|---|---|---|---|---|\n");
  std::printf("| lanes (every beat) | %.3f | %.0f | %ld | %.1f | %.2f |\n", full.cpu, full.beats / full.cpu, full.steps,
              full.steps / full.beats, 1e6 * full.cpu / full.steps);
  std::printf("| envelope | %.3f | %.0f | %ld | %.1f | %.2f |\n", cpu_env, full.beats / cpu_env, s.steps,
              s.steps / double(s.exact_beats), 1e6 * cpu_env / s.steps);
  std::printf("| ratio lanes / envelope | %.2f | | | | |\n", full.cpu / cpu_env);
  std::printf("envelope: %ld exact beats, %ld skipped in %ld jumps (%.1f %%); readings within %.4f mmHg of lanes\n",
              s.exact_beats, s.skipped_beats, s.jumps, 100.0 * s.skipped_beats / (s.skipped_beats + s.exact_beats), worst);
  // Skipped beats per stage of the protocol (BruceOptions: rest, 4 stages, recovery).
  const cvsid::data::BruceOptions bopt;
  std::vector<double> edges{t0, t0 + bopt.rest_s};
  for (int k = 1; k <= bopt.n_stages; ++k) edges.push_back(edges.back() + bopt.stage_s);
  edges.push_back(times.back());
  for (size_t k = 0; k + 1 < edges.size(); ++k) {
    double skipped = 0;
    for (const auto& j : s.jumped) skipped += std::max(0.0, std::min(j[1], edges[k + 1]) - std::max(j[0], edges[k]));
    std::printf("  stage %zu [%g, %g) s: %.0f %% of the time skipped\n", k, edges[k], edges[k + 1],
                100 * skipped / (edges[k + 1] - edges[k]));
  }
  if (!do_fit) return 0;

  const auto cohort = cvsid::data::read_cohort(std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/patients.csv");
  const auto d = cvsid::data::load_patient(cohort.patients[0], cohort.source);
  const auto p0 = cvsid::models::set_defaults(M::params(), M::name, "legacy-exercise");
  cvsid::fitting::FitOptions fo;
  for (const char* n : {"K2", "T1", "T2"}) fo.free.push_back(cvsid::find_param(M::params(), n));
  cvsid::CvodesOptions co;
  co.rtol = co.atol = rtol;
  auto fit = [&](size_t i, cvsid::Integrator integ, double& cpu) {
    const auto di = cvsid::data::load_patient(cohort.patients[i], cohort.source);
    auto prob = cvsid::fitting::make_closed_loop_problem(di, cohort.patients[i].site, co, INFINITY, integ, env_tol);
    const double c0 = cpu_now();
    auto r = cvsid::fitting::fit_patient(*prob, p0, NAN, fo, i);
    cpu = cpu_now() - c0;
    return r;
  };
  std::printf("\none patient's fit (%s, K2 T1 T2 free, %zu readings)\n| path | CPU s | simulations | K2 | T1 | T2 |\n|---|---|---|---|---|---|\n",
              cohort.patients[0].id.c_str(), d.measurements.time_s.size());
  double cpu[2] = {0, 0};
  for (int which = 0; which < 2; ++which) {
    const auto r = fit(0, which == 0 ? cvsid::Integrator::lanes : cvsid::Integrator::envelope, cpu[which]);
    std::printf("| %s | %.3f | %ld | %.5g | %.5g | %.5g |\n", which == 0 ? "lanes" : "envelope", cpu[which],
                static_cast<long>(r.summary.simulations), r.estimate[0], r.estimate[1], r.estimate[2]);
  }
  std::printf("| ratio lanes / envelope | %.2f | | | | |\n", cpu[0] / cpu[1]);
  if (!do_cohort) return 0;
  std::printf("\nthe 6 synthetic patients: envelope - lanes in lanes' standard errors\n| patient | K2 | T1 | T2 | CPU s lanes | CPU s envelope |\n|---|---|---|---|---|---|\n");
  double z_worst = 0;
  for (size_t i = 0; i < cohort.patients.size(); ++i) {
    const auto a = fit(i, cvsid::Integrator::lanes, cpu[0]);
    const auto b = fit(i, cvsid::Integrator::envelope, cpu[1]);
    double z[3];
    for (int k = 0; k < 3; ++k) z_worst = std::max(z_worst, std::abs(z[k] = (b.estimate[k] - a.estimate[k]) / a.std_error[k]));
    std::printf("| %s | %.3f | %.3f | %.3f | %.2f | %.2f |\n", cohort.patients[i].id.c_str(), z[0], z[1], z[2], cpu[0], cpu[1]);
  }
  std::printf("largest |difference| %.3f standard errors (target 0.05)\n", z_worst);
  return 0;
}
