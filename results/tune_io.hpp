// Writes a controller-tuning study as the /tune group of docs/schema.md:
//   /tune/param_names (P) str, /tune/grid (M, P), /tune/metric_names (Q) str, /tune/metrics (M, Q),
//   /tune/stable (M) int64, /tune/status (M) int64, /tune/message (M) str,
//   /tune/max_pole_real_per_s (M)                         — only when the study had a [grid];
//   /tune/optimum/{param_names, param_values, all_param_names, all_params, metrics,
//   constraint_names, constraint_sense, constraint_bounds, constraint_values, active_constraints,
//   time_s, p_ref, p_sa, u} with attributes alpha, minimize, objective, result, evaluations,
//   feasible, stable, max_pole_real_per_s                 — only when it had an [optimize] table.
// Attributes of /tune: model ("controller"), reference (the reference file).
// The study reaches it as a plain TuneTable (as a batch reaches batch_io.hpp as a BatchTable;
// cli/cmd_tune.cpp fills it from studies::TuneResult). Not thread-safe (results::File).
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "results/h5file.hpp"

namespace cvsid::results {

struct TuneTable {
  std::string reference_file;                  // attribute reference
  std::vector<std::string> param_names;        // grid axes (P); empty: no grid
  std::vector<double> grid;                    // (M, P)
  std::vector<std::string> metric_names;       // (Q)
  std::vector<double> metrics;                 // (M, Q)
  std::vector<std::int64_t> stable, status;    // (M) 0/1, SimStatus codes
  std::vector<double> max_pole_real;           // (M) 1/s
  std::vector<std::string> message;            // (M)
  struct Optimum {
    std::vector<std::string> param_names;      // free parameters (K)
    std::vector<double> param_values;          // (K)
    std::vector<double> params;                // every model C parameter (NP), table order
    std::string minimize, result;
    double objective = 0, max_pole_real = 0;
    std::vector<double> metrics;               // (Q)
    std::vector<std::string> constraint_names, constraint_sense;  // (C)
    std::vector<double> constraint_bounds, constraint_values;     // (C)
    std::vector<std::int64_t> active;          // (C) 0/1
    bool feasible = false, stable = false;
    std::int64_t evaluations = 0;
    std::vector<double> time_s, p_ref, p_sa, u;  // (T)
  };
  std::optional<Optimum> optimum;              // only with an [optimize] table
};

void write_tune(File& f, const TuneTable& t);

}  // namespace cvsid::results
