#include "fitting/fit_job.hpp"

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <string_view>
#include <utility>

#include "core/batch/envelope_options.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/simulation_config.hpp"
#include "data/cohort.hpp"
#include "fitting/warm_start.hpp"
#include "base/toml_reader.hpp"

namespace cvsid::fitting {

namespace {

// fit.toml / Python keywords that are not the flag's spelling with '_'.
constexpr std::pair<std::string_view, std::string_view> kKeywordOfFlag[] = {{"set", "params"}, {"global", "global_search"}};

std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ",") + x;
  return s;
}

std::string hex(std::uint64_t h) {
  char s[17];
  std::snprintf(s, sizeof s, "%016llx", static_cast<unsigned long long>(h));
  return s;
}
constexpr std::uint64_t kFnvOffset = 1469598103934665603ull, kFnvPrime = 1099511628211ull;

}  // namespace

std::string setting(SettingNames names, std::string key) {
  if (names == SettingNames::keywords) {
    for (const auto& [flag, keyword] : kKeywordOfFlag)
      if (key == flag) return std::string(keyword);
    return key;
  }
  for (char& c : key)
    if (c == '_') c = '-';
  return "--" + key;
}

std::string content_hash(const std::filesystem::path& p) {
  // Checked before opening: a FIFO would block and a device such as /dev/zero never ends. The
  // patient's load then fails with the reader's message (data/csv.hpp read_file_bytes).
  std::error_code ec;
  const auto st = std::filesystem::status(p, ec);
  if (ec || !std::filesystem::exists(st)) return "missing";
  if (!std::filesystem::is_regular_file(st)) return "not a regular file";
  std::ifstream in(p, std::ios::binary);
  if (!in) return "missing";
  std::uint64_t h = kFnvOffset;
  char buf[1 << 16];
  while (in) {
    in.read(buf, sizeof buf);
    for (std::streamsize k = 0; k < in.gcount(); ++k) h = (h ^ static_cast<unsigned char>(buf[k])) * kFnvPrime;
  }
  return hex(h);
}

std::string text_hash(const std::string& text) {
  std::uint64_t h = kFnvOffset;
  for (char c : text) h = (h ^ static_cast<unsigned char>(c)) * kFnvPrime;
  return hex(h);
}

