// Batch integrator (core/batch: RODAS4 on SIMD lanes) versus per-instance CVODES on model A
// (docs/model.md, timed valves), in one run: simulated beats per second per core for N = 1, 8, 64,
// 1024 instances of 40 beats each, the accuracy each reaches, and 1 -> 2 thread scaling.
//
//   bench_batch_vs_cvodes [--beats B] [--sizes 1,8,64,1024] [--cvodes-cap M] [--full]
//                         [--batch-rtol R] [--cvodes-rtols 1e-5,...,1e-7] [--threads T] [--no-peer]
//
// Instances: every elastance, resistance and inertance of model A's table drawn within +-30 %
// of its default (fixed seed), as in tests/test_batch.cpp. Each instance records beat-wise
// SBP/DBP at ao and sa for the last beat (core/readings.hpp BeatReadings) and samples p_ao, p_sa
// on the 1 ms grid of the last beat (Sampler, from each integrator's dense output).
// Accuracy, over the first 16 instances against CVODES at rtol = atol = 1e-10:
//   waveform — max |p - ref| of p_ao, p_sa on the 1 ms grid (what the integrator computes);
//   readings — max |SBP - ref|, |DBP - ref|; BeatReadings takes max/min over the grid plus each
//              integrator's own step points, so readings differ by ~1e-3 mmHg between any two
//              step sequences even when both waveforms are exact: not usable below that level.
// "Matched accuracy": the batch rate is compared with the loosest CVODES tolerance in
// --cvodes-rtols whose waveform error is no larger than the batch's (favouring CVODES).
// Rates: "per core" uses this process's CPU time (steady on a loaded machine); thread scaling
// uses wall time (meaningful only when T cores are idle). CVODES' cost per instance does not
// depend on N, so for N > --cvodes-cap (default 128) it is timed on the first cap instances
// (--full times all of them). Lines starting with '|' are the summary table (bench/run.sh).
// The SciPy peer (bench/peers/open_loop_scipy.py, Radau with an analytic Jacobian, one instance
// at the defaults, rtol = atol = 1e-6, run through /usr/bin/python3) gives the single-instance
// reference rate (its own solve_ivp wall time). Arguments it does not know (e.g. Google
// Benchmark flags from bench/run.sh) are ignored.
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "core/batch/run_batch.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"

