// Model A (open-loop circulation, docs/model.md) on one core: simulated beats per second of cvsid
// (core/simulate.hpp: CVODES BDF, exact dual-number Jacobian, beat-wise readings at ao and sa,
// last beat sampled every 1 ms) against the SciPy peer bench/peers/open_loop_scipy.py
// (solve_ivp Radau with an analytic Jacobian, same equations, breakpoints and tolerances), which
// this process runs through Debian's /usr/bin/python3. Also the beat-40 max/min of both against
// docs/model.md's reference (independent solver, one decimal).
//
//   bench_open_loop [--beats N] [--peer-method Radau|LSODA] [--no-peer] [Google Benchmark flags]
//
// Rates: "wall" is elapsed time (cvsid: each simulate() call; peer: its own timer around
// solve_ivp only, excluding interpreter start-up); "cpu" is CPU time (cvsid: this thread; peer:
// the whole child process from getrusage, including imports). On a loaded machine the CPU rates
// are the steadier comparison. The last lines are a Markdown table (bench/run.sh collects them).
#include <benchmark/benchmark.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/models/open_loop.hpp"
#include "core/simulate.hpp"

namespace {

using cvsid::models::OpenLoop;
using cvsid::models::ValveMode;

constexpr double kT = 0.75, kRtol = 1e-6, kAtol = 1e-6;  // s; rtol; atol in ml and ml/s
int g_beats = 200;

const char* mode_name(ValveMode m) { return m == ValveMode::Timed ? "timed" : "pressure"; }

// `beats` beats from docs/model.md's initial state at the benchmark tolerances, readings at `sites`.
cvsid::SimulationResult simulate(ValveMode mode, int beats, std::vector<std::string> sites = {"ao", "sa"}) {
  OpenLoop m;
  m.valves = mode;
  cvsid::CvodesOptions opt;
  opt.rtol = kRtol;
  opt.atol = kAtol;
  cvsid::SimulationSpec spec;
  spec.t_end = beats * kT;
  spec.record_span = kT;  // like the peer: the last beat on a 1 ms grid
  spec.reading_sites = std::move(sites);
  return cvsid::simulate(m, cvsid::default_params(OpenLoop::params()), nullptr, opt, spec);
}

void BM_open_loop(benchmark::State& st, ValveMode mode) {
  for (auto _ : st) {
    auto r = simulate(mode, g_beats);
    if (!r.outcome.ok()) st.SkipWithError(r.outcome.message.c_str());
    benchmark::DoNotOptimize(r.readings.data());
  }
  st.counters["beats_per_s"] = benchmark::Counter(g_beats, benchmark::Counter::kIsIterationInvariantRate);
}

// Keeps each benchmark's iterations and accumulated times while printing as usual.
struct Capture : benchmark::ConsoleReporter {
  Capture() : ConsoleReporter(isatty(fileno(stdout)) ? OO_Defaults : OO_Tabular) {}  // no colour codes in logs
  struct Acc {
    double iterations = 0, real_s = 0, cpu_s = 0;
  };
  std::map<std::string, Acc> acc;
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs)
      if (r.run_type == Run::RT_Iteration && !r.error_occurred) {
        Acc& a = acc[r.run_name.function_name];
        a.iterations += static_cast<double>(r.iterations);
        a.real_s += r.real_accumulated_time;
        a.cpu_s += r.cpu_accumulated_time;
      }
    ConsoleReporter::ReportRuns(runs);
  }
};

struct Peer {
  nlohmann::json out;
  double cpu_s = 0;  // CPU time of the child process (user + system)
};

double children_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_CHILDREN, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// Runs the SciPy peer; throws std::runtime_error with its command line if it fails.
Peer run_peer(ValveMode mode, int beats, const std::string& method, const std::string& extra = "") {
  const std::string cmd = std::string("/usr/bin/python3 '") + CVSID_SOURCE_DIR + "/bench/peers/open_loop_scipy.py'" +
                          " --beats " + std::to_string(beats) + " --valves " + mode_name(mode) + " --method " + method +
                          " --rtol 1e-6 --atol 1e-6 --json" + extra;
  std::fprintf(stderr, "running peer: %s\n", cmd.c_str());
  const double c0 = children_cpu_s();
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) throw std::runtime_error("cannot start: " + cmd);
  std::string text;
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, pipe)) > 0;) text.append(buf, n);
  const int rc = pclose(pipe);
  if (rc != 0) throw std::runtime_error("peer failed (status " + std::to_string(rc) + "): " + cmd);
  return {nlohmann::json::parse(text), children_cpu_s() - c0};
}

