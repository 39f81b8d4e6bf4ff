#include "core/models/baroreflex.hpp"
#include "core/model_traits.hpp"

#include "core/batch/solo.hpp"

#include <algorithm>
#include <limits>
#include <string>

#include "base/error.hpp"
#include "core/readings.hpp"

namespace cvsid::models {

static_assert(Model<Baroreflex>, "the model contract: core/model_traits.hpp");

namespace {
// docs/model.md "Model B": S-curve [reconstruction] and Table 4.1; ESV = 50 ml.
constexpr ParamInfo kParams[Baroreflex::NP] = {
    {"P_mid", "mmHg", 104, Rule::Positive, "S-curve centre (MAP of steepest baroreceptor response)"},
    {"k_s", "mmHg", 18, Rule::Positive, "S-curve width"},
    {"K1", "-", 2, Rule::NonNegative, "baroreceptor gain"},
    {"T1", "s", 4, Rule::Positive, "baroreceptor time constant"},
    {"G_h", "-", 1, Rule::NonNegative, "hypothalamus gain"},
    {"G_n", "-", 1, Rule::NonNegative, "NTS gain"},
    {"K2", "mmHg/ml", 0.48, Rule::NonNegative, "sympathetic gain"},
    {"T2", "s", 10, Rule::Positive, "sympathetic time constant"},
    {"D0", "-", 1.24, Rule::NonNegative, "denervation level"},
    {"L1", "mmHg/ml", 1.69, Rule::NonNegative, "baseline LV elastance"},
    {"ESV", "ml", 50, Rule::Positive, "end-systolic volume (ESP = Emax ESV)"},
};
constexpr const char* kStates[Baroreflex::NX] = {"x1", "S"};
constexpr const char* kObs[] = {"map", "b_prime", "b_b", "s", "emax", "esp"};
}  // namespace

std::span<const ParamInfo> Baroreflex::params() { return kParams; }
std::span<const char* const> Baroreflex::state_names() { return kStates; }
std::span<const char* const> Baroreflex::observable_names() { return kObs; }

Baroreflex::Baroreflex(const PiecewiseLinear& map) : map0(map.y.at(0)), knots(map.t) {}

double Baroreflex::next_breakpoint(double t, const double* /*p*/) const {
  // The same tolerance as model A: a knot within rounding of t counts as reached.
  const double eps = 1e-12 * (1.0 + std::abs(t));
  auto it = std::upper_bound(knots.begin(), knots.end(), t + eps);
  return it == knots.end() ? std::numeric_limits<double>::infinity() : *it;
}

PiecewiseLinear map_signal(std::span<const double> time_s, std::span<const double> sbp_mmHg,
                           std::span<const double> dbp_mmHg) {
  const size_t n = time_s.size();
  if (n == 0 || sbp_mmHg.size() != n || dbp_mmHg.size() != n)
    throw InputError("map_signal: need equally long, non-empty time/SBP/DBP series (got " + std::to_string(n) + ", " +
                     std::to_string(sbp_mmHg.size()) + ", " + std::to_string(dbp_mmHg.size()) + ")");
  PiecewiseLinear m;
  for (size_t k = 0; k < n; ++k) {
    if (!std::isfinite(time_s[k]) || !std::isfinite(sbp_mmHg[k]) || !std::isfinite(dbp_mmHg[k]))
      throw InputError("map_signal: reading " + std::to_string(k) + " is not finite");
    if (k > 0 && !(time_s[k] > time_s[k - 1]))
      throw InputError("map_signal: reading times must be strictly increasing (reading " + std::to_string(k) + ")");
    m.t.push_back(time_s[k]);
    m.y.push_back(dbp_mmHg[k] + (sbp_mmHg[k] - dbp_mmHg[k]) / 3.0);  // docs/model.md MAP_k
  }
  return m;
}

namespace {
template <class Integrator, class Options>
SimulationResult run_baroreflex(const std::vector<double>& p, const PiecewiseLinear& map, const Options& opt,
                                double sample_dt) {
  if (map.t.size() < 2)
    throw InputError("model B needs at least two blood-pressure readings spanning a positive time (got " +
                     std::to_string(map.t.size()) + ")");
  if (p.size() != static_cast<size_t>(Baroreflex::NP))
    throw InputError("model B needs " + std::to_string(Baroreflex::NP) + " parameters (got " +
                     std::to_string(p.size()) + ")");
  for (int i = 0; i < Baroreflex::NP; ++i) check_param(kParams[i], p[i], "baroreflex");
  const Baroreflex model(map);
  const InputSignals inputs{{map}};
  const double t0 = map.t.front(), t_end = map.t.back();
  return simulate_sampled<Baroreflex, Integrator>(model, p, &inputs, opt, t0, t_end, sample_dt);
}
}  // namespace

SimulationResult simulate_baroreflex(const std::vector<double>& p, const PiecewiseLinear& map,
                                     const CvodesOptions& opt, double sample_dt) {
  return run_baroreflex<Cvodes<Baroreflex>>(p, map, opt, sample_dt);
}

SimulationResult simulate_baroreflex(const std::vector<double>& p, const PiecewiseLinear& map,
                                     const batch::BatchOptions& opt, double sample_dt) {
  return run_baroreflex<batch::Solo<Baroreflex>>(p, map, opt, sample_dt);
}

}  // namespace cvsid::models
