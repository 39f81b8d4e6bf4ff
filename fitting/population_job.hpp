// A population (mixed-effects) fit as `cvsid fit --population` (cli/cmd_fit_population.cpp) and
// `cvsid.fit_population` (python/src/population.cpp) run it, from typed settings: the random,
// shared and covariate grammar (--random, --fixed, --covariates, --candidates, --omega), the
// individual bounds (kPopBoundFactor unless given), the resolved configuration (a fit.toml that
// reruns the fit; the results' root attribute `config`), the settings hash a checkpoint belongs
// to, the --resume rules, every candidate's population fit (fitting/population.hpp), the
// diagnostics of the chosen one (fitting/population_diagnostics.hpp) and /population
// (results/population_io.hpp). The callers parse their options into PopulationSettings, choose
// where the work runs (threads, MPI ranks) and report; the same settings give the same file from
// either.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/cvodes.hpp"
#include "core/params.hpp"
#include "core/vocabulary.hpp"
#include "data/cohort.hpp"
#include "fitting/fit_job.hpp"  // SettingNames, content_hash, text_hash
#include "fitting/population.hpp"
#include "fitting/population_diagnostics.hpp"
#include "fitting/population_scm.hpp"
#include "results/output_file.hpp"
#include "studies/population_covariates.hpp"

namespace cvsid::fitting {

// Individual values are kept within [value/100, value*100] unless the bounds say otherwise: a
// log-normal population spreads wider than one patient's fit box, and beyond that the model
// leaves its physiological range.
inline constexpr double kPopBoundFactor = 100;

struct PopulationSettings {
  ModelKind model = ModelKind::ClosedLoop;  // closed-loop or controller
  std::string cohort;                       // the manifest (data/README.md)
  // The population model's grammar (`cvsid fit --help`, fitting/README.md): "K2,k_w" random
  // parameters, "k_v" shared ones, "K2: age, sex" covariate rules, "K2,k_v; K2 | k_w" candidates.
  std::string random, fixed, covariates, candidates;
  // Stepwise covariate modelling: candidate relations "K2: age, sex; k_w: age" tested on top of
  // `covariates` (empty: none; not with `candidates`).
  std::string scm;
  std::string omega = "diagonal";           // diagonal | full | block:K2,k_w[;T1,K1]
  bool laplace_check = false;               // Newton steps on the Laplace -2LL from the fixed point
  // An earlier fit's file whose population values this cohort is evaluated at, without refitting
  // them (fitting/population_predict.hpp); empty: fit.
  std::string predict_from;
  std::vector<std::string> sets;            // "NAME=VALUE": fixed values, and the start of estimated ones
  std::string parameter_set;                // the defaults sets start from (core/models/parameter_sets.hpp)
  std::vector<std::pair<std::string, std::pair<double, double>>> bounds;  // an individual value's (low, high)
  std::string site;                         // "ao" or "sa"; empty: each patient's manifest site
  double sigma = 0, until = INFINITY;       // mmHg (0: estimated); s
  std::optional<Integrator> integrator;     // lanes | cvodes; none: lanes for closed-loop, cvodes for controller
  double rtol = NAN, atol = NAN;            // NaN: the integrator's default (lanes 1e-5, cvodes 1e-6)
  // Diagnostics (fitting/population_diagnostics.hpp): VPC replicates, its strata (a manifest
  // column) and bins (reading | time:N), bootstrap replicates, and their seed.
  int vpc = 0, bootstrap = 0;
  std::string vpc_strata, vpc_bins = "reading";
  std::int64_t seed = 1;
};

// One candidate's population model.
struct PopulationCandidate {
  std::vector<int> random, shared;           // parameter table indices
  const studies::PopulationCovariates* cov;  // the covariate terms and values of its random set
  std::string name;                          // "K2,k_w,k_v" or "K2,k_w | k_v" (RANDOM | SHARED)
  std::vector<int> omega_block;              // per random parameter (PopulationOptions); empty: diagonal
};

// The stepwise covariate search's relations, resolved from `covariates` and `scm`.
struct ScmSettings {
  std::vector<studies::CovariateRelation> base;        // covariates: in every model
  std::vector<studies::CovariateRelation> candidates;  // scm: tested
  ScmOptions options;
  // The base and every candidate. Read once against the manifest before anything is fitted
  // (the column rules), and its exclusions (empty cells) apply to every model: the -2LLs the
  // search compares must be over the same patients.
  std::string full_text() const;
  // The covariates of the model with the candidates `included`; `with_base` false: those only.
  std::string model_text(const std::vector<std::size_t>& included, bool with_base = true) const;
};

// Progress lines (without a prefix or newline); empty: silent.
using PopulationLog = std::function<void(const std::string&)>;

// Where a population fit runs. Every rank runs it (each evaluating its share of the patients);
// the lead alone logs and writes.
struct PopulationRun {
  int threads = 1;
  int ranks = 1;                  // MPI ranks (named in the progress lines)
  PopulationComm* comm = nullptr;
  bool lead = true;
  PopulationLog log;
  const std::atomic<bool>* stop = nullptr;  // one process: set, the fit stops after its outer iteration (PopulationOptions)
};

class PopulationJob {
 public:
  // Resolves and checks the settings (InputError naming the setting as `names` says) and reads
  // the manifest.
  PopulationJob(const PopulationSettings& settings, SettingNames names);
  PopulationJob(const PopulationJob&) = delete;  // candidates point into covariates_
  PopulationJob& operator=(const PopulationJob&) = delete;

