// Uses the installed cvsid::core the way an outside project would: model A, 40 beats from its
// initial state with timed valves, and the aortic reading of beat 40 against docs/model.md's
// reference of an independent solver (119.6/80.5 mmHg, within 0.5 as test_open_loop checks).
#include <cmath>
#include <cstdio>

#include "core/models/open_loop.hpp"
#include "core/simulate.hpp"

int main() {
  using cvsid::models::OpenLoop;
  const OpenLoop model{};
  const auto p = cvsid::default_params(OpenLoop::params());
  cvsid::SimulationSpec spec;
  spec.t_end = 40 * 0.75;
  const cvsid::SimulationResult r = cvsid::simulate(model, p, nullptr, cvsid::CvodesOptions{}, spec);
  if (!r.outcome.ok() || r.readings.empty() || r.readings[0].sbp.empty()) {
    std::fprintf(stderr, "consumer: model A run failed: %s\n", r.outcome.message.c_str());
    return 1;
  }
  const double sbp = r.readings[0].sbp.back(), dbp = r.readings[0].dbp.back();
  std::printf("consumer: model A beat %d aorta %.2f/%.2f mmHg (reference 119.6/80.5)\n", r.beats, sbp, dbp);
  return (r.beats == 40 && std::abs(sbp - 119.6) < 0.5 && std::abs(dbp - 80.5) < 0.5) ? 0 : 1;
}
