// Parameter studies (`cvsid study`): configuration, per-sample simulation and outputs, analysis.
//
// A study samples factors — model parameters with a distribution, and the covariates age and
// sex — with a design (studies/design.hpp), maps every sample onto a full parameter vector
// (configured values, then the sample's factor values, then the covariate model,
// studies/covariates.hpp), simulates it over a protocol with the batch integrator
// (core/batch/run_batch.hpp; or CVODES per sample) and reduces each run to Q outputs. The
// indices of studies/sensitivity.hpp follow from the outputs (Saltelli and Morris designs).
//
// Config (TOML, toml++; unknown keys are rejected; errors are InputError
// "<file>[:<line>]: <dotted key>: <rule>"):
//   model = "closed-loop" (model D) | "open-loop" (model A; valves = "timed"|"pressure")
//   seed = 1                        design and bootstrap seed (integer >= 0)
//   output_dt_s = 0.001             grid of the window statistics (s)
//   [protocol]   builtin = "rest"|"walk"|"run"|"bruce" with that protocol's options
//                  (data/protocols.hpp: rest: duration_s, hr_bpm, dt_s; walk/run: duration_s,
//                  hr_rest_bpm, hr_bpm, workload, hr_lag_s, workload_lag_s, dt_s; bruce: rest_s,
//                  n_stages, stage_s, recovery_s, hr_rest_bpm, hr_peak_bpm, hr_recovery_bpm,
//                  hr_lag_s, workload_lag_s, dt_s)
//                | file = "inputs.csv" (time_s,hr_bpm,workload; relative to the config) with
//                  optional stage_ends_s = [t, ...] and exercise_s = [start, end]
//                | (open-loop) duration_s = S
//                end_s = S        optional: stop the simulation there
//                Phases: rest -> "rest"; walk/run -> "exercise"; bruce -> "rest", "stage1".."stageN",
//                "recovery" (exercise = the stages); file -> "stage1".."stageK".
//   [solver]     integrator = "lanes" (the fit kernel, closed-loop only and its default: samples share a
//                pack's step sequence) | "batch" (RODAS4 on SIMD lanes, open-loop default) | "cvodes";
//                rtol = 1e-6, atol = 1e-6
//                (ml, ml/s), h_max = 0 (s, 0 = none), max_steps = 5000000
//   [parameters] NAME = { dist = "uniform"|"log-uniform", min, max [, levels] }
//                     | { dist = "normal", mean, sd } | { dist = "lognormal", median, sigma_log }
//                     | [min, max]  (uniform)
//   [fixed]      NAME = value       (parameters held at a value other than docs/model.md's)
//   [covariates] age = years | { min, max [, levels] } (uniform);  sex = "M" | "F" | ["M", "F"]
//                (a varied covariate is a design factor: columns "age" and "sex" (1 = female));
//                fixed defaults age 40, sex "M".
//   [covariate_model] NAME = "formula" (studies/covariates.hpp). With [covariates] and no
//                [covariate_model], docs/model.md's default K2(age, sex) applies; an empty
//                [covariate_model] table means no covariate effect.
//   [design]     type = "grid" (levels = 3 per factor unless the factor says) | "lhs" (N) |
//                "sobol" (N base samples: M = N (P + 2); bootstrap = 1000, confidence = 0.95) |
//                "morris" (r trajectories, levels = 4 even)
//   [[outputs]]  kind = "max"|"min"|"mean"|"range" of an observable (observable = "p_ao", "emax",
//                  ...) over a window: window = "all" | "exercise" | a phase name, or from_s/to_s;
//                  "range" gives two outputs (<name>_min, <name>_max)
//                | kind = "peak_sbp" (max of p_<site> over the window = the highest beat SBP)
//                | kind = "sbp"|"dbp"|"map" (beat-wise, docs/model.md Observables) at site = "ao"|"sa"...
//                  at at_s = t | [t, ...] or at = "stage_ends" (the end of every phase)
//                | kind = "recovery_time": the time after the end of exercise until the beat MAP at
//                  site (readings every every_s = 1 s) is first within tolerance_mmHg = 5 of its
//                  value at the start of exercise (NaN when it does not recover before the end)
//                name = "..." optional (default from kind, observable/site, window or time).
//
// Outputs are NaN for a failed sample. Status per sample: core/status.hpp RowStatus (the
// sample's SimStatus, Invalid: a sampled parameter breaks its docs/model.md rule, not
// simulated; NotRun: not computed yet, only in files of an interrupted run).
//
// Bit-identity: a sample's parameters depend only on (config, sample index); its simulation
// and outputs only on its parameters (the batch integrator is lane-wise); the indices reduce in
// sample order. Results are therefore identical for any thread count, batch size, process count
// or resume point. Thread-safety: evaluate_samples parallelises internally (OpenMP, `threads`);
// all other functions are pure.
#pragma once
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/params.hpp"
#include "core/status.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"
#include "studies/covariates.hpp"
#include "studies/design.hpp"
#include "studies/sensitivity.hpp"

