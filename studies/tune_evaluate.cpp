// `cvsid tune`: the metrics of one parameter vector of model C (studies/tuning.hpp).
#include "studies/tuning.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/batch/solo.hpp"
#include "base/error.hpp"
#include "core/models/controller.hpp"
#include "studies/tune_metrics.hpp"

namespace cvsid::studies {

using models::Controller;
using C = Controller;
using namespace tune;

Evaluation evaluate(const TuneConfig& c, const std::vector<double>& p, bool traces) {
  Evaluation ev;
  ev.metrics.assign(NQ, std::numeric_limits<double>::quiet_NaN());
  ev.max_pole_real = C::max_pole_real(p.data());
  ev.stable = ev.max_pole_real < 0;
  if (!ev.stable) {
    ev.message = "closed loop unstable (largest pole real part " + significant(ev.max_pole_real, 17) + " 1/s): not simulated";
    return ev;
  }
  const CvodesOptions opt{c.tol};
  const batch::BatchOptions bopt{c.tol};
  auto run = [&](const PiecewiseLinear& ref, double t0, double t1, double dt, double p_ref0) {
    return c.integrator == Integrator::batch ? models::simulate_controller<batch::Solo<C>>(p, ref, t0, t1, dt, bopt, p_ref0)
                                   : models::simulate_controller(p, ref, t0, t1, dt, opt, p_ref0);
  };
  // Tracking of the reference, from the steady state of its first sample.
  const double t0 = c.reference.time_s.front();
  auto r = run(as_signal(c.reference), t0, t0 + c.duration_s, c.sample_every_s, std::numeric_limits<double>::quiet_NaN());
  if (!r.outcome.ok()) {
    ev.status = r.outcome.status;
    ev.message = "reference run: " + r.outcome.message;
    return ev;
  }
  const size_t nq = r.obs_names.size(), T = r.time.size();
  double sum2 = 0, emax = 0, umax = -std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < T; ++k) {
    const double psa = r.obs[k * nq + 0], u = r.obs[k * nq + 1], pref = r.obs[k * nq + 2];  // observable_names order
    sum2 += (psa - pref) * (psa - pref);
    emax = std::max(emax, std::abs(psa - pref));
    umax = std::max(umax, u);
    if (traces) ev.time_s.push_back(r.time[k]), ev.p_ref.push_back(pref), ev.p_sa.push_back(psa), ev.u.push_back(u);
  }
  ev.metrics[RMS] = std::sqrt(sum2 / T);
  ev.metrics[MAXERR] = emax;
  ev.metrics[PEAK_U] = umax;
  // Unit step of P_ref from rest; its end value is the steady state to e^-25 unless configured.
  const double Ts = std::isnan(c.step_duration_s) ? std::clamp(25.0 / -ev.max_pole_real, 1.0, 3600.0) : c.step_duration_s;
  auto s = run(PiecewiseLinear{{0.0}, {1.0}}, 0.0, Ts, Ts / c.step_samples, 0.0);
  if (!s.outcome.ok()) {
    ev.status = s.outcome.status;
    ev.message = "step run: " + s.outcome.message;
    return ev;
  }
  const size_t S = s.time.size();
  const double y_end = s.obs[(S - 1) * nq + 0];
  double ymax = -std::numeric_limits<double>::infinity();
  size_t last_out = S;  // last sample outside the 2% band (S: none)
  for (size_t k = 0; k < S; ++k) {
    const double y = s.obs[k * nq + 0];
    ymax = std::max(ymax, y);
    if (std::abs(y - y_end) > 0.02 * std::abs(y_end)) last_out = k;
  }
  ev.metrics[SSE] = 1.0 - y_end;  // unit step
  ev.metrics[OVERSHOOT] = 100.0 * std::max(0.0, ymax - y_end) / y_end;
  ev.metrics[SETTLING] = last_out == S ? 0.0 : s.time[std::min(last_out + 1, S - 1)];
  return ev;
}

}  // namespace cvsid::studies
