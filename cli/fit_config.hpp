// The settings of `cvsid fit`: its flags, the same settings read from `--config fit.toml`, and
// the resolved configuration recorded in the output file (the root attribute `config`), which is
// itself a valid fit.toml, so `cvsid fit --config` on it reruns the fit exactly.
//
// fit.toml keys are the flag names without "--" and with '_' for '-' (cohort, model, free, site,
// multistart, global, profile, sigma, integrator, rtol, atol, sens_errcon, trial_runs, max_iterations,
// function_tolerance, parameter_tolerance, until, warm_start, threads, out, resume; population,
// random, fixed, covariates, candidates, scm, predict_from, vpc, vpc_strata, vpc_bins, bootstrap, seed), plus the tables
// [params] NAME = VALUE (= --set NAME=VALUE) and [bounds] NAME = [LOW, HIGH] (= --bounds
// NAME=LOW:HIGH). `free` is "K2,T1" or ["K2", "T1"]. A flag given on the command line overrides
// the file's value (--set and --bounds per parameter name).
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/vocabulary.hpp"
#include "fitting/fit_job.hpp"  // SensErrcon, TrialRuns and their names
#include "fitting/warm_start.hpp"

namespace cvsid::cli {

struct FitArgs {
  std::string config, cohort, model, free, site, out;
  std::string parameter_set;  // --parameter-set / parameter_set: the defaults --set starts from
  std::vector<std::string> sets, bounds;  // "NAME=VALUE", "NAME=LOW:HIGH"
  int multistart = 1, max_iterations = 50, threads = 0;
  bool profile = false, global = false, resume = false, force = false;  // force: command line only
  bool allow_outside_files = false;  // command line only: manifest files outside its folder (data/cohort.hpp)
  std::optional<Integrator> integrator;  // lanes | envelope | cvodes; none: lanes for closed-loop, cvodes for controller
  double envelope_tol = NAN;             // --integrator envelope only; NaN: its default
  fitting::SensErrcon sens_errcon = fitting::SensErrcon::on;
  fitting::TrialRuns trial_runs = fitting::TrialRuns::plain;
  // rtol/atol NaN: the integrator's default (lanes 1e-5, cvodes 1e-6; cli/cmd_fit.cpp)
  double sigma = 0, rtol = NAN, atol = NAN, until = INFINITY;
  // 0: the statistical rule (fitting/fit.hpp FitOptions)
  double function_tolerance = 0, parameter_tolerance = 1e-4;
  std::size_t warm_pilots = 0;  // --warm-start pilot:N (fitting/warm_start.hpp); 0: none
  // Population fits (fitting/population_job.hpp, fitting/population.hpp): --population,
  // --random K2, --fixed k_w,k_v, --covariates "K2: age, sex", --candidates "K2,k_v; K2,k_w".
  bool population = false;
  std::string random, fixed, covariates, candidates;
  // --scm "K2: age, sex; k_w: age": candidate relations of stepwise covariate modelling
  // (fitting/population_scm.hpp) on top of --covariates.
  std::string scm;
  // Diagnostics of the population fit (fitting/population_diagnostics.hpp): --vpc N replicates,
  // --vpc-strata COLUMN, --vpc-bins reading|time:N, --bootstrap B replicates, --seed S.
  int vpc = 0, bootstrap = 0;
  std::string vpc_strata, vpc_bins = "reading";
  std::int64_t seed = 1;
  // --omega diagonal | full | block:K2,k_w[;T1,K1]: which random effects are correlated.
  std::string omega = "diagonal";
  // --laplace-check: Newton steps on the Laplace -2LL from the alternation's fixed point.
  bool laplace_check = false;
  // --predict-from F.h5: evaluate the cohort at F.h5's population values (fitting/population_predict.hpp).
  std::string predict_from;
};

// --warm-start / warm_start: "none" -> 0, "pilot" -> kDefaultPilots, "pilot:N" (N >= 1) -> N.
// InputError "<where>: <text>: must be ..." otherwise. fitting::warm_start_text is its inverse.
inline constexpr std::size_t kDefaultPilots = 5;
std::size_t parse_warm_start(const std::string& text, const std::string& where);
using fitting::warm_start_text;

// The settings of `path` (fit.toml). InputError "<file>[:<line>]: <key>: <rule>" on a bad key.
FitArgs read_fit_config(const std::string& path);

// `file` overridden by the flags of `cli` whose names are in `given` ("--free", "--set", ...).
FitArgs merge_fit_args(const FitArgs& file, const FitArgs& cli, const std::vector<std::string>& given);


using fitting::config_differences;  // fitting/fit_job.hpp

}  // namespace cvsid::cli