namespace cvsid::studies {

struct Phase {
  std::string name;
  double t0 = 0, t1 = 0;  // s
};

struct OutputSpec {
  enum class Kind { Max, Min, Mean, Sbp, Dbp, Map, RecoveryTime };
  Kind kind = Kind::Max;
  std::string name;
  std::string observable;   // window kinds
  int obs = -1;             // index of the observable in the model's observable_names()
  double t0 = 0, t1 = 0;    // window [t0, t1] (s); readings: t1 is the reading time
  std::string site = "ao";  // readings and recovery_time
  double tol_mmHg = 5, every_s = 1;
};

struct SolverSpec {
  Integrator integrator = Integrator::batch;  // batch | cvodes | lanes (default for closed-loop: study_config.cpp)
  Tolerances tol;
};

// Which column of a sample a factor fills.
inline constexpr int kFactorAge = -1, kFactorSex = -2;

struct StudyConfig {
  std::string source;               // config file as given
  std::string resolved;             // the resolved configuration (TOML); --resume compares it
  ModelKind model = ModelKind::ClosedLoop;   // closed-loop | open-loop
  models::ValveMode valves = models::ValveMode::Timed;  // open-loop only
  std::string protocol;             // built-in name or the resolved inputs path
  std::vector<std::string> files;   // every file the config names (the inputs path): inputs of the run, never --out
  // A built-in protocol's options as configured, defaults included (monostate: a file or open-loop).
  std::variant<std::monostate, data::RestOptions, data::SteadyExerciseOptions, data::BruceOptions> protocol_options;
  data::InputSeries inputs;         // closed-loop: HR and workload
  double t_end = 0;                 // s
  std::vector<Phase> phases;
  bool has_exercise = false;
  double exercise_t0 = 0, exercise_t1 = 0;
  std::vector<double> base;         // parameters before the design and the covariate model
  std::vector<Factor> factors;      // design columns
  std::vector<int> factor_param;    // parameter index, kFactorAge or kFactorSex
  bool covariates = false;          // a [covariates] table was given
  double age = 40, sex_female = 0;  // fixed covariate values (when not factors)
  CovariateModel covariate_model;
  bool covariate_model_default = false;  // no [covariate_model] table: docs/model.md's default rule
  DesignSpec design;
  int bootstrap = 1000;
  double confidence = 0.95;
  double output_dt_s = 1e-3;
  std::vector<OutputSpec> outputs;
  SolverSpec solver;
  std::uint64_t seed = 1;

  std::span<const ParamInfo> table() const;  // the model's parameter table
};

StudyConfig read_study_config(const std::filesystem::path& path);
StudyConfig parse_study_config(std::string_view text, const std::string& source, const std::filesystem::path& base_dir);
// The resolved configuration (StudyConfig::resolved): every key with its value, defaults
// included, in the order of the keys above; numbers in the shortest text that reads back as the
// same double (base/format.hpp).
std::string to_toml(const StudyConfig& c);

std::vector<std::string> factor_names(const StudyConfig& c);  // /study/param_names
std::vector<std::string> output_names(const StudyConfig& c);  // /study/output_names

struct SampleParams {
  double age = 0, sex_female = 0;
  std::vector<double> p;  // full parameter vector (model table order)
  std::string invalid;    // non-empty: the rule a value breaks
};
SampleParams sample_params(const StudyConfig& c, const Design& d, std::size_t row);

// Samples that run as one unit: with the lanes integrator sample i shares its pack of SIMD lanes
// with the other samples of unit i / sample_unit(c) (the kernel's numbers depend, within the
// tolerance, on pack-mates), so ranks own whole units and batches end on unit boundaries — the
// same sample gives bitwise the same numbers for any rank count, batch size or resume point.
// 1 for the other integrators.
std::size_t sample_unit(const StudyConfig& c);

// End (exclusive index into `pending`, the samples still to run in ascending order) of the batch
// that starts at pending[b]: about `B` samples, extended so the batch ends on a unit boundary.
std::size_t batch_end(const StudyConfig& c, std::span<const std::size_t> pending, std::size_t b, std::size_t B);

// Samples per committed batch for `pending` samples still to run: a tenth of them (so a small study
// still reports progress), within [lanes x threads, 16 x lanes x threads] — at the upper end
// lanes idle at a batch's end for at most one sample each in 16. lanes: the SIMD width of the
// batch integrator, 1 for CVODES. The batch size changes no result.
std::size_t default_batch_size(const StudyConfig& c, int threads, std::size_t pending);

// Simulates the samples rows[k] and writes outputs[k Q + q] and status[k] (k < rows.size()).
// Never throws for a failing sample.
void evaluate_samples(const StudyConfig& c, const Design& d, std::span<const std::size_t> rows, int threads,
                      std::span<double> outputs, std::span<RowStatus> status);

struct Analysis {
  std::optional<SobolIndices> sobol;     // Saltelli designs
  std::optional<MorrisIndices> morris;   // Morris designs
  // With [covariates]: per sample age (years), sex ("M"/"F") and the values of the parameters
  // the covariate model sets (after it), one vector per rule.
  std::vector<double> age;
  std::vector<std::string> sex;
  std::vector<std::string> covariate_params;
  std::vector<std::vector<double>> covariate_values;
};
// outputs: (M, Q) for every row of the design.
Analysis analyze(const StudyConfig& c, const Design& d, std::span<const double> outputs);

}  // namespace cvsid::studies
