#include "core/batch/envelope.hpp"

#include <algorithm>
#include <cmath>

#include "base/format.hpp"

namespace cvsid::batch {

void EnvelopeOptions::validate() const {
  if (!(tol > 0 && std::isfinite(tol))) throw InputError("envelope tol=" + significant(tol) + ": must be finite and > 0");
  if (exact_beats < 2) throw InputError("envelope exact_beats=" + std::to_string(exact_beats) + ": must be >= 2");
  if (max_jump < 2) throw InputError("envelope max_jump=" + std::to_string(max_jump) + ": must be >= 2");
  if (!(section_phase >= 0.5 && section_phase <= 0.95))
    throw InputError("envelope section_phase=" + significant(section_phase) + ": must be within [0.5, 0.95]");
}

std::vector<double> section_times(const PiecewiseLinear& hr, double t0, double phi0, double theta, double t_end) {
  // Phase at time t: phi0 + integral_t0^t HR/60. On a linear piece HR = h + r tau the phase
  // gains (h tau + r tau^2 / 2) / 60; the tau reaching a gain g is 2 g / (h + sqrt(h^2 + 2 r g))
  // (the root without cancellation).
  std::vector<double> knots{t0};
  for (double k : hr.t)
    if (k > t0 && k < t_end) knots.push_back(k);
  knots.push_back(t_end);
  std::vector<double> out;
  double phi = phi0;
  double target = std::floor(phi0 - theta) + 1 + theta;  // first section after t0
  for (size_t i = 0; i + 1 < knots.size(); ++i) {
    const double a = knots[i], b = knots[i + 1];
    const double h = hr.at(a), r = (hr.at(b) - h) / (b - a);
    const double gain_ab = (h * (b - a) + 0.5 * r * (b - a) * (b - a)) / 60.0;
    while (target <= phi + gain_ab) {
      const double g = (target - phi) * 60.0;
      const double tau = 2 * g / (h + std::sqrt(std::max(0.0, h * h + 2 * r * g)));
      const double ts = a + tau;
      if (ts > t0 && ts < t_end) out.push_back(ts);
      target += 1;
    }
    phi += gain_ab;
  }
  return out;
}

std::vector<double> input_kinks(const InputSignals& in, double t0, double t_end, double fraction) {
  std::vector<double> out;
  for (const PiecewiseLinear& c : in.channels) {
    if (c.t.size() < 3) continue;
    double lo = c.y.front(), hi = c.y.front();
    for (size_t i = 0; i < c.t.size(); ++i)
      if (c.t[i] >= t0 && c.t[i] <= t_end) lo = std::min(lo, c.y[i]), hi = std::max(hi, c.y[i]);
    const double limit = fraction * (hi - lo);  // per second
    for (size_t i = 1; i + 1 < c.t.size(); ++i) {
      if (c.t[i] <= t0 || c.t[i] >= t_end) continue;
      const double before = (c.y[i] - c.y[i - 1]) / (c.t[i] - c.t[i - 1]);
      const double after = (c.y[i + 1] - c.y[i]) / (c.t[i + 1] - c.t[i]);
      if (std::abs(after - before) > limit) out.push_back(c.t[i]);
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

bool inside(const std::vector<std::pair<double, double>>& exact, double a, double b) {
  for (const auto& [lo, hi] : exact)
    if (lo <= a && b <= hi) return true;
  return false;
}

double interpolate(const std::vector<double>& t, const std::vector<double>& v, double at) {
  if (t.empty()) return std::numeric_limits<double>::quiet_NaN();
  if (at <= t.front()) return v.front();
  if (at >= t.back()) return v.back();
  const size_t i = static_cast<size_t>(std::upper_bound(t.begin(), t.end(), at) - t.begin()) - 1;
  const double w = (at - t[i]) / (t[i + 1] - t[i]);
  return v[i] + w * (v[i + 1] - v[i]);
}

}  // namespace cvsid::batch
