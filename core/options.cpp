#include <cmath>
#include <string>

#include "core/cvodes.hpp"
#include "base/format.hpp"

namespace cvsid {


void CvodesOptions::validate() const {
  // Above 0.1 the error control no longer resolves a heart beat (docs/limits.md); an infinite
  // atol switches it off without a word, so both are refused.
  if (!(rtol > 0 && rtol <= 0.1)) throw InputError("rtol=" + significant(rtol) + ": must be within (0, 0.1]");
  if (!(atol > 0 && std::isfinite(atol))) throw InputError("atol=" + significant(atol) + ": must be finite and > 0");
  if (max_steps < 1) throw InputError("max_steps=" + std::to_string(max_steps) + ": must be >= 1");
  if (!(h_max >= 0)) throw InputError("h_max=" + significant(h_max) + ": must be >= 0 (0 = no limit)");
  if (max_order < 1 || max_order > 5) throw InputError("max_order=" + std::to_string(max_order) + ": must be within 1..5");
}

}  // namespace cvsid

#include "base/limits.hpp"
#include "core/simulate.hpp"
namespace cvsid {
void SimulationSpec::validate() const {
  if (!(t_end > 0 && std::isfinite(t_end))) throw InputError("duration=" + significant(t_end) + ": must be finite and > 0 s");
  if (steady_tol != 0 && !limits::plausible_steady_tol(steady_tol))
    throw InputError("until-steady=" + significant(steady_tol) + ": " + limits::kSteadyTolRule);
  if (!limits::interval_violation(sample_dt).empty())
    throw InputError("sample-every=" + significant(sample_dt) + ": " + limits::interval_violation(sample_dt));
  for (double t : reading_times)
    if (!std::isfinite(t)) throw InputError("reading time is not finite");
}
}  // namespace cvsid
