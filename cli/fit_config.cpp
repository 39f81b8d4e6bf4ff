#include "cli/fit_config.hpp"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <map>
#include <sstream>

#include "base/format.hpp"
#include "base/error.hpp"
#include "base/limits.hpp"
#include "data/csv.hpp"
#include "base/toml_reader.hpp"

namespace cvsid::cli {

namespace {
// "NAME" of "NAME=..." (the whole text if it has no '=').
std::string name_of(const std::string& assignment) { return assignment.substr(0, assignment.find('=')); }

// a's assignments, replaced by b's for the names b assigns.
std::vector<std::string> override_by_name(const std::vector<std::string>& a, const std::vector<std::string>& b) {
  std::vector<std::string> out;
  for (const auto& x : a)
    if (std::none_of(b.begin(), b.end(), [&](const std::string& y) { return name_of(y) == name_of(x); })) out.push_back(x);
  out.insert(out.end(), b.begin(), b.end());
  return out;
}
}  // namespace

std::size_t parse_warm_start(const std::string& text, const std::string& where) {
  if (text == "none") return 0;
  if (text == "pilot") return kDefaultPilots;
  std::size_t n = 0;
  const char* b = text.data() + 6;
  const char* e = text.data() + text.size();
  if (text.size() > 6 && text.compare(0, 6, "pilot:") == 0) {
    const auto [p, ec] = std::from_chars(b, e, n);
    if (ec == std::errc() && p == e && n >= 1) return n;
  }
  throw InputError(where + ": " + text + ": must be none, pilot or pilot:N with N >= 1 pilot patients");
}


FitArgs read_fit_config(const std::string& path) {
  const studies::TomlReader rd{path};
  toml::table t;
  try {
    t = toml::parse(data::read_file_bytes(path), path);  // checked a regular file before reading
  } catch (const toml::parse_error& e) {
    std::string where = path;
    if (e.source().begin.line > 0) where += ":" + std::to_string(e.source().begin.line);
    throw InputError(where + ": " + std::string(e.description()));
  }
  rd.only(t, "", {"cohort", "model", "free", "site", "multistart", "global", "profile", "sigma", "integrator", "envelope_tol", "rtol", "atol",
                  "sens_errcon", "trial_runs", "max_iterations", "function_tolerance", "parameter_tolerance", "until",
                  "warm_start", "threads", "out", "resume", "params", "bounds", "population", "random", "fixed",
                  "covariates", "candidates", "scm", "vpc", "vpc_strata", "vpc_bins", "bootstrap", "seed", "parameter_set",
                  "omega", "laplace_check", "predict_from"});
  FitArgs a;
  a.config = path;
  a.cohort = rd.string(t, "cohort", "cohort", "");
  a.model = rd.string(t, "model", "model", "", {to_string(ModelKind::ClosedLoop), to_string(ModelKind::Controller)});
  // "A,B" or ["A", "B"] (candidates: "A,B; A,C" or ["A,B", "A,C"])
  auto list = [&](const char* key, std::string& out, char sep) {
    if (const toml::node* n = t.get(key)) {
      if (const toml::array* arr = n->as_array()) {
        for (const toml::node& e : *arr) {
          if (!out.empty()) out += sep;
          out += rd.string(e, key);
        }
      } else {
        out = rd.string(*n, key);
      }
    }
  };
  list("free", a.free, ',');
  list("random", a.random, ',');
  list("fixed", a.fixed, ',');
  list("candidates", a.candidates, ';');
  a.covariates = rd.string(t, "covariates", "covariates", "");
  a.scm = rd.string(t, "scm", "scm", "");
  a.vpc = static_cast<int>(rd.integer(t, "vpc", "vpc", a.vpc, 0, 100000));
  a.bootstrap = static_cast<int>(rd.integer(t, "bootstrap", "bootstrap", a.bootstrap, 0, 100000));
  a.seed = rd.integer(t, "seed", "seed", a.seed, 0, INT64_MAX);
  a.vpc_strata = rd.string(t, "vpc_strata", "vpc_strata", "");
  a.vpc_bins = rd.string(t, "vpc_bins", "vpc_bins", a.vpc_bins);
  a.omega = rd.string(t, "omega", "omega", "diagonal");
  a.predict_from = rd.string(t, "predict_from", "predict_from", "");
  a.site = rd.string(t, "site", "site", "", {"ao", "sa", "manifest"});
  if (a.site == "manifest") a.site.clear();
  a.multistart = static_cast<int>(rd.integer(t, "multistart", "multistart", a.multistart, 1, 100000));
  a.max_iterations = static_cast<int>(rd.integer(t, "max_iterations", "max_iterations", a.max_iterations, 1, 1000000));
  a.threads = static_cast<int>(rd.integer(t, "threads", "threads", a.threads, 1, 1024));
  for (auto [key, flag] : {std::pair{"global", &a.global}, std::pair{"profile", &a.profile}, std::pair{"resume", &a.resume},
                            std::pair{"population", &a.population}, std::pair{"laplace_check", &a.laplace_check}})
    if (const toml::node* n = t.get(key)) {
      if (!n->is_boolean()) rd.fail(n, key, "must be true or false");
      *flag = *n->value<bool>();
    }
  if (t.get("integrator"))
    a.integrator = rd.choice(t, "integrator", "integrator", Integrator::lanes, {Integrator::lanes, Integrator::envelope, Integrator::cvodes});
  a.sens_errcon = rd.choice(t, "sens_errcon", "sens_errcon", a.sens_errcon);
  a.trial_runs = rd.choice(t, "trial_runs", "trial_runs", a.trial_runs);
  auto any = [](double) { return true; };
  rd.number(t, "sigma", "sigma", a.sigma, [](double v) { return limits::fit_sigma_violation(v).empty(); },
            limits::fit_sigma_violation(1e300));
  rd.number(t, "rtol", "rtol", a.rtol, any, "");
  rd.number(t, "envelope_tol", "envelope_tol", a.envelope_tol, any, "");
  rd.number(t, "atol", "atol", a.atol, any, "");
  rd.number(t, "function_tolerance", "function_tolerance", a.function_tolerance, any, "");
  rd.number(t, "parameter_tolerance", "parameter_tolerance", a.parameter_tolerance, any, "");
  if (const toml::node* n = t.get("until")) {  // inf (the whole record) is allowed here
    if (!n->is_number()) rd.fail(n, "until", "must be a number");
    a.until = *n->value<double>();
  }
  if (const toml::node* n = t.get("warm_start")) {
    const std::string v = rd.string(*n, "warm_start");
    try {
      a.warm_pilots = parse_warm_start(v, "warm_start");
    } catch (const InputError&) {
      rd.fail(n, "warm_start", "must be \"none\", \"pilot\" or \"pilot:N\" with N >= 1");
    }
  }
  a.out = rd.string(t, "out", "out", "");
  a.parameter_set = rd.string(t, "parameter_set", "parameter_set", "");
  if (const toml::table* p = rd.table(t, "params", "params"))
    for (auto&& [k, v] : *p) a.sets.push_back(std::string(k.str()) + "=" + shortest(rd.number(v, "params." + std::string(k.str()))));
  if (const toml::table* b = rd.table(t, "bounds", "bounds"))
    for (auto&& [k, v] : *b) {
      const std::string key = "bounds." + std::string(k.str());
      const std::vector<double> lh = rd.numbers(v, key);
      if (lh.size() != 2 || !v.is_array()) rd.fail(&v, key, "must be [LOW, HIGH]");
      if (const std::string why = fitting::bounds_violation(lh[0], lh[1]); !why.empty())
        rd.fail(&v, key, "[" + significant(lh[0]) + ", " + significant(lh[1]) + "] " + why);
      a.bounds.push_back(std::string(k.str()) + "=" + shortest(lh[0]) + ":" + shortest(lh[1]));
    }
  return a;
}

FitArgs merge_fit_args(const FitArgs& file, const FitArgs& cli, const std::vector<std::string>& given) {
  FitArgs m = file;
  auto has = [&](const char* flag) { return std::find(given.begin(), given.end(), flag) != given.end(); };
#define CVSID_FLAG(flag, field) \
  if (has(flag)) m.field = cli.field;
  CVSID_FLAG("--cohort", cohort) CVSID_FLAG("--model", model) CVSID_FLAG("--free", free) CVSID_FLAG("--site", site)
  CVSID_FLAG("--out", out) CVSID_FLAG("--multistart", multistart) CVSID_FLAG("--max-iterations", max_iterations)
  CVSID_FLAG("--threads", threads) CVSID_FLAG("--profile", profile) CVSID_FLAG("--global", global)
  CVSID_FLAG("--resume", resume) CVSID_FLAG("--integrator", integrator) CVSID_FLAG("--sens-errcon", sens_errcon) CVSID_FLAG("--trial-runs", trial_runs)
  CVSID_FLAG("--sigma", sigma) CVSID_FLAG("--rtol", rtol) CVSID_FLAG("--atol", atol) CVSID_FLAG("--envelope-tol", envelope_tol) CVSID_FLAG("--until", until)
  CVSID_FLAG("--function-tolerance", function_tolerance) CVSID_FLAG("--parameter-tolerance", parameter_tolerance)
  CVSID_FLAG("--warm-start", warm_pilots)
  CVSID_FLAG("--population", population) CVSID_FLAG("--random", random) CVSID_FLAG("--fixed", fixed)
  CVSID_FLAG("--covariates", covariates) CVSID_FLAG("--candidates", candidates) CVSID_FLAG("--scm", scm)
  CVSID_FLAG("--vpc", vpc) CVSID_FLAG("--vpc-strata", vpc_strata) CVSID_FLAG("--vpc-bins", vpc_bins)
  CVSID_FLAG("--bootstrap", bootstrap) CVSID_FLAG("--seed", seed)
  CVSID_FLAG("--parameter-set", parameter_set)
  CVSID_FLAG("--omega", omega) CVSID_FLAG("--laplace-check", laplace_check) CVSID_FLAG("--predict-from", predict_from)
#undef CVSID_FLAG
  m.sets = override_by_name(file.sets, cli.sets);
  m.bounds = override_by_name(file.bounds, cli.bounds);
  m.config = cli.config;
  m.force = cli.force;
  m.allow_outside_files = cli.allow_outside_files;
  return m;
}

}  // namespace cvsid::cli