// docs/model.md "Reference (independent solver, beat 40 from the initial state)", mmHg max/min.
const std::map<std::string, std::array<double, 2>>& reference(ValveMode mode) {
  static const std::map<std::string, std::array<double, 2>> timed{
      {"ao", {119.6, 80.5}}, {"sa", {103.0, 81.1}}, {"pa", {20.8, 7.2}}, {"par", {15.8, 7.2}}};
  static const std::map<std::string, std::array<double, 2>> pressure{{"ao", {119.6, 82.6}}, {"sa", {103.1, 81.9}}};
  return mode == ValveMode::Timed ? timed : pressure;
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  std::string method = "Radau";
  bool peer = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--beats" && i + 1 < argc) g_beats = std::atoi(argv[++i]);
    else if (a == "--peer-method" && i + 1 < argc) method = argv[++i];
    else if (a == "--no-peer") peer = false;
    else {
      std::fprintf(stderr, "bench_open_loop: unknown argument '%s'\nusage: bench_open_loop [--beats N] "
                   "[--peer-method Radau|LSODA] [--no-peer] [--benchmark_...]\n", a.c_str());
      return 2;
    }
  }
  if (g_beats < 40) {
    std::fprintf(stderr, "bench_open_loop: --beats must be >= 40\n");
    return 2;
  }
  const ValveMode modes[] = {ValveMode::Timed, ValveMode::Pressure};
  for (ValveMode m : modes)
    benchmark::RegisterBenchmark((std::string("open_loop/") + mode_name(m)).c_str(), BM_open_loop, m)
        ->Unit(benchmark::kMillisecond)
        ->MinTime(3.0);
  Capture rep;
  benchmark::RunSpecifiedBenchmarks(&rep);

  std::vector<std::string> rows;
  int failures = 0;
  for (ValveMode m : modes) {
    const auto& a = rep.acc[std::string("open_loop/") + mode_name(m)];
    if (a.iterations == 0) continue;  // filtered out
    const double wall = g_beats * a.iterations / a.real_s, cpu = g_beats * a.iterations / a.cpu_s;
    // Beat-40 accuracy against docs/model.md (and against the peer).
    const auto ours = simulate(m, 40, {"ao", "sa", "pa", "par"});
    std::map<std::string, std::array<double, 2>> mine;
    for (const auto& s : ours.readings) mine[s.site] = {s.sbp.back(), s.dbp.back()};
    double dev_ours = 0, dev_peer = NAN, diff = NAN;
    for (const auto& [site, mm] : reference(m))
      for (int k = 0; k < 2; ++k) dev_ours = std::max(dev_ours, std::abs(mine[site][k] - mm[k]));
    std::printf("\nmodel A, %s valves, rtol %g, atol %g ml: cvsid %.1f beats/s (wall), %.1f beats/s (cpu)\n",
                mode_name(m), kRtol, kAtol, wall, cpu);
    std::printf("beat 40 max/min mmHg (docs/model.md | cvsid%s):\n", peer ? " | scipy on a 0.1 ms grid" : "");
    Peer p40, prate;
    if (peer) {
      try {
        prate = run_peer(m, g_beats, method);
        // A 0.1 ms grid: the peer takes max/min on its grid only, and the aortic dip when the
        // timed aortic valve opens (tau 0.077-0.078 s) is narrower than 1 ms.
        p40 = run_peer(m, 40, method, " --grid-ms 0.1");
      } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_open_loop: %s\n", e.what());
        peer = false;
        ++failures;
      }
    }
    if (peer) dev_peer = diff = 0;
    for (const auto& [site, mm] : reference(m)) {
      std::printf("  p_%-4s %6.1f/%-5.1f | %8.3f/%-8.3f", site.c_str(), mm[0], mm[1], mine[site][0], mine[site][1]);
      if (peer) {
        const double pmax = p40.out.at("p_" + site + "_max_mmHg"), pmin = p40.out.at("p_" + site + "_min_mmHg");
        std::printf(" | %8.3f/%-8.3f", pmax, pmin);
        dev_peer = std::max({dev_peer, std::abs(pmax - mm[0]), std::abs(pmin - mm[1])});
        diff = std::max({diff, std::abs(pmax - mine[site][0]), std::abs(pmin - mine[site][1])});
      }
      std::printf("\n");
    }
    char row[512];
    if (peer) {
      const double pw = prate.out.at("beats_per_s"), pc = g_beats / prate.cpu_s;
      std::printf("scipy %s: %.2f beats/s (wall, integration only), %.2f beats/s (cpu, whole process)\n",
                  method.c_str(), pw, pc);
      std::printf("ratio cvsid/scipy: %.0fx (wall), %.0fx (cpu)\n", wall / pw, cpu / pc);
      std::snprintf(row, sizeof row, "| model A %s, %d beats | %.1f | %.1f | scipy %s | %.2f | %.2f | %.0fx | %.0fx | %.3f | %.3f | %.3f |",
                    mode_name(m), g_beats, wall, cpu, method.c_str(), pw, pc, wall / pw, cpu / pc, dev_ours, dev_peer, diff);
    } else {
      std::snprintf(row, sizeof row, "| model A %s, %d beats | %.1f | %.1f | - | - | - | - | - | %.3f | - | - |",
                    mode_name(m), g_beats, wall, cpu, dev_ours);
    }
    rows.push_back(row);
  }
  std::printf("\n| benchmark | cvsid beats/s wall | cvsid beats/s cpu | peer | peer beats/s wall | peer beats/s cpu "
              "| ratio wall | ratio cpu | beat-40 max dev vs docs/model.md cvsid (mmHg) | peer (mmHg) | cvsid-peer (mmHg) |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& r : rows) std::printf("%s\n", r.c_str());
  benchmark::Shutdown();
  return failures ? 1 : 0;
}
