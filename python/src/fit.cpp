// cvsid.fit: the cohort fit of `cvsid fit` (fitting/fit_job.hpp: the same problems, options,
// configuration, layout and hashes, so `cvsid fit --resume` continues a file written here) on
// worker threads, from a manifest or from series in memory. In-memory series pass the readers'
// rules (data/cohort.hpp, data/bp_csv.hpp) and the manifest loader's cross-check, so a patient
// given as arrays is fitted exactly as the same patient read from files.
#include <cmath>
#include <map>
#include <memory>
#include <optional>

#include "base/error.hpp"
#include "data/bp_csv.hpp"
#include "data/cohort.hpp"
#include "fitting/fit_job.hpp"
#include "python/src/bindings.hpp"

namespace cvsid::py {

namespace {

// One patient given in memory (the manifest row and its two files).
struct MemPatient {
  std::string id, sex = "M", site = "ao";
  double age = 40, sigma = NAN;
  std::vector<double> time_s, hr_bpm, workload;  // inputs
  std::vector<double> m_time_s, sbp, dbp;        // measurements; NaN = not measured
};

std::string cell(double v) { return std::isnan(v) ? std::string() : shortest(v); }

// Patient `line` (0-based) of the list: its manifest row and its series, parsed from the CSV
// text of the equivalent files by the readers (so "inputs:<line>: ..." names the row as a file would).
fitting::MemoryPatient memory_patient(const MemPatient& p, size_t line) {
  const std::string who = "patient " + p.id + ": ";
  fitting::MemoryPatient mp;
  mp.row.id = p.id;
  mp.row.age = p.age;
  if (p.sex != "M" && p.sex != "F") throw InputError(who + "sex=" + p.sex + ": must be M or F");
  mp.row.sex = p.sex[0];
  if (!data::is_site(p.site)) throw InputError(who + "site=" + p.site + ": must be ao or sa");
  mp.row.site = p.site;
  mp.row.sigma_mmHg = p.sigma;
  mp.row.line = line;
  try {
    if (p.time_s.size() != p.hr_bpm.size() || p.time_s.size() != p.workload.size())
      throw InputError("inputs: time_s, hr_bpm and workload differ in length");
    if (p.m_time_s.size() != p.sbp.size() || p.m_time_s.size() != p.dbp.size())
      throw InputError("measurements: time_s, sbp_mmHg and dbp_mmHg differ in length");
    std::string& in = mp.inputs_csv;
    std::string& m = mp.measurements_csv;
    in = "time_s,hr_bpm,workload\n", m = "time_s,sbp_mmHg,dbp_mmHg\n";
    for (size_t k = 0; k < p.time_s.size(); ++k)
      in += shortest(p.time_s[k]) + "," + shortest(p.hr_bpm[k]) + "," + shortest(p.workload[k]) + "\n";
    for (size_t k = 0; k < p.m_time_s.size(); ++k)
      m += shortest(p.m_time_s[k]) + "," + cell(p.sbp[k]) + "," + cell(p.dbp[k]) + "\n";
    mp.data.inputs = data::parse_inputs(in, "inputs");
    data::BpReadOptions bo;
    bo.allow_missing = true;
    mp.data.measurements = data::parse_bp_readings(m, "measurements", bo);
    data::check_patient_data(mp.data);
    return mp;
  } catch (const InputError& e) {
    throw InputError(who + e.what());
  }
}

struct FitCall {
  std::string model = "closed-loop", cohort;
  std::vector<MemPatient> patients;
  std::vector<std::string> free;
  pb::dict params;
  std::map<std::string, std::pair<double, double>> bounds;
  double sigma = 0, until = INFINITY;
  int multistart = 1, max_iterations = 50, threads = 1;
  bool global = false, profile = false, force = false;
  double function_tolerance = 0, parameter_tolerance = 1e-4;
  std::string site, integrator, out, command, sens_errcon = "on", trial_runs = "plain";
  std::string parameter_set;  // core/models/parameter_sets.hpp; "": default
  std::optional<double> rtol, atol;
};

pb::dict result_dict(const fitting::FitResult& r, size_t P) {
  const auto p = static_cast<pb::ssize_t>(P);
  pb::dict d;
  const fitting::FitSummary& s = r.summary;
  d["status"] = static_cast<int>(s.status), d["termination"] = s.termination, d["message"] = s.message, d["usable"] = s.usable;
  d["iterations"] = s.iterations, d["n_simulations"] = s.simulations, d["wall_s"] = s.wall_s, d["cost"] = s.cost;
  d["rmse_mmHg"] = s.rmse_mmHg, d["noise_var"] = s.noise_var, d["n_residuals"] = s.n_residuals;
  d["estimate"] = array(r.estimate), d["std_error"] = array(r.std_error);
  d["ci95_low"] = array(r.ci95_low), d["ci95_high"] = array(r.ci95_high);
  d["covariance"] = array(r.covariance, {p, p}), d["correlation"] = array(r.correlation, {p, p});
  d["identifiable"] = r.identifiable;
  pb::list starts;
  for (const fitting::StartRecord& st : r.starts) {
    pb::dict sd;
    sd["start"] = array(st.start), sd["end"] = array(st.end), sd["cost"] = st.cost;
    sd["iterations"] = st.iterations, sd["status"] = static_cast<int>(st.status);
    starts.append(sd);
  }
  d["starts"] = starts;
  pb::list pv, pc;
  for (size_t k = 0; k < r.profile_value.size(); ++k) pv.append(array(r.profile_value[k])), pc.append(array(r.profile_chi2[k]));
  d["profile_value"] = pv, d["profile_chi2"] = pc;
  d["time_s"] = array(r.data.time_s), d["sbp_data"] = array(r.data.sbp), d["dbp_data"] = array(r.data.dbp);
  d["sbp_model"] = array(r.sbp_model), d["dbp_model"] = array(r.dbp_model);
  return d;
}

// Hands out patients until SIGINT (Interrupt): then none more; those in flight finish.
class StoppableSource final : public fitting::WorkSource {
 public:
  StoppableSource(size_t n, std::function<void(size_t, fitting::FitResult&&)> commit) : n_(n), commit_(std::move(commit)) {}
  std::optional<size_t> next() override {
    if (k_ >= n_ || Interrupt::requested()) return std::nullopt;
    return k_++;
  }
  void deliver(size_t i, fitting::FitResult&& r) override { commit_(i, std::move(r)); }