FitJob::FitJob(const FitSettings& settings, std::vector<MemoryPatient> patients, SettingNames names) : s_(settings) {
  auto opt = [names](const char* key) { return setting(names, key); };
  const bool controller = s_.model == ModelKind::Controller;
  if (!controller && s_.model != ModelKind::ClosedLoop)
    throw InputError(opt("model") + " " + std::string(to_string(s_.model)) + ": must be closed-loop or controller");
  const std::string model = std::string(to_string(s_.model));
  table_ = controller ? models::Controller::params() : models::ClosedLoop::params();
  if (s_.cohort.empty() == patients.empty())
    throw InputError("fit: give exactly one of " + opt("cohort") + " (a manifest) or patients in memory");
  if (controller && !patients.empty())
    throw InputError("patients: model controller is fitted from a manifest (" + opt("cohort") + ")");

  // Free parameters: every unknown name is reported at once, with the model's names.
  const std::string free = joined(s_.free);
  if (s_.free.empty()) throw InputError(opt("free") + ": at least one parameter name");
  std::vector<std::string> unknown;
  for (const auto& n : s_.free) {
    const int i = find_param(table_, n);
    if (i < 0) unknown.push_back(n);
    else fo_.free.push_back(i);
  }
  if (!unknown.empty())
    throw InputError(opt("free") + " " + free + ": unknown parameter(s) " + joined(unknown) + " for model " + model +
                     " (known: " + param_names(table_) + ")");
  // Bounds: [default/10, default*10] of the parameter set's defaults unless given.
  const std::vector<double> base = models::set_defaults(table_, model, s_.parameter_set, opt("parameter_set"));
  p0_ = base;
  apply_assignments(table_, s_.sets, p0_, model, opt("set"));
  for (int i : fo_.free)
    fo_.lower.push_back(base[i] / kDefaultBoundFactor), fo_.upper.push_back(base[i] * kDefaultBoundFactor);
  for (const auto& [n, lh] : s_.bounds) {
    size_t k = 0;
    while (k < fo_.free.size() && n != table_[fo_.free[k]].name) ++k;
    if (k == fo_.free.size())
      throw InputError(opt("bounds") + " " + n + ": not a free parameter (" + opt("free") + " " + free + ")");
    fo_.lower[k] = lh.first, fo_.upper[k] = lh.second;
  }
  fo_.sigma = s_.sigma;
  fo_.multistart = s_.multistart;
  fo_.global = s_.global;
  fo_.profile = s_.profile;
  fo_.max_iterations = s_.max_iterations;
  fo_.function_tolerance = s_.function_tolerance;
  fo_.parameter_tolerance = s_.parameter_tolerance;
  fo_.sens_errcon = s_.sens_errcon;
  fo_.trial_runs = s_.trial_runs;
  fo_.validate(static_cast<int>(table_.size()));
  for (size_t k = 0; k < fo_.free.size(); ++k)
    if (!(p0_[fo_.free[k]] >= fo_.lower[k] && p0_[fo_.free[k]] <= fo_.upper[k]))
      throw InputError(std::string(table_[fo_.free[k]].name) + "=" + shortest(p0_[fo_.free[k]]) +
                       ": start outside its bounds");
  if (!s_.site.empty() && !data::is_site(s_.site))
    throw InputError(opt("site") + " " + s_.site + ": must be ao or sa");
  if (!(s_.until > 0)) throw InputError(opt("until") + " " + shortest(s_.until) + ": must be > 0 s");
  // The fit kernel (lanes) is model D's default; model C always runs on CVODES.
  integrator_ = s_.integrator.value_or(controller ? Integrator::cvodes : Integrator::lanes);
  const bool kernel = integrator_ == Integrator::lanes || integrator_ == Integrator::envelope;
  if (!kernel && integrator_ != Integrator::cvodes)
    throw InputError(opt("integrator") + " " + std::string(to_string(integrator_)) + ": must be lanes, envelope or cvodes");
  check_lanes_applies(integrator_, s_.model, opt("integrator"));
  if (!std::isnan(s_.envelope_tol) && integrator_ != Integrator::envelope)
    throw InputError(opt("envelope_tol") + " " + shortest(s_.envelope_tol) + ": applies to " + opt("integrator") +
                     " envelope only");
  if (!std::isnan(s_.envelope_tol) && !(s_.envelope_tol > 0 && std::isfinite(s_.envelope_tol)))
    throw InputError(opt("envelope_tol") + " " + shortest(s_.envelope_tol) + ": must be finite and > 0");
  if (kernel && (s_.sens_errcon != SensErrcon::on || s_.trial_runs != TrialRuns::plain))
    throw InputError(opt("sens_errcon") + "/" + opt("trial_runs") + ": apply to " + opt("integrator") +
                     " cvodes only (the lanes kernel's derivatives come with every run)");
  // Default tolerances per integrator: the lanes kernel meets the accuracy CVODES needs 1e-6 for
  // at 1e-5 (readings within 2e-3 mmHg of rtol 1e-10, Jacobian within 4e-4: docs/benchmarks.md).
  const double def_tol = kernel ? 1e-5 : 1e-6;
  co_.rtol = std::isnan(s_.rtol) ? def_tol : s_.rtol;
  co_.atol = std::isnan(s_.atol) ? def_tol : s_.atol;
  co_.validate();

  // The patients: a manifest's (files read per patient by the workers) or the given series.
  std::vector<std::string> data_hash;
  std::string manifest_hash;
  if (!s_.cohort.empty()) {
    cohort_ = data::read_cohort(s_.cohort);
    memory_.resize(cohort_.patients.size());
    manifest_hash = content_hash(s_.cohort);
    for (const auto& p : cohort_.patients)
      data_hash.push_back("inputs " + content_hash(p.inputs_path) + ", measurements " + content_hash(p.measurements_path));
  } else {
    cohort_.source = "patients";
    manifest_hash = "(in memory)";
    for (MemoryPatient& m : patients) {
      data_hash.push_back("inputs " + text_hash(m.inputs_csv) + ", measurements " + text_hash(m.measurements_csv));
      cohort_.patients.push_back(std::move(m.row));
      memory_.emplace_back(std::move(m.data));
    }
  }
  const auto& pts = cohort_.patients;

  // The resolved configuration: a fit.toml that reruns this fit (cli/fit_config.hpp).
  std::ostringstream cfg;
  cfg << "model = " << studies::toml_quoted(model)
      << "\ncohort = " << studies::toml_quoted(s_.cohort.empty() ? "(in memory)" : s_.cohort)
      << "\nfree = " << studies::toml_quoted(free) << "\nsite = \"" << (s_.site.empty() ? "manifest" : s_.site)
      << "\"\nmultistart = " << s_.multistart << "\nglobal = " << (s_.global ? "true" : "false")
      << "\nprofile = " << (s_.profile ? "true" : "false") << "\nsigma = " << shortest(s_.sigma)
      << "\nintegrator = \"" << to_string(integrator_) << "\"\nrtol = " << shortest(co_.rtol)
      << "\natol = " << shortest(co_.atol);
  if (integrator_ == Integrator::envelope) cfg << "\nenvelope_tol = " << shortest(envelope_tol());
  cfg << "\nsens_errcon = \"" << to_string(s_.sens_errcon)
      << "\"\ntrial_runs = \"" << to_string(s_.trial_runs) << "\"\nmax_iterations = " << s_.max_iterations
      << "\nfunction_tolerance = " << shortest(fo_.function_tolerance)
      << "\nparameter_tolerance = " << shortest(fo_.parameter_tolerance)
      << "\nuntil = " << (std::isfinite(s_.until) ? shortest(s_.until) : "inf")
      << "\nwarm_start = \"" << warm_start_text(s_.warm_pilots) << "\"\n[bounds]\n";
  for (size_t k = 0; k < fo_.free.size(); ++k)
    cfg << table_[fo_.free[k]].name << " = [" << shortest(fo_.lower[k]) << ", " << shortest(fo_.upper[k]) << "]\n";
  cfg << "[params]\n";
  for (size_t i = 0; i < table_.size(); ++i) cfg << table_[i].name << " = " << shortest(p0_[i]) << "  # " << table_[i].unit << "\n";
  config_ = cfg.str();

  layout_.model = model;
  layout_.integrator = std::string(to_string(integrator_));
  if (integrator_ == Integrator::envelope) layout_.envelope_tol = envelope_tol();
  layout_.site = controller ? "sa" : (s_.site.empty() ? "manifest" : s_.site);
  for (int i : fo_.free) layout_.param_names.push_back(table_[i].name);
  std::string all_hashes = config_ + "manifest " + manifest_hash + "\n";
  for (size_t i = 0; i < pts.size(); ++i) {
    layout_.patient_id.push_back(pts[i].id);
    layout_.age.push_back(pts[i].age);
    layout_.sex.push_back(std::string(1, pts[i].sex));
    layout_.data_hash.push_back(data_hash[i]);
    all_hashes += data_hash[i] + "\n";
  }
  layout_.settings_hash = text_hash(all_hashes);
  layout_.profile_points = s_.profile ? static_cast<size_t>(2 * fo_.profile_points + 1) : 0;
  layout_.starts = static_cast<size_t>(s_.multistart + (s_.global ? 1 : 0));

  job_.n = pts.size();
  p_rest_ = p0_;
  job_.p0 = [this](size_t i) { return i < s_.warm_pilots ? p0_ : p_rest_; };
  job_.sigma = [this](size_t i) { return cohort_.patients[i].sigma_mmHg; };
  job_.make = [this, controller](size_t i) -> std::unique_ptr<Problem> {
    const data::Patient& p = cohort_.patients[i];
    if (controller) return make_controller_problem(p, co_, s_.until);
    const std::string& site = s_.site.empty() ? p.site : s_.site;
    if (memory_[i]) return make_closed_loop_problem(*memory_[i], site, co_, s_.until, integrator_, envelope_tol());
    return make_closed_loop_problem(data::load_patient(p, cohort_.source), site, co_, s_.until, integrator_, envelope_tol());
  };
}

