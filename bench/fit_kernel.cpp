// The fit kernel (core/batch/group_rodas.hpp, `fit --integrator lanes`) against the CVODES path
// on one patient's protocol: CPU per run with derivatives of the free parameters, steps, and
// accuracy against independent references computed in the same run:
//   readings   max |SBP/DBP - reference| over all readings, reference = CVODES at --ref-rtol
//              (default 1e-10), plain run;
//   Jacobian   d reading / d ln p against central differences (relative step 1e-4) of CVODES
//              runs at --ref-rtol: the largest error relative to each column's largest entry.
// Rows: the lanes kernel at each of --rtols, and CVODES with forward sensitivities (error test
// on) at --cvodes-rtol (default 1e-6: what `fit --integrator cvodes` uses).
//
//   bench_fit_kernel [--cohort patients.csv] [--patient K] [--free K2,T1,T2] [--until S]
//                    [--rtols 1e-4,1e-5,1e-6] [--ref-rtol 1e-10] [--cvodes-rtol 1e-6] [--repeat N]
//
// Default patient: the first of data/sets/synthetic/patients.csv (P00100, 17 min protocol, beat
// data). CPU time of this process. Lines starting with '|' are the summary table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench/bench_patient.hpp"
#include "bench/bench_util.hpp"
#include "core/cvodes.hpp"
#include "core/models/closed_loop.hpp"
#include "core/readings.hpp"
#include "data/cohort.hpp"
#include "fitting/problem.hpp"