 private:
  size_t n_, k_ = 0;
  std::function<void(size_t, fitting::FitResult&&)> commit_;
};

pb::dict fit_py(const FitCall& a) {
  fitting::FitSettings s;
  s.model = parse_model_kind(a.model, "model", {ModelKind::ClosedLoop, ModelKind::Controller});
  s.cohort = a.cohort;
  s.free = a.free;
  s.sets = assignments(a.params);
  s.parameter_set = a.parameter_set;
  s.bounds.assign(a.bounds.begin(), a.bounds.end());
  s.site = a.site;
  s.multistart = a.multistart, s.max_iterations = a.max_iterations;
  s.global = a.global, s.profile = a.profile;
  s.sigma = a.sigma, s.until = a.until;
  if (!a.integrator.empty()) s.integrator = parse_integrator(a.integrator, "integrator", {Integrator::lanes, Integrator::envelope, Integrator::cvodes});
  s.rtol = a.rtol.value_or(NAN), s.atol = a.atol.value_or(NAN);
  s.sens_errcon = parse<fitting::SensErrcon>(a.sens_errcon, "sens_errcon");
  s.trial_runs = parse<fitting::TrialRuns>(a.trial_runs, "trial_runs");
  s.function_tolerance = a.function_tolerance, s.parameter_tolerance = a.parameter_tolerance;
  if (a.threads < 1) throw InputError("threads=" + std::to_string(a.threads) + ": must be >= 1");
  // Patients in memory: checked before any fit (bad arrays are bad input).
  std::vector<fitting::MemoryPatient> mem;
  for (size_t i = 0; i < a.patients.size(); ++i) mem.push_back(memory_patient(a.patients[i], i));
  const fitting::FitJob fit(s, std::move(mem), fitting::SettingNames::keywords);
  const results::FitLayout& layout = fit.layout();
  const size_t N = fit.size();
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!a.out.empty()) {
    output.emplace(fit.output_spec(a.out, a.force));
    file.emplace(fit.create_output(*output, CVSID_VERSION, a.command));
  }