double FitJob::envelope_tol() const {
  return std::isnan(s_.envelope_tol) ? batch::EnvelopeOptions{}.tol : s_.envelope_tol;
}

results::OutputSpec FitJob::output_spec(const std::string& out, bool force, const std::string& config_file) const {
  results::OutputSpec spec;
  spec.path = out;
  spec.group = "/fit";
  spec.force = force;
  spec.kind = results::OutputSpec::Kind::Incremental;
  if (!s_.cohort.empty()) spec.inputs.push_back(s_.cohort);
  if (!config_file.empty()) spec.inputs.push_back(config_file);
  for (size_t i = 0; i < size(); ++i)
    if (!memory_[i]) {
      spec.inputs.push_back(cohort_.patients[i].inputs_path);
      spec.inputs.push_back(cohort_.patients[i].measurements_path);
    }
  return spec;
}

results::File FitJob::create_output(results::Output& output, const std::string& engine_version,
                                    const std::string& command_line) const {
  results::File f = output.create({engine_version, command_line, config_, {}});
  results::create_fit(f, layout_);
  return f;
}

void FitJob::commit(results::File& f, std::size_t i, FitResult&& r) const {
  results::commit_fit_patient(f, layout_, i, fit_row(std::move(r)));
}

CohortOutcome FitJob::run(WorkSource& src, int threads, const std::atomic<bool>* stop) const {
  return run_cohort(src, threads, [this](size_t i, SpareThreads& spare) { return fit(i, &spare); }, stop);
}

