// Where model D's CVODES steps go within a beat: steps, restarts (valve and phase kinks, see
// core/cvodes.hpp), error-test and convergence failures per beat, and the steps in each 50 ms
// of the cardiac cycle over the last 10 beats, at constant HR and workload, for each
// combination of tolerance and BDF order limit. The numbers behind docs/benchmarks.md's model D step rows
// paragraph: the step count has a floor set by the ~12 kinks per beat (BDF restarts at order 1
// after each and climbs back one order at a time), not by the accuracy asked for.
//
//   bench_step_profile [--rtols 1e-3,1e-4,1e-6] [--orders 5] [--hr 80] [--workload 0]
//                      [--duration 60]
//
// atol = rtol (ml, ml/s), as `cvsid fit --rtol R --atol R`; docs/model.md's default parameters and
// initial state. CPU time of this process. Lines starting with '|' are the summary table.
#include <cstdio>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "core/cvodes.hpp"
#include "core/models/closed_loop.hpp"
#include "core/params.hpp"

namespace {

using M = cvsid::models::ClosedLoop;
using cvsid::bench::cpu_now;
using cvsid::bench::number_list;

// Counts the accepted steps starting in each bin of the cardiac cycle after t_from.
class PhaseHistogram final : public cvsid::Observer {
 public:
  PhaseHistogram(double period, double t_from, double bin) : period_(period), t_from_(t_from), bin_(bin),
      counts_(static_cast<size_t>(period / bin) + 1, 0) {}
  bool on_step(double t_lo, double, double, const cvsid::DenseView&) override {
    if (t_lo >= t_from_) {
      const double tau = t_lo - period_ * static_cast<long>(t_lo / period_);
      ++counts_[static_cast<size_t>(tau / bin_)];
    }
    return true;
  }
  const std::vector<long>& counts() const { return counts_; }

 private:
  double period_, t_from_, bin_;
  std::vector<long> counts_;
};

}  // namespace

int main(int argc, char** argv) {
  std::string rtols = "1e-3,1e-4,1e-6", orders = "5";
  double hr = 80, workload = 0, duration = 60;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--rtols") rtols = next();
    else if (a == "--orders") orders = next();
    else if (a == "--hr") hr = std::stod(next());
    else if (a == "--workload") workload = std::stod(next());
    else if (a == "--duration") duration = std::stod(next());
  }
  const double period = 60.0 / hr, bin = 0.05, last10 = duration - 10 * period;
  const double beats = duration / period;
  const M model;
  const auto p = cvsid::default_params(M::params());
  cvsid::InputSignals in;
  in.channels = {cvsid::PiecewiseLinear{{0.0, 1.0}, {hr, hr}}, cvsid::PiecewiseLinear{{0.0, 1.0}, {workload, workload}}};
  std::printf("model D, HR %.0f bpm, workload %.2f, %.0f s (%.1f beats), atol = rtol\n", hr, workload, duration, beats);
  std::printf("| rtol | max order | CPU s | steps/beat | restarts/beat | err-test fails/beat | conv fails/beat |\n");
  std::vector<std::string> names;
  std::vector<std::vector<long>> hist;
  for (double rtol : number_list(rtols))
    for (double order : number_list(orders)) {
      cvsid::CvodesOptions o;
      o.rtol = o.atol = rtol;
      o.max_order = static_cast<int>(order);
      cvsid::Cvodes<M> cv(model, p, &in, o);
      PhaseHistogram h(period, last10, bin);
      cvsid::Observer* obs[] = {&h};
      const double t0 = cpu_now();
      const auto out = cv.run(0.0, cv.initial_state(), duration, obs);
      const double cpu = cpu_now() - t0;
      if (!out.ok()) std::printf("rtol %g order %g: %s\n", rtol, order, out.message.c_str());
      std::printf("| %g | %d | %.2f | %.0f | %.1f | %.1f | %.1f |\n", rtol, o.max_order, cpu, out.steps / beats,
                  out.restarts / beats, out.err_test_fails / beats, out.conv_fails / beats);
      char name[32];
      std::snprintf(name, sizeof name, "%d/%g", o.max_order, rtol);
      names.push_back(name);
      hist.push_back(h.counts());
    }
  std::printf("\nsteps per beat in each 50 ms of the cycle (last 10 beats), columns: max order/rtol\n  ms    ");
  for (const auto& n : names) std::printf(" %10s", n.c_str());
  std::printf("\n");
  for (size_t b = 0; b * bin < period; ++b) {
    std::printf("%4.0f-%-4.0f", 1000 * b * bin, 1000 * (b + 1) * bin);
    for (const auto& hc : hist) std::printf(" %10.1f", hc[b] / 10.0);
    std::printf("\n");
  }
}
