// Writes many simulated instances (cvsid simulate --batch; core/batch) as the /batch group of
// docs/schema.md:
//   /batch/instance_id (N) str, param_names (P) str, params (N,P), status (N) int, message (N) str,
//   steps (N) int, reading_time_s (R), observables/<name> (N,R) (e.g. sbp_ao, dbp_sa, map_ao);
//   with --until-steady also steady (N) int, beats (N) int, steady_change (N), steady_time_s (N);
//   attributes of /batch: model, integrator, rtol, atol.
// Plain C++ inputs (no core/batch types), so studies can write the same table; batch_table builds
// it from core's results. Shapes are
// checked (std::invalid_argument on a mismatch). Not thread-safe (HDF5): call from one thread
// after the batch finished.
#pragma once
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/params.hpp"
#include "core/readings.hpp"
#include "core/status.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"
#include "results/h5file.hpp"

namespace cvsid::results {

struct BatchTable {
  std::string model, integrator;          // attributes: "open-loop", "batch" | "cvodes"
  double rtol = 0, atol = 0;              // attributes: integrator tolerances
  std::vector<std::string> instance_id;   // (N)
  std::vector<std::string> param_names;   // (P), docs/model.md names
  std::vector<double> params;             // (N, P) row-major, docs/model.md units
  std::vector<std::int64_t> status;       // (N) SimStatus codes (0 ok)
  std::vector<std::string> message;       // (N) empty when ok
  std::vector<std::int64_t> steps;        // (N) accepted integrator steps
  std::vector<double> reading_time;       // (R) s
  // name -> (N, R) row-major values in the name's unit (mmHg for sbp_/dbp_/map_); NaN = missing.
  std::vector<std::pair<std::string, std::vector<double>>> observables;
  // --until-steady only (all four (N) or all empty): steady reached (0/1), beats simulated,
  // last beat-to-beat change (mmHg, ml/s), end time of the steady beat (s; NaN when not steady).
  std::vector<std::int64_t> steady, beats;
  std::vector<double> steady_change, steady_time;
};

void write_batch(File& f, const BatchTable& t);

// The columns every batch has, from core's per-instance results (cvsid simulate --batch and
// cvsid.simulate_batch fill /batch through it): params (N rows in `table` order), status,
// message and steps from the outcomes, and the observables sbp_<site>, dbp_<site>, map_<site>
// (N, R) in `sites` order from series(i): instance i's beat-wise readings, one ReadingSeries per
// site with up to R = reading_time.size() values (NaN beyond them: not reached).
BatchTable batch_table(std::string model, Integrator integrator, const Tolerances& tol, std::vector<std::string> ids,
                       std::span<const ParamInfo> table, std::span<const std::vector<double>> params,
                       std::span<const SimOutcome> outcomes, std::vector<double> reading_time,
                       std::span<const std::string> sites,
                       const std::function<const std::vector<ReadingSeries>&(std::size_t)>& series);

}  // namespace cvsid::results
