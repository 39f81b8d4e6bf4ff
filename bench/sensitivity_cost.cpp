// What one model D simulation costs in a fit, by kind of run, on one patient's real protocol:
// plain (residuals only), with forward sensitivities of the free parameters and the
// sensitivities in CVODES' error test (--sens-errcon on), and without them in it (off: the
// runs `cvsid fit` makes while iterating). Per run: CPU seconds, accepted steps, the last
// reading's SBP and the sensitivities of the last SBP and DBP; the "dev" column is the largest
// relative deviation of those sensitivities from a reference run with the error test on at
// --ref-rtol (default 1e-7), so the accuracy each kind buys is in the same table.
//
//   bench_sensitivity_cost [--cohort patients.csv] [--patient K] [--free K2,k_v]
//                          [--rtols 1e-4,1e-5,1e-6] [--ref-rtol 1e-7]
//
// Default patient: the first of data/sets/synthetic/patients.csv (P00100, 17 min protocol,
// beat data). For a UCI patient import first (`cvsid import uci-heart ... --out DIR`) and pass
// DIR/patients.csv. atol = rtol (ml, ml/s), as `cvsid fit --rtol R --atol R`. CPU time of this
// process (steady on a loaded machine). Lines starting with '|' are the summary table
// (bench/run.sh); unknown arguments (Google Benchmark flags from bench/run.sh) are ignored.
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_patient.hpp"
#include "bench/bench_util.hpp"
#include "core/models/closed_loop.hpp"
#include "data/cohort.hpp"
#include "fitting/problem.hpp"

namespace {

using M = cvsid::models::ClosedLoop;
using cvsid::bench::cpu_now;
using cvsid::bench::split_list;

struct Run {
  double cpu = 0;
  long steps = 0;
  bool ok = false;
  cvsid::fitting::Prediction pr;
};

Run run(const cvsid::data::PatientData& d, const std::string& site, double rtol, const std::vector<int>& sens,
        bool errcon) {
  cvsid::CvodesOptions o;
  o.rtol = o.atol = rtol;
  auto prob = cvsid::fitting::make_closed_loop_problem(d, site, o, INFINITY);
  const auto p = cvsid::default_params(M::params());
  Run r;
  const double t0 = cpu_now();
  const auto out = prob->simulate(p, sens, r.pr, errcon);
  r.cpu = cpu_now() - t0;
  r.steps = out.steps;
  r.ok = out.ok();
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  std::string cohort = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/patients.csv", free = "K2,k_v";
  std::string rtols = "1e-4,1e-5,1e-6";
  int patient = 0;
  double ref_rtol = 1e-7;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--cohort") cohort = next();
    else if (a == "--patient") patient = std::stoi(next());
    else if (a == "--free") free = next();
    else if (a == "--rtols") rtols = next();
    else if (a == "--ref-rtol") ref_rtol = std::stod(next());
  }
  const auto bp = cvsid::bench::load_bench_patient(cohort, patient, free);
  if (!bp) return 2;
  const auto& pt = bp->patient;
  const auto& d = bp->data;
  const std::vector<int>& sens = bp->sens;
  const size_t ns = sens.size();
  const Run ref = run(d, pt.site, ref_rtol, sens, true);
  const size_t last = ref.pr.sbp.size() - 1;
  std::printf("patient %s (%s), %zu readings to %.0f s, free %s, reference: error test on at rtol %g (%.1f s, %ld steps)\n",
              pt.id.c_str(), cohort.c_str(), ref.pr.sbp.size(), d.measurements.time_s.back(), free.c_str(), ref_rtol,
              ref.cpu, ref.steps);
  std::printf("| rtol | run | cpu s | steps | SBP last (mmHg) | dSBP, dDBP last / dp | dev vs ref |\n|---|---|---|---|---|---|---|\n");
  for (const auto& rs : split_list(rtols)) {
    const double rtol = std::stod(rs);
    for (int kind = 0; kind < 3; ++kind) {
      const Run r = kind == 0 ? run(d, pt.site, rtol, {}, true) : run(d, pt.site, rtol, sens, kind == 1);
      const char* name = kind == 0 ? "plain" : kind == 1 ? "sens, error test on" : "sens, error test off";
      std::string ds = "-", dev = "-";
      if (kind > 0 && r.ok) {
        double worst = 0;
        ds.clear();
        for (size_t q = 0; q < ns; ++q) {
          const double a = r.pr.dsbp[last * ns + q], b = r.pr.ddbp[last * ns + q];
          const double ra = ref.pr.dsbp[last * ns + q], rb = ref.pr.ddbp[last * ns + q];
          char buf[64];
          std::snprintf(buf, sizeof buf, "%s%.5g, %.5g", q ? "; " : "", a, b);
          ds += buf;
          for (auto [x, y] : {std::pair{a, ra}, std::pair{b, rb}})
            if (std::abs(y) > 0) worst = std::max(worst, std::abs(x / y - 1));
        }
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.2e", worst);
        dev = buf;
      }
      std::printf("| %g | %s | %.2f | %ld | %.4f | %s | %s |\n", rtol, r.ok ? name : "FAILED", r.cpu, r.steps,
                  r.ok ? r.pr.sbp[last] : NAN, ds.c_str(), dev.c_str());
      std::fflush(stdout);
    }
  }
  return 0;
}