  const PopulationSettings& settings() const { return s_; }
  const data::Cohort& cohort() const { return cohort_; }
  std::size_t size() const { return cohort_.patients.size(); }
  const std::vector<PopulationCandidate>& candidates() const { return candidates_; }
  // The resolved configuration (fit.toml; cli/fit_config.hpp reads it back).
  const std::string& config() const { return config_; }
  // What a checkpoint belongs to: the configuration and every input file's bytes.
  const std::string& settings_hash() const { return settings_hash_; }

  // The output rules of OUT (lock, OUT.part kept for --resume, refusing an input or a foreign
  // file without force).
  results::OutputSpec output_spec(const std::string& out, bool force, const std::string& config_file = "") const;
  // The file the fit writes to: a fresh OUT.part, or with `resume` the one a stopped run left
  // (refused if its settings or the cohort's files changed; started anew if it holds no
  // checkpoint). std::nullopt: OUT (or a finished OUT.part, then committed) is complete.
  std::optional<results::File> open(results::Output& output, bool resume, const std::string& engine_version,
                                    const std::string& command_line, const PopulationLog& log) const;
  // Fits every candidate (with scm: the covariate models as the search asks for them), then the
  // diagnostics of the one with the lowest AIC (the search's final model), on every rank;
  // the lead writes /population to `file` (from open()) and commits `output`. InputError if no
  // patient could be evaluated (the lead then removes OUT.part). false: run.stop ended a fit
  // (OUT.part holds its checkpoints; --resume continues it).
  bool run(const PopulationRun& run, results::Output* output, results::File* file) const;

 private:
  void resolve(SettingNames names);
  void read_candidates(SettingNames names);
  void record_config();
  PopulationOptions options(const PopulationCandidate& c, const PopulationRun& run) const;
  std::vector<PopulationPatient> patients(const PopulationCandidate& c) const;
  void read_scm(SettingNames names, const std::vector<std::string>& random);
  // Fits candidate c (its checkpoints are candidate c's in OUT.part) and logs its result;
  // false: run.stop ended it.
  bool fit_candidate(const PopulationCandidate& s, std::size_t c, const PopulationRun& run, results::File* file,
                     std::vector<PopulationResult>& fits) const;

  PopulationSettings s_;
  SettingNames names_;  // how messages name a setting
  std::string model_;  // to_string(s_.model)
  std::span<const ParamInfo> table_;
  std::vector<double> p0_;
  std::vector<std::pair<double, double>> bounds_;  // per table parameter (natural units)
  CvodesOptions co_;
  Integrator integrator_ = Integrator::lanes;
  data::Cohort cohort_;
  std::deque<studies::PopulationCovariates> covariates_;  // stable addresses: candidates point here
  std::vector<PopulationCandidate> candidates_;
  ScmSettings scm_;                                      // candidates empty: no search
  const studies::PopulationCovariates* scm_all_ = nullptr;  // the base and every scm relation (in covariates_)
  std::string config_, settings_hash_;
};

// --vpc-bins: "reading" or "time:N" (N >= 1), as the diagnostics' binning; n is N.
VpcBinning parse_vpc_bins(const std::string& text, int& n, const std::string& setting = "--vpc-bins");
// One stratum label per patient from a manifest column: sex, site, age or any extra column, at
// most 20 distinct values (empty column: none).
std::vector<std::string> strata_of(const std::string& column, const data::Cohort& cohort,
                                   const std::string& setting = "--vpc-strata");

}  // namespace cvsid::fitting
