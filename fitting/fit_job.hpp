// A cohort fit as `cvsid fit` (cli/cmd_fit.cpp) and `cvsid.fit` (python/src/fit.cpp) run it,
// from typed settings: the free parameters, bounds, start and options, each patient's problem
// (from a manifest, or from series given in memory), the resolved configuration (a fit.toml
// that reruns the fit; the results' root attribute `config`), the /fit layout with the data and
// settings hashes `cvsid fit --resume` checks, the output's rules, and each result as its /fit
// row. The callers parse their options into FitSettings, choose where the work runs (threads,
// MPI ranks, interruption) and report; the same settings give the same file from either.
//
// Hashes (FNV-1a 64, 16 hex digits; they detect a changed file between a run and its --resume,
// not deliberate collisions): a patient's data_hash is "inputs <hash>, measurements <hash>" of
// its two files' bytes (patients in memory: of the CSV texts their series were parsed from);
// settings_hash hashes the configuration, the manifest's bytes and
// every data_hash.
#pragma once
#include <cmath>
#include <cstddef>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/cvodes.hpp"
#include "core/params.hpp"
#include "core/vocabulary.hpp"
#include "data/cohort.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit.hpp"
#include "results/fit_io.hpp"
#include "results/output_file.hpp"

namespace cvsid {
template <>
struct Names<fitting::SensErrcon> {
  static constexpr std::array<std::pair<fitting::SensErrcon, std::string_view>, 3> all{
      {{fitting::SensErrcon::on, "on"}, {fitting::SensErrcon::off, "off"}, {fitting::SensErrcon::at_optimum, "optimum"}}};
};
template <>
struct Names<fitting::TrialRuns> {
  static constexpr std::array<std::pair<fitting::TrialRuns, std::string_view>, 2> all{
      {{fitting::TrialRuns::plain, "plain"}, {fitting::TrialRuns::with_sensitivities, "sens"}}};
};
}  // namespace cvsid

namespace cvsid::fitting {

// How messages name a setting: the executable's flag ("--free", "--set") or the Python
// keyword ("free", "params").
enum class SettingNames { flags, keywords };
// The name of setting `key` (the flag spelling with '_', e.g. "vpc_bins") in messages:
// "--vpc-bins" or "vpc_bins" ("set" is the keyword "params", "global" is "global_search").
std::string setting(SettingNames names, std::string key);

struct FitSettings {
  ModelKind model = ModelKind::ClosedLoop;  // closed-loop or controller
  std::string cohort;                       // the manifest (data/README.md); empty: patients in memory
  std::vector<std::string> free;            // docs/model.md names of the fitted parameters
  std::vector<std::string> sets;            // "NAME=VALUE": fixed values, and the start of free ones
  std::string parameter_set;                // the defaults sets start from (core/models/parameter_sets.hpp); "": default
  std::vector<std::pair<std::string, std::pair<double, double>>> bounds;  // a free parameter's (low, high)
  std::string site;                         // "ao" or "sa"; empty: each patient's manifest site
  int multistart = 1, max_iterations = 50;
  bool global = false, profile = false;
  double sigma = 0, until = INFINITY;       // mmHg (0: from the residuals); s
  std::optional<Integrator> integrator;     // lanes | envelope | cvodes; none: lanes for closed-loop, cvodes for controller
  double rtol = NAN, atol = NAN;            // NaN: the integrator's default (lanes 1e-5, cvodes 1e-6)
  double envelope_tol = NAN;                // --integrator envelope: its tolerance (NaN: EnvelopeOptions' default)
  SensErrcon sens_errcon = SensErrcon::on;  // --integrator cvodes only
  TrialRuns trial_runs = TrialRuns::plain;  // --integrator cvodes only
  double function_tolerance = 0, parameter_tolerance = 1e-4;  // 0: the statistical rule (FitOptions)
  std::size_t warm_pilots = 0;              // --warm-start pilot:N (fitting/warm_start.hpp); 0: none
};

// A patient given in memory: its manifest row (id, age, sex, site, sigma_mmHg) and its series,
// parsed by the readers' rules (data::parse_inputs, data::parse_bp_readings, check_patient_data)
// from the two CSV texts kept here (its data_hash hashes them as the files' bytes).
struct MemoryPatient {
  data::Patient row;
  data::PatientData data;
  std::string inputs_csv, measurements_csv;
};

class FitJob {
 public:
  // Resolves and checks the settings (InputError naming the setting as `names` says) and reads
  // the manifest (settings.cohort set, `patients` empty) or takes `patients` (cohort empty).
  FitJob(const FitSettings& settings, std::vector<MemoryPatient> patients, SettingNames names);
  FitJob(const FitJob&) = delete;  // the problems' factory refers to this object
  FitJob& operator=(const FitJob&) = delete;

