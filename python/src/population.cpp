// cvsid.fit_population: the population fit of `cvsid fit --population` through the same job
// (fitting/population_job.hpp: grammar, configuration, hashes, --resume rules, fits, diagnostics
// and /population), so the same settings give the same file from either front end and
// `cvsid fit --population --resume` continues a file written here. One process, `threads`
// worker threads; SIGINT stops the fit after its current outer iteration, whose checkpoint
// OUT.part keeps (KeyboardInterrupt; the diagnostics are not interrupted).
#include <cmath>
#include <cstdio>
#include <map>
#include <optional>

#include "base/error.hpp"
#include "fitting/population_job.hpp"
#include "python/src/bindings.hpp"

namespace cvsid::py {

namespace {

struct PopulationCall {
  std::string model = "closed-loop", cohort, random, fixed, covariates, candidates, scm, omega = "diagonal";
  bool laplace_check = false;
  std::string predict_from;
  pb::dict params;
  std::string parameter_set;
  std::map<std::string, std::pair<double, double>> bounds;
  std::string site, integrator;
  double sigma = 0, until = INFINITY;
  std::optional<double> rtol, atol;
  int vpc = 0, bootstrap = 0;
  std::string vpc_strata, vpc_bins = "reading";
  std::int64_t seed = 1;
  int threads = 1;
  std::string out, command;
  bool force = false, resume = false, progress = false;
};

pb::dict fit_population_py(const PopulationCall& a) {
  fitting::PopulationSettings s;
  s.model = parse_model_kind(a.model, "model", {ModelKind::ClosedLoop, ModelKind::Controller});
  s.cohort = a.cohort;
  s.random = a.random, s.fixed = a.fixed, s.covariates = a.covariates, s.candidates = a.candidates, s.scm = a.scm;
  s.omega = a.omega, s.laplace_check = a.laplace_check, s.predict_from = a.predict_from;
  s.sets = assignments(a.params);
  s.parameter_set = a.parameter_set;
  s.bounds.assign(a.bounds.begin(), a.bounds.end());
  s.site = a.site, s.sigma = a.sigma, s.until = a.until;
  if (!a.integrator.empty()) s.integrator = parse_integrator(a.integrator, "integrator", {Integrator::lanes, Integrator::cvodes});
  s.rtol = a.rtol.value_or(NAN), s.atol = a.atol.value_or(NAN);
  s.vpc = a.vpc, s.bootstrap = a.bootstrap, s.vpc_strata = a.vpc_strata, s.vpc_bins = a.vpc_bins, s.seed = a.seed;
  if (a.threads < 1) throw InputError("threads=" + std::to_string(a.threads) + ": must be >= 1");
  if (a.out.empty()) throw InputError("out: required (the file /population is written to)");
  const fitting::PopulationJob job(s, fitting::SettingNames::keywords);
  fitting::PopulationLog log;
  if (a.progress) log = [](const std::string& line) { std::fprintf(stderr, "cvsid.fit_population: %s\n", line.c_str()); };
  results::Output output(job.output_spec(a.out, a.force));
  bool done = true;
  {
    Interrupt stop;
    {
      pb::gil_scoped_release nogil;
      std::optional<results::File> file = job.open(output, a.resume, CVSID_VERSION, a.command, log);
      if (file) {
        fitting::PopulationRun run;
        run.threads = a.threads;
        run.log = log;
        run.stop = &Interrupt::flag();
        done = job.run(run, &output, &*file);
      }
    }
    stop.raise_if_requested(done ? "cvsid.fit_population interrupted after " + output.target() + " was written"
                                 : "cvsid.fit_population interrupted: the fit's checkpoints are in " + output.temp() +
                                       " (resume=True or cvsid fit --population --resume continues it)");
  }
  pb::dict d;
  d["path"] = output.target();
  d["config"] = job.config();
  return d;
}

}  // namespace

void add_population(pb::module_& m) {
  m.def(
      "fit_population",
      [](const pb::dict& kw) {
        PopulationCall a;
        auto str = [&kw](const char* k, std::string& v) {
          if (kw.contains(k)) v = kw[k].cast<std::string>();
        };
        for (auto [k, v] : std::initializer_list<std::pair<const char*, std::string*>>{
                 {"model", &a.model}, {"cohort", &a.cohort}, {"random", &a.random}, {"fixed", &a.fixed},
                 {"covariates", &a.covariates}, {"candidates", &a.candidates}, {"scm", &a.scm}, {"omega", &a.omega},
                 {"predict_from", &a.predict_from},
                 {"parameter_set", &a.parameter_set}, {"site", &a.site}, {"integrator", &a.integrator},
                 {"vpc_strata", &a.vpc_strata}, {"vpc_bins", &a.vpc_bins}, {"out", &a.out}, {"command", &a.command}})
          str(k, *v);
        if (kw.contains("params")) a.params = kw["params"].cast<pb::dict>();
        if (kw.contains("bounds")) a.bounds = kw["bounds"].cast<std::map<std::string, std::pair<double, double>>>();
        if (kw.contains("sigma")) a.sigma = kw["sigma"].cast<double>();
        if (kw.contains("until")) a.until = kw["until"].cast<double>();
        if (kw.contains("rtol")) a.rtol = kw["rtol"].cast<std::optional<double>>();
        if (kw.contains("atol")) a.atol = kw["atol"].cast<std::optional<double>>();
        for (auto [k, v] : std::initializer_list<std::pair<const char*, int*>>{
                 {"vpc", &a.vpc}, {"bootstrap", &a.bootstrap}, {"threads", &a.threads}})
          if (kw.contains(k)) *v = kw[k].cast<int>();
        if (kw.contains("seed")) a.seed = kw["seed"].cast<std::int64_t>();
        for (auto [k, v] : std::initializer_list<std::pair<const char*, bool*>>{
                 {"laplace_check", &a.laplace_check}, {"force", &a.force}, {"resume", &a.resume}, {"progress", &a.progress}})
          if (kw.contains(k)) *v = kw[k].cast<bool>();
        return fit_population_py(a);
      },
      pb::arg("settings"));
}

}  // namespace cvsid::py
