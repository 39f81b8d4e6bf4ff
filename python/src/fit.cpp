// cvsid.fit: per-patient fits of a cohort (fitting/fit.hpp) on worker threads
// (fitting/cohort_runner.hpp), from a manifest or from series in memory, the same problems and
// options `cvsid fit` builds (cli/cmd_fit.cpp). In-memory series pass the readers' rules
// (data/cohort.hpp, data/bp_csv.hpp) and the manifest loader's cross-check, so a patient given
// as arrays is fitted exactly as the same patient read from files.
#include <cmath>
#include <map>
#include <memory>
#include <optional>

#include "core/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "data/bp_csv.hpp"
#include "data/cohort.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit.hpp"
#include "python/src/bindings.hpp"
#include "cli/fit_row.hpp"  // the /fit row of a FitResult, as the executable commits it
#include "results/fit_io.hpp"
#include "results/output_file.hpp"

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

data::PatientData patient_data(const MemPatient& p) {
  const std::string who = "patient " + p.id + ": ";
  try {
    if (p.time_s.size() != p.hr_bpm.size() || p.time_s.size() != p.workload.size())
      throw InputError("inputs: time_s, hr_bpm and workload differ in length");
    if (p.m_time_s.size() != p.sbp.size() || p.m_time_s.size() != p.dbp.size())
      throw InputError("measurements: time_s, sbp_mmHg and dbp_mmHg differ in length");
    std::string in = "time_s,hr_bpm,workload\n", m = "time_s,sbp_mmHg,dbp_mmHg\n";
    for (size_t k = 0; k < p.time_s.size(); ++k)
      in += shortest(p.time_s[k]) + "," + shortest(p.hr_bpm[k]) + "," + shortest(p.workload[k]) + "\n";
    for (size_t k = 0; k < p.m_time_s.size(); ++k)
      m += shortest(p.m_time_s[k]) + "," + cell(p.sbp[k]) + "," + cell(p.dbp[k]) + "\n";
    data::PatientData d;
    d.inputs = data::parse_inputs(in, "inputs");
    data::BpReadOptions bo;
    bo.allow_missing = true;
    d.measurements = data::parse_bp_readings(m, "measurements", bo);
    data::check_patient_data(d);
    return d;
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
  std::string site, integrator, out, command;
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
  const bool controller = a.model == "controller";
  if (a.model != "closed-loop" && !controller) throw InputError("model " + a.model + ": must be closed-loop or controller");
  const std::span<const ParamInfo> table = controller ? models::Controller::params() : models::ClosedLoop::params();
  if (a.cohort.empty() == a.patients.empty()) throw InputError("fit: give exactly one of cohort (a manifest) or patients");
  if (controller && !a.patients.empty()) throw InputError("patients: model controller is fitted from a manifest (cohort=)");
  if (a.free.empty()) throw InputError("free: at least one parameter name");
  fitting::FitOptions fo;
  std::string unknown, free_text;
  for (const auto& n : a.free) {
    free_text += (free_text.empty() ? "" : ",") + n;
    const int i = find_param(table, n);
    if (i < 0) unknown += (unknown.empty() ? "" : ",") + n;
    else fo.free.push_back(i);
  }
  if (!unknown.empty())
    throw InputError("free " + free_text + ": unknown parameter(s) " + unknown + " for model " + a.model + " (known: " +
                     param_names(table) + ")");
  std::vector<double> p0 = default_params(table);
  apply_assignments(table, assignments(a.params), p0, a.model, "params");
  for (int i : fo.free)
    fo.lower.push_back(table[i].value / fitting::kDefaultBoundFactor), fo.upper.push_back(table[i].value * fitting::kDefaultBoundFactor);
  for (const auto& [n, lh] : a.bounds) {
    size_t k = 0;
    while (k < fo.free.size() && n != table[fo.free[k]].name) ++k;
    if (k == fo.free.size()) throw InputError("bounds " + n + ": not a free parameter (free " + free_text + ")");
    fo.lower[k] = lh.first, fo.upper[k] = lh.second;
  }
  fo.sigma = a.sigma, fo.multistart = a.multistart, fo.global = a.global, fo.profile = a.profile;
  fo.max_iterations = a.max_iterations, fo.function_tolerance = a.function_tolerance;
  fo.parameter_tolerance = a.parameter_tolerance;
  fo.validate(static_cast<int>(table.size()));
  for (size_t k = 0; k < fo.free.size(); ++k)
    if (!(p0[fo.free[k]] >= fo.lower[k] && p0[fo.free[k]] <= fo.upper[k]))
      throw InputError(std::string(table[fo.free[k]].name) + "=" + shortest(p0[fo.free[k]]) + ": start outside its bounds");
  if (!a.site.empty() && a.site != "ao" && a.site != "sa") throw InputError("site=" + a.site + ": must be ao or sa");
  if (!(a.until > 0)) throw InputError("until=" + shortest(a.until) + ": must be > 0 s");
  if (a.threads < 1) throw InputError("threads=" + std::to_string(a.threads) + ": must be >= 1");
  const std::string integ = !a.integrator.empty() ? a.integrator : (controller ? "cvodes" : "lanes");
  if (integ != "lanes" && integ != "cvodes") throw InputError("integrator=" + integ + ": must be lanes or cvodes");
  if (controller && integ == "lanes") throw InputError("integrator=lanes: applies to model closed-loop only");
  const auto integrator = integ == "lanes" ? fitting::FitIntegrator::lanes : fitting::FitIntegrator::cvodes;
  const double def_tol = integrator == fitting::FitIntegrator::lanes ? 1e-5 : 1e-6;  // as `cvsid fit`
  CvodesOptions co;
  co.rtol = a.rtol.value_or(def_tol);
  co.atol = a.atol.value_or(def_tol);
  co.validate();

  // The patients: a manifest's (files read per patient by the workers) or the given series.
  data::Cohort cohort;
  if (!a.cohort.empty()) {
    cohort = data::read_cohort(a.cohort);
  } else {
    cohort.source = "patients";
    for (size_t i = 0; i < a.patients.size(); ++i) {
      const MemPatient& m = a.patients[i];
      data::Patient p;
      p.id = m.id;
      p.age = m.age;
      if (m.sex != "M" && m.sex != "F") throw InputError("patient " + m.id + ": sex=" + m.sex + ": must be M or F");
      p.sex = m.sex[0];
      p.site = m.site;
      if (p.site != "ao" && p.site != "sa") throw InputError("patient " + m.id + ": site=" + m.site + ": must be ao or sa");
      p.sigma_mmHg = m.sigma;
      p.line = i;
      cohort.patients.push_back(p);
    }
  }
  const auto& pts = cohort.patients;
  const size_t N = pts.size();
  std::vector<std::optional<data::PatientData>> mem(N);  // checked before any fit: bad arrays are bad input
  for (size_t i = 0; i < a.patients.size(); ++i) mem[i] = patient_data(a.patients[i]);

  results::FitLayout layout;
  layout.model = a.model;
  layout.site = controller ? "sa" : (a.site.empty() ? "manifest" : a.site);
  for (int i : fo.free) layout.param_names.push_back(table[i].name);
  for (const auto& p : pts) {
    layout.patient_id.push_back(p.id);
    layout.age.push_back(p.age);
    layout.sex.push_back(std::string(1, p.sex));
    layout.data_hash.push_back(a.patients.empty() ? "" : "in memory");
  }
  layout.profile_points = a.profile ? static_cast<size_t>(2 * fo.profile_points + 1) : 0;
  layout.starts = static_cast<size_t>(a.multistart + (a.global ? 1 : 0));
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!a.out.empty()) {
    results::OutputSpec spec;
    spec.path = a.out;
    spec.group = "/fit";
    spec.force = a.force;
    spec.kind = results::OutputSpec::Kind::Incremental;
    if (!a.cohort.empty()) {
      spec.inputs = {a.cohort};
      for (const auto& p : pts) spec.inputs.push_back(p.inputs_path), spec.inputs.push_back(p.measurements_path);
    }
    output.emplace(spec);
    file.emplace(output->create({CVSID_VERSION, a.command, a.command, {}}));
    results::create_fit(*file, layout);
  }

  fitting::CohortJob job;
  job.n = N;
  job.p0 = [&](size_t) { return p0; };
  job.sigma = [&](size_t i) { return pts[i].sigma_mmHg; };
  job.make = [&](size_t i) -> std::unique_ptr<fitting::Problem> {
    if (controller) return fitting::make_controller_problem(pts[i], co, a.until);
    const data::PatientData d = mem[i] ? *mem[i] : data::load_patient(pts[i], cohort.source);
    return fitting::make_closed_loop_problem(d, a.site.empty() ? pts[i].site : a.site, co, a.until, integrator);
  };
  std::vector<std::optional<fitting::FitResult>> res(N);
  size_t done = 0;
  StoppableSource src(N, [&](size_t i, fitting::FitResult&& r) {
    if (file) results::commit_fit_patient(*file, layout, i, cli::fit_row(fitting::FitResult(r)));
    res[i] = std::move(r);
    ++done;
  });
  {
    Interrupt stop;
    {
      pb::gil_scoped_release nogil;
      fitting::run_cohort(src, a.threads, [&](size_t i) { return fitting::fit_one(job, fo, i); });
    }
    if (Interrupt::requested()) {
      std::string where = file ? " committed in " + output->temp() + " (cvsid fit --resume does not continue a file "
                                                                      "written from Python)"
                               : "";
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
  for (size_t i = 0; i < N; ++i) rows.append(result_dict(*res[i], fo.free.size()));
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
         std::optional<double> atol, int threads, const std::string& out, bool force, const std::string& command) {
        FitCall a;
        a.model = model, a.cohort = cohort, a.free = std::move(free), a.params = params, a.bounds = std::move(bounds);
        a.sigma = sigma, a.until = until, a.multistart = multistart, a.global = global, a.profile = profile;
        a.max_iterations = max_iterations, a.function_tolerance = function_tolerance;
        a.parameter_tolerance = parameter_tolerance, a.site = site, a.integrator = integrator, a.rtol = rtol, a.atol = atol;
        a.threads = threads, a.out = out, a.force = force, a.command = command;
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
      pb::arg("integrator"), pb::arg("rtol"), pb::arg("atol"), pb::arg("threads"), pb::arg("out"), pb::arg("force"),
      pb::arg("command"));
}

}  // namespace cvsid::py