  const FitSettings& settings() const { return s_; }
  std::span<const ParamInfo> table() const { return table_; }
  const FitOptions& options() const { return fo_; }
  const data::Cohort& cohort() const { return cohort_; }
  std::size_t size() const { return cohort_.patients.size(); }
  Integrator integrator() const { return integrator_; }
  // --integrator envelope's tolerance: the given one or the default (core/batch/envelope_options.hpp).
  double envelope_tol() const;
  // The resolved configuration (fit.toml; cli/fit_config.hpp reads it back).
  const std::string& config() const { return config_; }
  // /fit's layout: names, patients, data hashes, settings hash, profile and start shapes.
  const results::FitLayout& layout() const { return layout_; }

  // The output rules of OUT (lock, OUT.part, refusing an input or a foreign file without force).
  results::OutputSpec output_spec(const std::string& out, bool force, const std::string& config_file = "") const;
  // A fresh OUT.part with the root attributes (config: config()) and an empty /fit.
  results::File create_output(results::Output& output, const std::string& engine_version,
                              const std::string& command_line) const;

  // Fits patient i (never throws: fitting/cohort_runner.hpp fit_one), its starts on `spare`
  // threads when some are lent.
  FitResult fit(std::size_t i, SpareThreads* spare = nullptr) const { return fit_one(job_, fo_, i, spare); }
  // The start of the patients after the pilots (settings().warm_pilots; fitting/warm_start.hpp).
  const std::vector<double>& start() const { return p0_; }
  void set_start_after_pilots(std::vector<double> p) { p_rest_ = std::move(p); }
  // Writes patient i's row to f (results/fit_io.hpp commit_fit_patient).
  void commit(results::File& f, std::size_t i, FitResult&& r) const;
  // Runs the patients src hands out on `threads` worker threads (fitting/cohort_runner.hpp).
  CohortOutcome run(WorkSource& src, int threads, const std::atomic<bool>* stop = nullptr) const;

 private:
  FitSettings s_;
  std::span<const ParamInfo> table_;
  FitOptions fo_;
  CvodesOptions co_;
  Integrator integrator_ = Integrator::lanes;
  std::vector<double> p0_, p_rest_;
  data::Cohort cohort_;
  std::vector<std::optional<data::PatientData>> memory_;  // per patient: the series given in memory
  std::string config_;
  results::FitLayout layout_;
  CohortJob job_;
};

// A patient's result as the plain /fit row results/fit_io.hpp writes (results/ takes plain types).
results::FitRow fit_row(FitResult&& r);

// FNV-1a 64 of a file's bytes ("missing" if it cannot be read, "not a regular file" without
// reading a FIFO or device) and of a text, as 16 hex digits.
std::string content_hash(const std::filesystem::path& p);
std::string text_hash(const std::string& text);

// The keys whose values differ between two resolved configurations, e.g.
// "free (file: \"K2\", now: \"K2,T1\")"; empty if they are the same (the --resume check).
std::string config_differences(const std::string& file, const std::string& now);

}  // namespace cvsid::fitting
