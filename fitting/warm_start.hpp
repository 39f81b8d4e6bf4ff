// Warm starts from pilot patients (`cvsid fit --warm-start pilot:N`).
//
// Patients of one cohort tend to end near each other, so a local solve started where the others
// ended needs fewer iterations than one started at the model's defaults. A running median of the
// patients finished so far would make a patient's start, and so its result, depend on which
// patients happened to finish first (thread and rank timing), which the cohort runner rules out
// (results identical for any thread count, rank count and resume point). The deterministic form:
// the first N patients of the manifest (the pilots) are fitted from the given start, all of them
// before any other patient; every other patient then starts from the median of the pilots'
// converged estimates instead of the given start. The pilots are a fixed set and the median does
// not depend on their order, so every patient's start is fixed by the manifest alone.
//
// Instead of, not in addition to, the given start: a second start per patient would cost a second
// local solve, more than a good start saves. With --multistart > 1 the local solves start at
// Latin-hypercube points and only the first run and the --global search start at this point.
#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace cvsid::fitting {

// The patients to fit, in phases run one after the other: with pilots > 0 the pending pilots
// (index < pilots), then the other pending patients, each in manifest order (two phases even when
// one is empty, so every MPI rank takes part in the same phases); else all of them in one phase.
std::vector<std::vector<std::size_t>> pilot_phases(const std::vector<std::size_t>& pending, std::size_t pilots);

// The start of the non-pilot patients: p0 with each free parameter (indices `free`) replaced by
// the median of its estimate over the pilots (rows 0 .. pilots-1 of `estimate`, P = free.size()
// values per row) whose status is 0 (converged) and whose estimates are finite; an even count
// takes the mean of the two middle values. nullopt when no pilot converged.
std::optional<std::vector<double>> pilot_start(std::vector<double> p0, const std::vector<int>& free,
                                               const std::vector<double>& estimate,
                                               const std::vector<std::int64_t>& status, std::size_t pilots);

// The setting as the resolved configuration writes it: "none" (0) or "pilot:N".
std::string warm_start_text(std::size_t pilots);

}  // namespace cvsid::fitting
