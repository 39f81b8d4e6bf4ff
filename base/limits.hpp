// Resource and plausibility limits that commands check before work starts. One source for the
// numbers; docs/limits.md states each rule and its reason.
#pragma once
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

#include "base/error.hpp"

namespace cvsid::limits {

// Plausible band of every compartment pressure: outside it the state is not a circulation any
// more (a failed instance, status core/status.hpp), whatever the integrator reports.
inline constexpr double kPressureMinMmHg = -50.0;
inline constexpr double kPressureMaxMmHg = 400.0;
inline constexpr double kPressureBandMmHg = kPressureMaxMmHg - kPressureMinMmHg;

// Every model parameter is at most this many times its default in magnitude (defaults: the
// model tables, docs/model.md). Beyond it a compartment is rigid or a gain saturates, and the
// integrators disagree: CVODES and RODAS4 stop at t = 0, the fit kernel returns pressures of a
// rigid vessel, model B an Emax of 1e303 mmHg/ml. One rule for --set, batch rows, study samples,
// fit bounds and tune parameters (core/params.cpp check_param).
inline constexpr double kMaxParamFactor = 1e6;

// A time span or grid interval (--duration, --sample-every, --reading-every, tune sample_every_s,
// study output_dt_s): finite and > 0 s. An infinite interval leaves a grid of one NaN time.
inline std::string interval_violation(double s) { return s > 0 && s < INFINITY ? "" : "must be finite and > 0 s"; }

// A measurement noise sd (fit --sigma, fit.toml sigma, a manifest's sigma_mmHg) wider than the
// plausible pressure band leaves the readings no weight: the weighted residuals underflow and a
// fit "converges" at its start with cost 0. One rule for every place a sigma is given.
inline bool plausible_sigma(double mmHg) { return mmHg > 0 && mmHg <= kPressureBandMmHg; }
inline constexpr const char* kSigmaRule = "must be within (0, 450] mmHg (the width of the plausible pressure band)";
// The fit option (--sigma, fit.toml sigma): 0 means "estimate it from the residuals".
inline std::string fit_sigma_violation(double mmHg) {
  return mmHg == 0 || plausible_sigma(mmHg) ? "" : std::string(kSigmaRule) + ", or 0 (estimate it from the residuals)";
}

// A steady-state tolerance (simulate --until-steady TOL, mmHg and ml/s): above the pressure
// band every beat passes, so the "steady state" would be declared after the first few beats.
inline bool plausible_steady_tol(double tol) { return tol > 0 && tol <= kPressureBandMmHg; }
inline constexpr const char* kSteadyTolRule = "must be a tolerance within (0, 450] (mmHg, ml/s)";

// Input files (CSV, TOML, WFDB) larger than this are refused before reading.
inline constexpr std::uintmax_t kMaxInputBytes = std::uintmax_t{1} << 30;  // 1 GiB

// Nesting depth of a covariate formula (parentheses, function calls, ?:, prefix operators, ^):
// the parser recurses once per level, and 10,000 levels would overflow the stack.
inline constexpr int kMaxFormulaDepth = 100;

// Points of a study sample's output grid (the protocol's duration / output_dt_s): each is an
// evaluation of the window statistics, and 1e-300 s would loop for ever.
inline constexpr double kMaxOutputPoints = 1e8;

// Default of --max-output: the estimated size of one command's result in memory.
inline constexpr double kDefaultMaxOutputGB = 4.0;

// What one in-memory table (a design, a study's outputs) may take: half the physical memory.
inline double memory_budget_bytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGE_SIZE);
  return pages > 0 && page > 0 ? 0.5 * static_cast<double>(pages) * static_cast<double>(page) : 8e9;
}

// A size for messages: "512 MB", "4 GB", "1.2e+06 GB"; "more than 1e308 bytes" when not finite.
inline std::string gb_text(double bytes) {
  if (!(bytes < 1e308)) return "more than 1e308 bytes";
  char b[48];
  if (bytes < 1e9) std::snprintf(b, sizeof b, "%.3g MB", bytes / 1e6);
  else std::snprintf(b, sizeof b, "%.3g GB", bytes / 1e9);
  return b;
}

// A count for messages ("2e+09 beats"): %g, so a count beyond any integer type stays readable.
inline std::string count_text(double n) {
  char b[48];
  if (n >= 0 && n < 1e15 && n == std::floor(n)) std::snprintf(b, sizeof b, "%.0f", n);  // exact
  else std::snprintf(b, sizeof b, "%.4g", n);
  return b;
}

// The rule of --max-output (every command that has it): a finite size > 0 GB.
inline std::string max_output_violation(double gb) {
  if (gb > 0 && gb < 1e300) return "";
  return "must be a size > 0 GB (e.g. 4 or 0.5)";
}

// Throws InputError "<what>: needs about X GB (<detail>), above <limit_name> = Y GB; <advice>",
// and also when the result would not fit into half the physical memory (whatever the limit:
// --max-output 100GB on a 24 GB machine would otherwise grow until the allocation fails).
inline void check_bytes(double need, double limit, const std::string& what, const std::string& detail,
                        const std::string& limit_name, const std::string& advice) {
  if (!(need <= limit))
    throw InputError(what + ": needs about " + gb_text(need) + " (" + detail + "), above " + limit_name + " = " +
                     gb_text(limit) + "; " + advice);
  if (!(need <= memory_budget_bytes()))
    throw InputError(what + ": needs about " + gb_text(need) + " (" + detail + "), above half the physical memory (" +
                     gb_text(memory_budget_bytes()) + "); " + advice);
}

}  // namespace cvsid::limits