  std::vector<std::optional<fitting::FitResult>> res(N);
  size_t done = 0;
  StoppableSource src(N, [&](size_t i, fitting::FitResult&& r) {
    if (file) fit.commit(*file, i, fitting::FitResult(r));
    res[i] = std::move(r);
    ++done;
  });
  {
    Interrupt stop;
    {
      pb::gil_scoped_release nogil;
      fit.run(src, a.threads);
    }
    if (Interrupt::requested()) {
      const std::string where = file ? " committed in " + output->temp() + " (cvsid fit --resume continues it)" : "";
      if (file) file->close();
      stop.raise_if_requested("cvsid.fit interrupted: " + std::to_string(done) + " of " + std::to_string(N) +
                              " patients fitted" + where);
    }
  }
  if (file) {
    results::finish_fit(*file, layout);
    output->commit(*file);
  }
  pb::dict out;
  out["model"] = a.model;
  out["param_names"] = layout.param_names;
  out["patient_id"] = layout.patient_id;
  out["age"] = layout.age;
  out["sex"] = layout.sex;
  pb::list rows;
  for (size_t i = 0; i < N; ++i) rows.append(result_dict(*res[i], layout.param_names.size()));
  out["results"] = rows;
  return out;
}

}  // namespace

void add_fit(pb::module_& m) {
  m.def(
      "fit",
      [](const std::string& model, const std::string& cohort, const pb::list& patients, std::vector<std::string> free,
         const pb::dict& params, std::map<std::string, std::pair<double, double>> bounds, double sigma, double until,
         int multistart, bool global, bool profile, int max_iterations, double function_tolerance,
         double parameter_tolerance, const std::string& site, const std::string& integrator, std::optional<double> rtol,
         std::optional<double> atol, const std::string& sens_errcon, const std::string& trial_runs, int threads,
         const std::string& out, bool force, const std::string& command, const std::string& parameter_set) {
        FitCall a;
        a.model = model, a.cohort = cohort, a.free = std::move(free), a.params = params, a.bounds = std::move(bounds);
        a.sigma = sigma, a.until = until, a.multistart = multistart, a.global = global, a.profile = profile;
        a.max_iterations = max_iterations, a.function_tolerance = function_tolerance;
        a.parameter_tolerance = parameter_tolerance, a.site = site, a.integrator = integrator, a.rtol = rtol, a.atol = atol;
        a.sens_errcon = sens_errcon, a.trial_runs = trial_runs;
        a.threads = threads, a.out = out, a.force = force, a.command = command, a.parameter_set = parameter_set;
        for (const pb::handle h : patients) {
          const pb::dict d = h.cast<pb::dict>();
          MemPatient p;
          p.id = d["patient_id"].cast<std::string>();
          p.age = d["age"].cast<double>(), p.sex = d["sex"].cast<std::string>(), p.site = d["site"].cast<std::string>();
          p.sigma = d["sigma_mmHg"].cast<double>();
          p.time_s = d["time_s"].cast<std::vector<double>>(), p.hr_bpm = d["hr_bpm"].cast<std::vector<double>>();
          p.workload = d["workload"].cast<std::vector<double>>();
          p.m_time_s = d["m_time_s"].cast<std::vector<double>>(), p.sbp = d["sbp_mmHg"].cast<std::vector<double>>();
          p.dbp = d["dbp_mmHg"].cast<std::vector<double>>();
          a.patients.push_back(std::move(p));
        }
        return fit_py(a);
      },
      pb::arg("model"), pb::arg("cohort"), pb::arg("patients"), pb::arg("free"), pb::arg("params"), pb::arg("bounds"),
      pb::arg("sigma"), pb::arg("until"), pb::arg("multistart"), pb::arg("global_search"), pb::arg("profile"),
      pb::arg("max_iterations"), pb::arg("function_tolerance"), pb::arg("parameter_tolerance"), pb::arg("site"),
      pb::arg("integrator"), pb::arg("rtol"), pb::arg("atol"), pb::arg("sens_errcon"), pb::arg("trial_runs"),
      pb::arg("threads"), pb::arg("out"), pb::arg("force"),
      pb::arg("command"), pb::arg("parameter_set"));
}

}  // namespace cvsid::py
