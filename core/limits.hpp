// Resource and plausibility limits that commands check before work starts. One source for the
// numbers; docs/limits.md states each rule and its reason.
#pragma once
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "core/error.hpp"

namespace cvsid::limits {

// Plausible band of every compartment pressure: outside it the state is not a circulation any
// more (a failed instance, status core/status.hpp), whatever the integrator reports.
inline constexpr double kPressureMinMmHg = -50.0;
inline constexpr double kPressureMaxMmHg = 400.0;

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

inline std::string gb_text(double bytes) {
  char b[48];
  std::snprintf(b, sizeof b, "%.3g GB", bytes / 1e9);
  return b;
}

// Throws InputError "<what>: needs about X GB (<detail>), above <limit_name> = Y GB; <advice>".
inline void check_bytes(double need, double limit, const std::string& what, const std::string& detail,
                        const std::string& limit_name, const std::string& advice) {
  if (need <= limit) return;
  throw InputError(what + ": needs about " + gb_text(need) + " (" + detail + "), above " + limit_name + " = " +
                   gb_text(limit) + "; " + advice);
}

}  // namespace cvsid::limits