results::FitRow fit_row(FitResult&& r) {
  results::FitRow w;
  const FitSummary& s = r.summary;
  w.status = s.status;
  w.estimate = std::move(r.estimate), w.std_error = std::move(r.std_error);
  w.ci95_low = std::move(r.ci95_low), w.ci95_high = std::move(r.ci95_high);
  w.covariance = std::move(r.covariance), w.correlation = std::move(r.correlation);
  w.identifiable = std::move(r.identifiable);
  // A patient without a usable solution has no cost: NaN rather than a meaningless number.
  const bool failed = s.status == FitStatus::Failed && !s.usable;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  w.cost = failed ? kNaN : s.cost, w.rmse_mmHg = failed ? kNaN : s.rmse_mmHg, w.wall_s = s.wall_s;
  w.iterations = s.iterations, w.simulations = s.simulations;
  w.profile_value = std::move(r.profile_value), w.profile_chi2 = std::move(r.profile_chi2);
  for (StartRecord& st : r.starts)
    w.starts.push_back({std::move(st.start), std::move(st.end), st.cost, st.iterations, st.status});
  w.time_s = std::move(r.data.time_s), w.sbp_data = std::move(r.data.sbp), w.dbp_data = std::move(r.data.dbp);
  w.sbp_model = std::move(r.sbp_model), w.dbp_model = std::move(r.dbp_model);
  w.message = s.message;
  return w;
}

std::string config_differences(const std::string& file, const std::string& now) {
  // "section.key" -> value of every "key = value" line (comments after '#' outside strings are
  // part of the value text, which is fine: both sides are written by the same code).
  auto entries = [](const std::string& text) {
    std::map<std::string, std::string> m;
    std::istringstream in(text);
    std::string section;
    for (std::string line; std::getline(in, line);) {
      if (line.size() > 1 && line.front() == '[') {
        section = line.substr(1, line.find(']') - 1) + ".";
        continue;
      }
      const auto eq = line.find(" = ");
      if (eq != std::string::npos) m[section + line.substr(0, eq)] = line.substr(eq + 3);
    }
    return m;
  };
  const auto a = entries(file), b = entries(now);
  std::string out;
  auto add = [&](const std::string& k, const std::string& x, const std::string& y) {
    out += (out.empty() ? "" : "; ") + k + " (file: " + x + ", now: " + y + ")";
  };
  for (const auto& [k, v] : a) {
    const auto it = b.find(k);
    if (it == b.end()) add(k, v, "not set");
    else if (it->second != v) add(k, v, it->second);
  }
  for (const auto& [k, v] : b)
    if (!a.count(k)) add(k, "not set", v);
  return out;
}

}  // namespace cvsid::fitting