namespace {

using cvsid::BeatReadings;
using cvsid::Observer;
using cvsid::SimOutcome;
using cvsid::batch::BatchJob;
using cvsid::models::OpenLoop;

constexpr double kT = 0.75;  // s, default beat period (not varied)

using cvsid::bench::cpu_now;
double wall_now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

using cvsid::bench::number_list;

std::vector<std::vector<double>> random_params(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> f(0.7, 1.3);
  std::vector<std::vector<double>> ps;
  for (int k = 0; k < n; ++k) {
    auto p = cvsid::default_params(OpenLoop::params());
    for (int i = 0; i < OpenLoop::R_open; ++i) p[i] *= f(rng);
    ps.push_back(p);
  }
  return ps;
}

struct Run {
  double wall = 0, cpu = 0;
  long steps = 0;
  int failed = 0;
  std::vector<double> sbp_dbp;  // per instance: ao sbp, ao dbp, sa sbp, sa dbp
  std::vector<double> wave;     // per instance and grid point: p_ao, p_sa (mmHg)
};

// Runs instances [0, n) for `beats` beats with the given integrator, readings at the last beat.
Run run(const OpenLoop& m, const std::vector<std::vector<double>>& ps, int n, int beats, bool use_batch, double rtol,
        int threads, cvsid::batch::BatchStats* stats = nullptr) {
  const double t_end = beats * kT;
  std::vector<std::unique_ptr<BeatReadings<OpenLoop>>> br(n);
  std::vector<std::unique_ptr<cvsid::Sampler<OpenLoop>>> sm(n);
  std::vector<std::vector<Observer*>> obs(n);
  std::vector<BatchJob> jobs(n);
  for (int i = 0; i < n; ++i) {
    br[i] = std::make_unique<BeatReadings<OpenLoop>>(m, ps[i], nullptr, std::vector<double>{t_end},
                                                     std::vector<std::string>{"ao", "sa"}, 0.0);
    sm[i] = std::make_unique<cvsid::Sampler<OpenLoop>>(m, ps[i], nullptr, t_end - kT, t_end, 1e-3);
    obs[i] = {br[i].get(), sm[i].get()};
    jobs[i] = BatchJob{ps[i], nullptr, 0.0, t_end, {}, obs[i]};
  }
  Run r;
  const double w0 = wall_now(), c0 = cpu_now();
  std::vector<SimOutcome> out;
  if (use_batch) {
    cvsid::batch::BatchOptions o;
    o.rtol = rtol;
    o.atol = rtol;
    out = cvsid::batch::run_batch(m, std::span<const BatchJob>(jobs), o, threads, stats);
  } else {
    cvsid::CvodesOptions o;
    o.rtol = rtol;
    o.atol = rtol;
    out = cvsid::batch::run_cvodes(m, std::span<const BatchJob>(jobs), o, threads);
  }
  r.cpu = cpu_now() - c0;
  r.wall = wall_now() - w0;
  for (int i = 0; i < n; ++i) {
    r.steps += out[i].steps;
    r.failed += out[i].ok() ? 0 : 1;
    for (int s = 0; s < 2; ++s) {
      r.sbp_dbp.push_back(br[i]->series()[s].sbp[0]);
      r.sbp_dbp.push_back(br[i]->series()[s].dbp[0]);
    }
    const size_t nobs = OpenLoop::observable_names().size();
    for (size_t k = 0; k < sm[i]->time.size(); ++k)
      for (int o : {0, 1}) r.wave.push_back(sm[i]->obs[k * nobs + o]);  // p_ao, p_sa
  }
  return r;
}

double max_err(const std::vector<double>& a, const std::vector<double>& ref) {
  if (a.size() != ref.size()) return NAN;
  double e = 0;
  for (size_t i = 0; i < a.size(); ++i) e = std::max(e, std::abs(a[i] - ref[i]));
  return e;
}

// beats/s of the SciPy peer (its wall time around solve_ivp), or NaN if it cannot run.
double peer_rate(int beats) {
  const std::string cmd = std::string("/usr/bin/python3 '") + CVSID_SOURCE_DIR +
                          "/bench/peers/open_loop_scipy.py' --valves timed --rtol 1e-6 --atol 1e-6 --json --beats " +
                          std::to_string(beats);
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) return NAN;
  std::string text;
  char buf[4096];
  for (size_t k; (k = fread(buf, 1, sizeof buf, pipe)) > 0;) text.append(buf, k);
  if (pclose(pipe) != 0) return NAN;
  try {
    return nlohmann::json::parse(text).at("beats_per_s").get<double>();
  } catch (const std::exception&) {
    return NAN;
  }
}

}  // namespace

