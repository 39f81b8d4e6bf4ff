#include <cstdio>
#include <cmath>
#include <string>

#include "core/batch/rosenbrock.hpp"

namespace cvsid::batch {

static std::string num(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

void BatchOptions::validate() const {
  // rtol below ~10 u would ask for more than double precision can deliver (rodas.f's limit).
  // Above 0.1 the error control no longer resolves a heart beat (docs/limits.md, as CVODES).
  if (!(rtol >= 1e-14 && rtol <= 0.1)) throw InputError("rtol=" + num(rtol) + ": must be within [1e-14, 0.1]");
  if (!(atol > 0 && std::isfinite(atol))) throw InputError("atol=" + num(atol) + ": must be finite and > 0");
  if (!(h_min > 0)) throw InputError("h_min=" + num(h_min) + ": must be > 0 s");
  if (!(h_init >= h_min)) throw InputError("h_init=" + num(h_init) + ": must be >= h_min=" + num(h_min) + " s");
  if (!(h_max >= 0)) throw InputError("h_max=" + num(h_max) + ": must be >= 0 s (0 = no limit)");
  if (h_max > 0 && h_max < h_min) throw InputError("h_max=" + num(h_max) + ": must be >= h_min=" + num(h_min) + " s");
  if (max_steps < 1) throw InputError("max_steps=" + std::to_string(max_steps) + ": must be >= 1");
}

}  // namespace cvsid::batch