namespace {

using M = cvsid::models::ClosedLoop;
using cvsid::bench::cpu_now;
using cvsid::bench::split_list;
namespace fit = cvsid::fitting;

struct Run {
  double cpu = 0;
  long steps = 0;
  bool ok = false;
  std::string msg;
  fit::Prediction pr;
};

Run run(const cvsid::data::PatientData& d, const std::string& site, double until, double rtol, fit::FitIntegrator in,
        const std::vector<double>& p, const std::vector<int>& sens, int repeat = 1) {
  cvsid::CvodesOptions o;
  o.rtol = o.atol = rtol;
  auto prob = fit::make_closed_loop_problem(d, site, o, until, in);
  Run r;
  const double t0 = cpu_now();
  cvsid::SimOutcome out;
  for (int i = 0; i < repeat; ++i) out = prob->simulate(p, sens, r.pr, true);
  r.cpu = (cpu_now() - t0) / repeat;
  r.steps = out.steps;
  r.ok = out.ok();
  r.msg = out.message;
  return r;
}

// Reference readings: CVODES at rtol, with the fit's reading definition (exact extrema of the
// dense output, core/readings.hpp), computed here independently of the Problem classes.
Run reference(const cvsid::data::PatientData& d, const std::string& site, double until, double rtol,
              const std::vector<double>& p) {
  cvsid::CvodesOptions o;
  o.rtol = o.atol = rtol;
  cvsid::InputSignals in;
  in.channels = {cvsid::PiecewiseLinear{d.inputs.time_s, d.inputs.hr_bpm},
                 cvsid::PiecewiseLinear{d.inputs.time_s, d.inputs.workload}};
  std::vector<double> times;
  for (double t : d.measurements.time_s)
    if (t <= until) times.push_back(t);
  M model;
  cvsid::Cvodes<M> cv(model, p, &in, o);
  const double t0 = d.inputs.time_s.front();
  cvsid::BeatReadings<M> br(model, p, &in, times, {site}, t0, 1e-3, false, cvsid::BeatReadings<M>::Extrema::Exact);
  cvsid::Observer* obs[] = {&br};
  Run r;
  const double c0 = cpu_now();
  const auto out = cv.run(t0, cv.initial_state(), times.back(), obs);
  r.cpu = cpu_now() - c0;
  r.steps = out.steps;
  r.ok = out.ok() && br.complete();
  r.msg = out.message;
  r.pr.sbp = br.series()[0].sbp;
  r.pr.dbp = br.series()[0].dbp;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  std::string cohort = std::string(CVSID_SOURCE_DIR) + "/data/sets/synthetic/patients.csv", free = "K2,T1,T2";
  std::string rtols = "1e-4,1e-5,1e-6";
  int patient = 0, repeat = 1;
  double ref_rtol = 1e-10, cv_rtol = 1e-6, until = INFINITY;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--cohort") cohort = next();
    else if (a == "--patient") patient = std::stoi(next());
    else if (a == "--free") free = next();
    else if (a == "--rtols") rtols = next();
    else if (a == "--ref-rtol") ref_rtol = std::stod(next());
    else if (a == "--cvodes-rtol") cv_rtol = std::stod(next());
    else if (a == "--until") until = std::stod(next());
    else if (a == "--repeat") repeat = std::stoi(next());
  }
  const auto bp = cvsid::bench::load_bench_patient(cohort, patient, free);
  if (!bp) return 2;
  const auto& pt = bp->patient;
  const auto& d = bp->data;
  const std::vector<int>& sens = bp->sens;
  const size_t ns = sens.size();
  const auto p = cvsid::default_params(M::params());
  const Run ref = reference(d, pt.site, until, ref_rtol, p);
  if (!ref.ok) {
    std::fprintf(stderr, "reference run failed: %s\n", ref.msg.c_str());
    return 3;
  }
  const size_t R = ref.pr.sbp.size();
  // Reference Jacobian (d reading / d ln p): central differences of reference runs with steps
  // 1e-3 and 2e-3 in ln p. Where the two disagree by more than 5e-4 of the column's largest entry
  // the reading is not smooth there (a beat's extremum at its window's edge switching between
  // two candidates): such entries are counted and left out of the comparison.
  std::vector<double> jref(2 * R * ns), jref2(2 * R * ns);
  for (size_t q = 0; q < ns; ++q)
    for (double h : {1e-3, 2e-3}) {
      std::vector<double> up = p, dn = p;
      up[sens[q]] *= std::exp(h);
      dn[sens[q]] *= std::exp(-h);
      const Run a = reference(d, pt.site, until, ref_rtol, up);
      const Run b = reference(d, pt.site, until, ref_rtol, dn);
      std::vector<double>& j = h < 1.5e-3 ? jref : jref2;
      for (size_t k = 0; k < R; ++k) {
        j[(2 * k) * ns + q] = (a.pr.sbp[k] - b.pr.sbp[k]) / (2 * h);
        j[(2 * k + 1) * ns + q] = (a.pr.dbp[k] - b.pr.dbp[k]) / (2 * h);
      }
    }
  std::vector<char> smooth(2 * R * ns, 1);
  size_t n_rough = 0;
  for (size_t q = 0; q < ns; ++q) {
    double cmax = 0;
    for (size_t row = 0; row < 2 * R; ++row) cmax = std::max(cmax, std::abs(jref[row * ns + q]));
    for (size_t row = 0; row < 2 * R; ++row)
      if (std::abs(jref[row * ns + q] - jref2[row * ns + q]) > 5e-4 * cmax) smooth[row * ns + q] = 0, ++n_rough;
  }
  std::printf("patient %s, %zu readings to %.0f s, free %s; reference: CVODES rtol %g (%.1f s CPU, %ld steps); "
              "%zu of %zu Jacobian entries not smooth (left out)\n",
              pt.id.c_str(), R, ref.pr.sbp.empty() ? 0.0 : d.measurements.time_s[R - 1], free.c_str(), ref_rtol, ref.cpu,
              ref.steps, n_rough, 2 * R * ns);
  std::printf("| integrator | rtol | cpu s per run (with derivatives) | steps | max reading error (mmHg) | Jacobian error (rel. to column max) |\n");
  std::printf("|---|---|---|---|---|---|\n");
  auto report = [&](const char* name, double rtol, const Run& r) {
    if (!r.ok) {
      std::printf("| %s | %g | FAILED: %s | | | |\n", name, rtol, r.msg.c_str());
      return;
    }
    double err = 0, jerr = 0;
    for (size_t k = 0; k < R; ++k) {
      err = std::max(err, std::abs(r.pr.sbp[k] - ref.pr.sbp[k]));
      err = std::max(err, std::abs(r.pr.dbp[k] - ref.pr.dbp[k]));
    }
    if (r.pr.dsbp.size() != R * ns) {  // a run without derivatives (the plain CVODES peer)
      std::printf("| %s | %g | %.3f | %ld | %.2e | (no derivatives) |\n", name, rtol, r.cpu, r.steps, err);
      std::fflush(stdout);
      return;
    }
    for (size_t q = 0; q < ns; ++q) {
      double cmax = 0, e = 0;
      for (size_t row = 0; row < 2 * R; ++row) cmax = std::max(cmax, std::abs(jref[row * ns + q]));
      for (size_t k = 0; k < R; ++k) {
        const double pq = p[sens[q]];
        if (smooth[(2 * k) * ns + q]) e = std::max(e, std::abs(r.pr.dsbp[k * ns + q] * pq - jref[(2 * k) * ns + q]));
        if (smooth[(2 * k + 1) * ns + q])
          e = std::max(e, std::abs(r.pr.ddbp[k * ns + q] * pq - jref[(2 * k + 1) * ns + q]));
      }
      jerr = std::max(jerr, cmax > 0 ? e / cmax : e);
      if (std::getenv("CVSID_BENCH_DEBUG"))
        for (size_t k = 0; k < R; ++k)
          std::printf("  q%zu k%zu sbp %.6g ref %.6g   dbp %.6g ref %.6g\n", q, k, r.pr.dsbp[k * ns + q] * p[sens[q]],
                      jref[(2 * k) * ns + q], r.pr.ddbp[k * ns + q] * p[sens[q]], jref[(2 * k + 1) * ns + q]);
    }
    std::printf("| %s | %g | %.3f | %ld | %.2e | %.2e |\n", name, rtol, r.cpu, r.steps, err, jerr);
    std::fflush(stdout);
  };
  for (const auto& rs : split_list(rtols)) {
    const double rtol = std::stod(rs);
    report("lanes", rtol, run(d, pt.site, until, rtol, fit::FitIntegrator::lanes, p, sens, repeat));
  }
  report("cvodes+sens", cv_rtol, run(d, pt.site, until, cv_rtol, fit::FitIntegrator::cvodes, p, sens));
  report("cvodes plain", cv_rtol, run(d, pt.site, until, cv_rtol, fit::FitIntegrator::cvodes, p, {}));
  return 0;
}
