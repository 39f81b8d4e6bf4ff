// `cvsid simulate ... --batch params.csv`: many instances of one model, one row each, integrated
// by the vectorized batch integrator (core/batch) or by CVODES instance by instance, in parallel
// with --threads, written as /batch (docs/schema.md). Called from cli/cmd_simulate.cpp.
#pragma once
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"

namespace cvsid::cli {

struct SimulateBatchArgs {
  ModelKind model = ModelKind::OpenLoop;  // as `simulate`
  models::ValveMode valves = models::ValveMode::Timed;
  std::string csv;                       // --batch: instance_id (optional, first), then docs/model.md names
  Integrator integrator = Integrator::batch;  // batch | cvodes
  std::string inputs, protocol;          // closed-loop: one input protocol shared by all instances
  int beats = 0;                         // 0: not given (default 40 beats of the base period)
  double duration = 0;                   // s; 0: not given
  double reading_every = 0;              // s (--sample-every); 0: one reading per base beat
  Tolerances tol;                        // --rtol, --atol
  std::vector<std::string> sets;         // --set NAME=VALUE: the base every row starts from
  std::string parameter_set;             // --parameter-set NAME: the defaults --set starts from
  std::string out;
  bool force = false;                    // --force (results/output_file.hpp)
  double max_output_gb = 4;              // --max-output (base/limits.hpp)
  double steady_tol = 0;                 // --until-steady TOL (open-loop): each instance runs to its own
  int max_beats = 2000;                  //   periodic steady state, at most max_beats of its own period
};

// Throws InputError for bad input ("<csv>:<line>:<column>: ..." for the batch file). Failing
// instances do not throw: they get a status and message in /batch.
void simulate_batch(const SimulateBatchArgs& a, const Common& common);

}  // namespace cvsid::cli