int main(int argc, char** argv) {
  int beats = 40, cap = 128, threads = 2;
  bool full = false, peer = true;
  std::vector<double> sizes{1, 8, 64, 1024}, cvodes_rtols{1e-5, 3e-6, 1e-6, 3e-7, 1e-7};
  double batch_rtol = 1e-6;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--beats") beats = std::stoi(next());
    else if (a == "--sizes") sizes = number_list(next());
    else if (a == "--cvodes-cap") cap = std::stoi(next());
    else if (a == "--full") full = true;
    else if (a == "--batch-rtol") batch_rtol = std::stod(next());
    else if (a == "--cvodes-rtols") cvodes_rtols = number_list(next());
    else if (a == "--threads") threads = std::stoi(next());
    else if (a == "--no-peer") peer = false;
  }
  OpenLoop m;  // timed valves
  const int n_max = static_cast<int>(*std::max_element(sizes.begin(), sizes.end()));
  const auto ps = random_params(std::max(n_max, 16), 20241214u);
  std::printf("model A, timed valves, %d beats per instance, SIMD lanes %d (%s), OpenMP %s\n", beats,
              static_cast<int>(xsimd::batch<double>::size), xsimd::batch<double>::arch_type::name(),
              cvsid::batch::parallel_available() ? "on" : "off");

  // Accuracy on the first 16 instances against CVODES at 1e-10.
  const int na = 16;
  const Run ref = run(m, ps, na, beats, false, 1e-10, threads);
  const Run acc_b = run(m, ps, na, beats, true, batch_rtol, 1);
  const double err_b = max_err(acc_b.wave, ref.wave);
  std::printf("accuracy at beat %d over %d instances vs CVODES rtol=atol=1e-10 (mmHg): waveform = max |p - ref| of "
              "p_ao, p_sa on the 1 ms grid; readings = max |SBP|,|DBP| error at ao, sa\n", beats, na);
  std::printf("  batch  rtol=atol=%-6g waveform %.2e  readings %.2e\n", batch_rtol, err_b, max_err(acc_b.sbp_dbp, ref.sbp_dbp));
  double matched_rtol = cvodes_rtols.back();
  double best_loose = 0;
  for (double r : cvodes_rtols) {
    const Run c = run(m, ps, na, beats, false, r, 1);
    const double e = max_err(c.wave, ref.wave);
    std::printf("  cvodes rtol=atol=%-6g waveform %.2e  readings %.2e\n", r, e, max_err(c.sbp_dbp, ref.sbp_dbp));
    if (e <= err_b && r > best_loose) best_loose = r;
  }
  if (best_loose > 0) matched_rtol = best_loose;
  std::printf("matched accuracy: CVODES rtol=atol=%g (loosest with waveform error <= batch's)\n\n", matched_rtol);

  std::printf("| N | batch beats/s/core | CVODES beats/s/core | ratio | batch %d-thread speed-up (cores got) | CVODES %d-thread "
              "speed-up (cores got) | batch steps/beat | lane use |\n|---|---|---|---|---|---|---|---|\n", threads, threads);
  double last_batch_rate = NAN;
  for (double nd : sizes) {
    const int n = static_cast<int>(nd);
    cvsid::batch::BatchStats st;
    const Run b1 = run(m, ps, n, beats, true, batch_rtol, 1, &st);
    const Run bt = run(m, ps, n, beats, true, batch_rtol, threads);
    const int nc = full ? n : std::min(n, cap);
    const Run c1 = run(m, ps, nc, beats, false, matched_rtol, 1);
    const Run ct = run(m, ps, nc, beats, false, matched_rtol, threads);
    const double rb = n * beats / b1.cpu, rc = nc * beats / c1.cpu;
    last_batch_rate = rb;
    std::printf("| %d | %.0f | %.0f%s | %.2f | %.2f (%.2f) | %.2f (%.2f) | %.1f | %.2f |\n", n, rb, rc, nc < n ? " *" : "",
                rb / rc, b1.wall / bt.wall, bt.cpu / bt.wall, c1.wall / ct.wall, ct.cpu / ct.wall,
                double(b1.steps) / (n * beats), double(st.attempts) / st.lane_slots);
    if (b1.failed + c1.failed > 0) std::printf("| %d | FAILED instances: batch %d, cvodes %d | | | | | | |\n", n, b1.failed, c1.failed);
  }
  std::printf("\n* CVODES timed on the first %d instances (its cost per instance does not depend on N)\n", cap);
  std::printf("speed-up = wall(1 thread) / wall(%d threads); cores got = CPU time / wall time of the %d-thread run "
              "(below %d the machine did not give the run %d cores, so the speed-up cannot reach %d)\n",
              threads, threads, threads, threads, threads);
  if (peer) {
    const double pr = peer_rate(beats);
    std::printf("SciPy peer (solve_ivp Radau, 1 instance, rtol=atol=1e-6): %.1f beats/s\n", pr);
    std::printf("| peer | SciPy Radau %.1f beats/s | | batch at N=%d: %.0fx the peer | | | | |\n", pr,
                static_cast<int>(sizes.back()), last_batch_rate / pr);
  }
  return 0;
}
