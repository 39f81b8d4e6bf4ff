#include <cstdio>
#include <cmath>
#include <string>

#include "core/batch/rosenbrock.hpp"
#include "base/format.hpp"

namespace cvsid::batch {


void BatchOptions::validate() const {
  // rtol below ~10 u would ask for more than double precision can deliver (rodas.f's limit).
  // Above 0.1 the error control no longer resolves a heart beat (docs/limits.md, as CVODES).
  if (!(rtol >= 1e-14 && rtol <= 0.1)) throw InputError("rtol=" + significant(rtol) + ": must be within [1e-14, 0.1]");
  if (!(atol > 0 && std::isfinite(atol))) throw InputError("atol=" + significant(atol) + ": must be finite and > 0");
  if (!(h_min > 0)) throw InputError("h_min=" + significant(h_min) + ": must be > 0 s");
  if (!(h_init >= h_min)) throw InputError("h_init=" + significant(h_init) + ": must be >= h_min=" + significant(h_min) + " s");
  if (!(h_max >= 0)) throw InputError("h_max=" + significant(h_max) + ": must be >= 0 s (0 = no limit)");
  if (h_max > 0 && h_max < h_min) throw InputError("h_max=" + significant(h_max) + ": must be >= h_min=" + significant(h_min) + " s");
  if (max_steps < 1) throw InputError("max_steps=" + std::to_string(max_steps) + ": must be >= 1");
}

}  // namespace cvsid::batch
