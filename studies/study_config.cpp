// Reading a study configuration (studies/study.hpp documents the keys) and writing it back
// resolved: every key with its value, defaults included, so the file's `config` attribute says
// exactly what ran and `--resume` can refuse a file written by a different study.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>
#include <stdexcept>
#include <toml++/toml.h>

#include "core/batch/run_batch.hpp"
#include "core/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"
#include "data/csv.hpp"
#include "data/protocols.hpp"
#include "studies/study.hpp"
#include "studies/toml_reader.hpp"

namespace cvsid::studies {

namespace {

using Kind = OutputSpec::Kind;

std::string num(double v) { return shortest_float(v); }  // reads back as the same double
std::string quoted(const std::string& s) { return toml_quoted(s); }

using Reader = TomlReader;

struct Builder {
  Reader rd;
  std::filesystem::path base_dir;
  StudyConfig c;
  std::ostringstream res;  // resolved TOML
  std::vector<std::pair<std::string, std::string>> rules;

  std::string model_name() const { return std::string(to_string(c.model)); }
  std::vector<std::string> observables() const {
    std::vector<std::string> v;
    auto names = c.model == ModelKind::OpenLoop ? models::OpenLoop::observable_names() : models::ClosedLoop::observable_names();
    for (auto n : names) v.emplace_back(n);
    return v;
  }
  int observable(const toml::node* n, const std::string& key, const std::string& name) const {
    const auto v = observables();
    for (std::size_t i = 0; i < v.size(); ++i)
      if (v[i] == name) return static_cast<int>(i);
    std::string list;
    for (const auto& s : v) list += (list.empty() ? "" : ", ") + s;
    rd.fail(n, key, "unknown observable \"" + name + "\" of model " + model_name() + " (known: " + list + ")");
  }

  void protocol(const toml::table* t) {
    const std::string k = "protocol";
    res << "\n[protocol]\n";
    if (c.model == ModelKind::OpenLoop) {
      if (!t) rd.fail(nullptr, k, "missing table [protocol] with duration_s = S (open-loop runs without inputs)");
      rd.only(*t, k + ".", {"duration_s", "end_s"});
      double d = 0;
      rd.number(*t, "duration_s", k + ".duration_s", d, [](double v) { return v > 0; }, "must be > 0 s");
      rd.number(*t, "end_s", k + ".end_s", d, [](double v) { return v > 0; }, "must be > 0 s");
      if (!(d > 0)) rd.fail(t, k + ".duration_s", "missing (simulated time of model A, s)");
      c.t_end = d;
      c.protocol = model_name();
      c.phases = {{"all", 0, d}};
      res << "duration_s = " << num(d) << "\n";
      return;
    }
    if (!t) rd.fail(nullptr, k, "missing table [protocol] (builtin = \"rest\"|\"walk\"|\"run\"|\"bruce\", or file = \"inputs.csv\")");
    const toml::node* b = t->get("builtin");
    const toml::node* f = t->get("file");
    if (!b == !f) rd.fail(t, k, "needs exactly one of builtin = \"rest\"|\"walk\"|\"run\"|\"bruce\" or file = \"inputs.csv\"");
    auto opt = [&](std::string_view name, double& v, auto ok, const char* rule) {
      rd.number(*t, name, k + "." + std::string(name), v, ok, rule);
      res << name << " = " << num(v) << "\n";
    };
    auto any = [](double) { return true; };
    if (b) {
      const std::string name = rd.string(*t, "builtin", k + ".builtin", "", {"rest", "walk", "run", "bruce"});
      c.protocol = name;
      res << "builtin = " << quoted(name) << "\n";
      if (name == "rest") {
        rd.only(*t, k + ".", {"builtin", "end_s", "duration_s", "hr_bpm", "dt_s"});
        data::RestOptions o;
        opt("duration_s", o.duration_s, any, "");
        opt("hr_bpm", o.hr_bpm, any, "");
        opt("dt_s", o.dt_s, any, "");
        rd.checked(t, k, [&] { c.inputs = data::rest_protocol(o); });
        c.phases = {{"rest", 0, o.duration_s}};
      } else if (name == "walk" || name == "run") {
        rd.only(*t, k + ".", {"builtin", "end_s", "duration_s", "hr_rest_bpm", "hr_bpm", "workload", "hr_lag_s", "workload_lag_s", "dt_s"});
        data::SteadyExerciseOptions o = name == "walk" ? data::walk_defaults() : data::run_defaults();
        opt("duration_s", o.duration_s, any, "");
        opt("hr_rest_bpm", o.hr_rest_bpm, any, "");
        opt("hr_bpm", o.hr_bpm, any, "");
        opt("workload", o.workload, any, "");
        opt("hr_lag_s", o.hr_lag_s, any, "");
        opt("workload_lag_s", o.workload_lag_s, any, "");
        opt("dt_s", o.dt_s, any, "");
        rd.checked(t, k, [&] { c.inputs = data::steady_exercise_protocol(o, name); });
        c.phases = {{"exercise", 0, o.duration_s}};
        c.has_exercise = true;
        c.exercise_t0 = 0;
        c.exercise_t1 = o.duration_s;
      } else {
        rd.only(*t, k + ".", {"builtin", "end_s", "rest_s", "n_stages", "stage_s", "recovery_s", "hr_rest_bpm", "hr_peak_bpm",
                              "hr_recovery_bpm", "hr_lag_s", "workload_lag_s", "dt_s"});
        data::BruceOptions o;
        opt("rest_s", o.rest_s, any, "");
        o.n_stages = static_cast<int>(rd.integer(*t, "n_stages", k + ".n_stages", o.n_stages, 1, 100));
        res << "n_stages = " << o.n_stages << "\n";
        opt("stage_s", o.stage_s, any, "");
        opt("recovery_s", o.recovery_s, any, "");
        opt("hr_rest_bpm", o.hr_rest_bpm, any, "");
        opt("hr_peak_bpm", o.hr_peak_bpm, any, "");
        opt("hr_recovery_bpm", o.hr_recovery_bpm, any, "");
        opt("hr_lag_s", o.hr_lag_s, any, "");
        opt("workload_lag_s", o.workload_lag_s, any, "");
        opt("dt_s", o.dt_s, any, "");
        rd.checked(t, k, [&] { c.inputs = data::bruce_protocol(o); });
        double t0 = 0;
        c.phases.push_back({"rest", 0, o.rest_s});
        t0 = o.rest_s;
        for (int s = 1; s <= o.n_stages; ++s, t0 += o.stage_s) c.phases.push_back({"stage" + std::to_string(s), t0, t0 + o.stage_s});
        c.phases.push_back({"recovery", t0, t0 + o.recovery_s});
        c.has_exercise = true;
        c.exercise_t0 = o.rest_s;
        c.exercise_t1 = t0;
      }
    } else {
      rd.only(*t, k + ".", {"file", "end_s", "stage_ends_s", "exercise_s"});
      std::filesystem::path p = rd.string(*f, k + ".file");
      if (p.is_relative()) p = base_dir / p;
      c.protocol = p.lexically_normal().string();
      res << "file = " << quoted(c.protocol) << "\n";
      c.inputs = data::read_inputs(c.protocol);
      const double end = c.inputs.time_s.back();
      if (const toml::node* s = t->get("stage_ends_s")) {
        double prev = c.inputs.time_s.front();
        res << "stage_ends_s = [";
        for (double e : rd.numbers(*s, k + ".stage_ends_s")) {
          if (!(e > prev && e <= end)) rd.fail(s, k + ".stage_ends_s", significant(e) + " must increase and lie within the inputs' time span");
          res << (c.phases.empty() ? "" : ", ") << num(e);
          c.phases.push_back({"stage" + std::to_string(c.phases.size() + 1), prev, e});
          prev = e;
        }
        res << "]\n";
      }
      if (const toml::node* e = t->get("exercise_s")) {
        const auto v = rd.numbers(*e, k + ".exercise_s");
        if (v.size() != 2 || !(v[0] < v[1]) || v[0] < c.inputs.time_s.front() || v[1] > end)
          rd.fail(e, k + ".exercise_s", "must be [start, end] with start < end within the inputs' time span");
        c.has_exercise = true;
        c.exercise_t0 = v[0];
        c.exercise_t1 = v[1];
        res << "exercise_s = [" << num(v[0]) << ", " << num(v[1]) << "]\n";
      }
    }
    c.t_end = c.inputs.time_s.back();
    if (const toml::node* e = t->get("end_s")) {
      const double v = rd.number(*e, k + ".end_s");
      if (!(v > c.inputs.time_s.front() && v <= c.t_end))
        rd.fail(e, k + ".end_s", significant(v) + " must lie after the first input sample and not after its end " + significant(c.t_end));
      c.t_end = v;
    }
    res << "end_s = " << num(c.t_end) << "\n";
  }

  void solver(const toml::table* t) {
    const std::string k = "solver";
    SolverSpec& s = c.solver;
    if (t) {
      const Reader::Section sec = rd.section(*t, k);
      sec.only({"integrator", "rtol", "atol", "h_max", "max_steps"});
      s.integrator = sec.choice("integrator", s.integrator, {Integrator::batch, Integrator::cvodes});
      auto any = [](double) { return true; };
      sec.number("rtol", s.tol.rtol, any, "");
      sec.number("atol", s.tol.atol, any, "");
      sec.number("h_max", s.tol.h_max, any, "");
      s.tol.max_steps = sec.integer("max_steps", s.tol.max_steps, 1, 1000000000000L);
    }
    rd.checked(t, k, [&] { batch::check_tolerances(s.integrator, s.tol); });
    res << "\n[solver]\nintegrator = " << quoted(std::string(to_string(s.integrator))) << "\nrtol = " << num(s.tol.rtol)
        << "\natol = " << num(s.tol.atol) << "\nh_max = " << num(s.tol.h_max) << "\nmax_steps = " << s.tol.max_steps << "\n";
  }

  void parameters(const toml::table* fixed, const toml::table* params) {
    const auto table = c.table();
    c.base = default_params(table);
    if (fixed)
      for (auto&& [k, v] : *fixed) {
        const std::string key = "fixed." + std::string(k.str());
        const int i = find_param(table, k.str());
        if (i < 0) rd.fail(&v, key, "not a parameter of model " + model_name() + " (known: " + param_names(table) + ")");
        const double x = rd.number(v, key);
        rd.checked(&v, key, [&] { check_param(table[i], x, "value"); });
        c.base[i] = x;
      }
    res << "\n[fixed]  # every parameter of the model before the design and the covariate model\n";
    for (std::size_t i = 0; i < table.size(); ++i) res << table[i].name << " = " << num(c.base[i]) << "  # " << table[i].unit << "\n";
    res << "\n[parameters]\n";
    if (!params) return;
    // Columns in the model's parameter-table order (toml++ tables iterate alphabetically).
    for (std::size_t i = 0; i < table.size(); ++i) {
      const toml::node* v = params->get(table[i].name);
      if (!v) continue;
      const std::string key = "parameters." + std::string(table[i].name);
      Factor f;
      f.name = table[i].name;
      f.unit = table[i].unit;
      if (const toml::array* a = v->as_array()) {
        if (a->size() != 2) rd.fail(v, key, "an array must be [min, max] (uniform)");
        f.a = rd.number(*a->get(0), key);
        f.b = rd.number(*a->get(1), key);
      } else if (const toml::table* t = v->as_table()) {
        const std::string d = rd.string(*t, "dist", key + ".dist", "uniform", {"uniform", "log-uniform", "normal", "lognormal"});
        auto need = [&](const char* name, double& out) {
          const toml::node* n = t->get(name);
          if (!n) rd.fail(v, key + "." + name, "missing (a " + d + " distribution needs it)");
          out = rd.number(*n, key + "." + name);
        };
        if (d == "uniform" || d == "log-uniform") {
          rd.only(*t, key + ".", {"dist", "min", "max", "levels"});
          f.dist = d == "uniform" ? Dist::Uniform : Dist::LogUniform;
          need("min", f.a);
          need("max", f.b);
          f.levels = static_cast<int>(rd.integer(*t, "levels", key + ".levels", 0, 1, 100000));
        } else if (d == "normal") {
          rd.only(*t, key + ".", {"dist", "mean", "sd"});
          f.dist = Dist::Normal;
          need("mean", f.a);
          need("sd", f.b);
          if (!(f.b > 0)) rd.fail(v, key + ".sd", significant(f.b) + " must be > 0");
        } else {
          rd.only(*t, key + ".", {"dist", "median", "sigma_log"});
          f.dist = Dist::LogNormal;
          need("median", f.a);
          need("sigma_log", f.b);
          if (!(f.a > 0)) rd.fail(v, key + ".median", significant(f.a) + " must be > 0");
          if (!(f.b > 0)) rd.fail(v, key + ".sigma_log", significant(f.b) + " must be > 0");
        }
      } else {
        rd.fail(v, key, "must be a table {dist, ...} or [min, max]");
      }
      if (f.bounded()) {
        if (!(f.a < f.b)) rd.fail(v, key, "min=" + significant(f.a) + " must be < max=" + significant(f.b));
        if (f.dist == Dist::LogUniform && !(f.a > 0)) rd.fail(v, key, "a log-uniform range needs min > 0");
        for (double x : {f.a, f.b}) rd.checked(v, key, [&] { check_param(table[i], x, "range"); });
      }
      c.factors.push_back(f);
      c.factor_param.push_back(static_cast<int>(i));
      res << f.name << " = { dist = ";
      switch (f.dist) {
        case Dist::Uniform:
        case Dist::LogUniform:
          res << (f.dist == Dist::Uniform ? "\"uniform\"" : "\"log-uniform\"") << ", min = " << num(f.a) << ", max = " << num(f.b);
          if (f.levels) res << ", levels = " << f.levels;
          break;
        case Dist::Normal: res << "\"normal\", mean = " << num(f.a) << ", sd = " << num(f.b); break;
        default: res << "\"lognormal\", median = " << num(f.a) << ", sigma_log = " << num(f.b); break;
      }
      res << " }  # " << f.unit << "\n";
    }
    for (auto&& [k, v] : *params)
      if (find_param(table, k.str()) < 0)
        rd.fail(&v, "parameters." + std::string(k.str()), "not a parameter of model " + model_name() + " (known: " + param_names(table) + ")");
  }

  void covariates(const toml::table* t, const toml::table* model) {
    if (!t) {
      if (model) rd.fail(model, "covariate_model", "needs a [covariates] table (age, sex)");
      return;
    }
    c.covariates = true;
    const std::string k = "covariates";
    rd.only(*t, k + ".", {"age", "sex"});
    res << "\n[covariates]\n";
    if (const toml::node* a = t->get("age")) {
      if (const toml::table* at = a->as_table()) {
        rd.only(*at, k + ".age.", {"min", "max", "levels"});
        Factor f;
        f.name = "age", f.unit = "years";
        for (auto [name, dst] : {std::pair{"min", &f.a}, std::pair{"max", &f.b}}) {
          const toml::node* n = at->get(name);
          if (!n) rd.fail(a, k + ".age." + name, "missing (an age range needs min and max, years)");
          *dst = rd.number(*n, k + ".age." + name);
        }
        if (!(f.a >= 0 && f.a < f.b && f.b <= 120)) rd.fail(a, k + ".age", "must satisfy 0 <= min < max <= 120 years");
        f.levels = static_cast<int>(rd.integer(*at, "levels", k + ".age.levels", 0, 1, 100000));
        c.factors.push_back(f);
        c.factor_param.push_back(kFactorAge);
        res << "age = { min = " << num(f.a) << ", max = " << num(f.b) << (f.levels ? ", levels = " + std::to_string(f.levels) : "")
            << " }  # years\n";
      } else {
        c.age = rd.number(*a, k + ".age");
        if (!(c.age >= 0 && c.age <= 120)) rd.fail(a, k + ".age", significant(c.age) + " must be within 0-120 years");
        res << "age = " << num(c.age) << "\n";
      }
    } else {
      res << "age = " << num(c.age) << "\n";
    }
    std::vector<std::string> sexes{"M"};
    const toml::node* s = t->get("sex");
    if (s) {
      sexes.clear();
      if (const toml::array* arr = s->as_array()) {
        for (const toml::node& e : *arr) sexes.push_back(rd.string(e, k + ".sex"));
      } else {
        sexes.push_back(rd.string(*s, k + ".sex"));
      }
      for (const auto& x : sexes)
        if (x != "M" && x != "F") rd.fail(s, k + ".sex", "\"" + x + "\" must be \"M\" or \"F\"");
      if (sexes.empty() || sexes.size() > 2 || (sexes.size() == 2 && sexes[0] == sexes[1]))
        rd.fail(s, k + ".sex", "must be \"M\", \"F\" or [\"M\", \"F\"]");
    }
    if (sexes.size() == 2) {
      Factor f;
      f.name = "sex", f.unit = "1 = female";
      f.dist = Dist::Categorical;
      for (const auto& x : sexes) f.values.push_back(x == "F" ? 1.0 : 0.0), f.labels.push_back(x);
      c.factors.push_back(f);
      c.factor_param.push_back(kFactorSex);
      res << "sex = [" << quoted(sexes[0]) << ", " << quoted(sexes[1]) << "]\n";
    } else {
      c.sex_female = sexes[0] == "F" ? 1.0 : 0.0;
      res << "sex = " << quoted(sexes[0]) << "\n";
    }
    if (model) {
      for (auto&& [name, v] : *model) rules.emplace_back(std::string(name.str()), rd.string(v, "covariate_model." + std::string(name.str())));
    } else {
      rules.emplace_back(kDefaultCovariateParam, kDefaultCovariateFormula);
    }
    std::string where = rd.source;
    if (model && model->source().begin.line > 0) where += ":" + std::to_string(model->source().begin.line);
    c.covariate_model = CovariateModel(c.table(), rules, where + ": covariate_model");
    res << "\n[covariate_model]" << (model ? "" : "  # docs/model.md default (Kardos 2001, Laitinen 1998)") << "\n";
    for (const auto& [name, f] : rules) res << name << " = " << quoted(f) << "\n";
  }

  void design(const toml::table* t) {
    const std::string k = "design";
    if (!t) rd.fail(nullptr, k, "missing table [design] (type = \"grid\"|\"lhs\"|\"sobol\"|\"morris\")");
    const std::string type = rd.string(*t, "type", k + ".type", "", {"grid", "lhs", "sobol", "morris"});
    if (type.empty()) rd.fail(t, k + ".type", "missing (\"grid\", \"lhs\", \"sobol\" or \"morris\")");
    DesignSpec& d = c.design;
    d.seed = c.seed;
    res << "\n[design]\ntype = " << quoted(type) << "\n";
    if (c.factors.empty()) rd.fail(t, k, "the study varies nothing: give [parameters] or varying [covariates]");
    if (type == "grid") {
      rd.only(*t, k + ".", {"type", "levels"});
      d.kind = DesignKind::Grid;
      d.levels = static_cast<int>(rd.integer(*t, "levels", k + ".levels", 3, 1, 100000));
      res << "levels = " << d.levels << "\n";
    } else if (type == "lhs") {
      rd.only(*t, k + ".", {"type", "N"});
      d.kind = DesignKind::Lhs;
      d.n = rd.integer(*t, "N", k + ".N", 0, 1, 100000000);
      if (!d.n) rd.fail(t, k + ".N", "missing (number of samples)");
      res << "N = " << d.n << "\n";
    } else if (type == "sobol") {
      rd.only(*t, k + ".", {"type", "N", "bootstrap", "confidence"});
      d.kind = DesignKind::Saltelli;
      d.n = rd.integer(*t, "N", k + ".N", 0, 2, 100000000);
      if (!d.n) rd.fail(t, k + ".N", "missing (base samples; the study runs N (P + 2) samples)");
      c.bootstrap = static_cast<int>(rd.integer(*t, "bootstrap", k + ".bootstrap", c.bootstrap, 0, 100000));
      rd.number(*t, "confidence", k + ".confidence", c.confidence, [](double v) { return v > 0 && v < 1; }, "must be within (0, 1)");
      res << "N = " << d.n << "\nbootstrap = " << c.bootstrap << "\nconfidence = " << num(c.confidence) << "\n";
    } else {
      rd.only(*t, k + ".", {"type", "r", "levels"});
      d.kind = DesignKind::Morris;
      d.r = rd.integer(*t, "r", k + ".r", 0, 2, 10000000);
      if (!d.r) rd.fail(t, k + ".r", "missing (number of trajectories)");
      d.levels = static_cast<int>(rd.integer(*t, "levels", k + ".levels", 4, 2, 1000));
      if (d.levels % 2) rd.fail(t->get("levels"), k + ".levels", std::to_string(d.levels) + " must be even (Morris' Delta = p / (2 (p - 1)))");
      res << "r = " << d.r << "\nlevels = " << d.levels << "\n";
    }
    if (d.kind == DesignKind::Grid || d.kind == DesignKind::Morris)
      for (const Factor& f : c.factors)
        if (!f.bounded())
          rd.fail(t, k + ".type", "\"" + type + "\" needs bounded factors (uniform, log-uniform): " + f.name + " is " +
                                      (f.dist == Dist::Normal ? "normal" : "lognormal") + " (use lhs or sobol)");
  }

  // One [[outputs]] entry -> one or more columns.
  void output(const toml::table& t, std::size_t idx) {
    const std::string k = "outputs[" + std::to_string(idx) + "]";
    const std::string kind = rd.string(t, "kind", k + ".kind", "", {"max", "min", "mean", "range", "peak_sbp", "sbp", "dbp", "map", "recovery_time"});
    if (kind.empty()) rd.fail(&t, k + ".kind", "missing (max, min, mean, range, peak_sbp, sbp, dbp, map, recovery_time)");
    const std::string name = rd.string(t, "name", k + ".name", "");
    const bool window_kind = kind == "max" || kind == "min" || kind == "mean" || kind == "range" || kind == "peak_sbp";
    const std::string site = rd.string(t, "site", k + ".site", "ao");
    if (window_kind) {
      if (kind == "peak_sbp")
        rd.only(t, k + ".", {"kind", "name", "site", "window", "from_s", "to_s"});
      else
        rd.only(t, k + ".", {"kind", "name", "observable", "window", "from_s", "to_s"});
      OutputSpec o;
      if (kind == "peak_sbp") {
        o.observable = "p_" + site;
        o.obs = observable(t.get("site"), k + ".site", o.observable);
      } else {
        const toml::node* ob = t.get("observable");
        if (!ob) rd.fail(&t, k + ".observable", "missing (e.g. \"p_ao\", \"emax\", \"esp\", \"map\")");
        o.observable = rd.string(*ob, k + ".observable");
        o.obs = observable(ob, k + ".observable", o.observable);
      }
      std::string suffix;
      o.t0 = 0, o.t1 = c.t_end;
      const toml::node* w = t.get("window");
      if (w && (t.get("from_s") || t.get("to_s"))) rd.fail(w, k + ".window", "give either window or from_s/to_s");
      if (w) {
        const std::string wn = rd.string(*w, k + ".window");
        if (wn == "exercise") {
          if (!c.has_exercise) rd.fail(w, k + ".window", "\"exercise\": the protocol has no exercise phase (file protocols: exercise_s)");
          o.t0 = c.exercise_t0, o.t1 = c.exercise_t1;
        } else if (wn != "all") {
          auto it = std::find_if(c.phases.begin(), c.phases.end(), [&](const Phase& p) { return p.name == wn; });
          std::string list = "all";
          if (c.has_exercise) list += ", exercise";
          for (const auto& p : c.phases) list += ", " + p.name;
          if (it == c.phases.end()) rd.fail(w, k + ".window", "\"" + wn + "\" is not a phase of the protocol (known: " + list + ")");
          o.t0 = it->t0, o.t1 = it->t1;
        }
        if (wn != "all") suffix = "_" + wn;
      } else if (t.get("from_s") || t.get("to_s")) {
        auto any = [](double) { return true; };
        rd.number(t, "from_s", k + ".from_s", o.t0, any, "");
        rd.number(t, "to_s", k + ".to_s", o.t1, any, "");
        suffix = "_" + significant(o.t0) + "_" + significant(o.t1) + "s";
      }
      if (!(o.t0 >= 0 && o.t0 < o.t1 && o.t1 <= c.t_end))
        rd.fail(&t, k, "window [" + significant(o.t0) + ", " + significant(o.t1) + "] s must satisfy 0 <= from < to <= " + significant(c.t_end));
      auto add = [&](Kind kk, const std::string& nm) {
        o.kind = kk;
        o.name = nm;
        c.outputs.push_back(o);
      };
      if (kind == "peak_sbp") add(Kind::Max, name.empty() ? "peak_sbp_" + site + suffix : name);
      else if (kind == "range") {
        const std::string base = name.empty() ? o.observable : name;
        add(Kind::Min, base + "_min" + (name.empty() ? suffix : ""));
        add(Kind::Max, base + "_max" + (name.empty() ? suffix : ""));
      } else {
        const Kind kk = kind == "max" ? Kind::Max : kind == "min" ? Kind::Min : Kind::Mean;
        add(kk, name.empty() ? o.observable + "_" + kind + suffix : name);
      }
    } else if (kind == "sbp" || kind == "dbp" || kind == "map") {
      rd.only(t, k + ".", {"kind", "name", "site", "at_s", "at"});
      observable(t.get("site"), k + ".site", "p_" + site);
      OutputSpec o;
      o.kind = kind == "sbp" ? Kind::Sbp : kind == "dbp" ? Kind::Dbp : Kind::Map;
      o.site = site;
      const toml::node* at_s = t.get("at_s");
      const toml::node* at = t.get("at");
      if (!at_s == !at) rd.fail(&t, k, "needs exactly one of at_s = t | [t, ...] or at = \"stage_ends\"");
      std::vector<std::pair<double, std::string>> times;
      if (at) {
        rd.string(t, "at", k + ".at", "", {"stage_ends"});
        if (c.phases.empty()) rd.fail(at, k + ".at", "the protocol has no stages (file protocols: stage_ends_s)");
        for (const auto& p : c.phases) times.emplace_back(p.t1, p.name);
      } else {
        for (double x : rd.numbers(*at_s, k + ".at_s")) times.emplace_back(x, "t" + significant(x) + "s");
      }
      if (!name.empty() && times.size() > 1) rd.fail(t.get("name"), k + ".name", "one name cannot label several reading times (leave it out)");
      for (const auto& [x, label] : times) {
        if (!(x > 0 && x <= c.t_end))
          rd.fail(at ? at : at_s, k, "reading time " + significant(x) + " s must lie within (0, " + significant(c.t_end) + "]");
        o.t1 = x;
        o.name = name.empty() ? kind + "_" + site + "_" + label : name;
        c.outputs.push_back(o);
      }
    } else {  // recovery_time
      rd.only(t, k + ".", {"kind", "name", "site", "tolerance_mmHg", "every_s"});
      observable(t.get("site"), k + ".site", "p_" + site);
      if (!c.has_exercise) rd.fail(&t, k + ".kind", "recovery_time needs an exercise phase (bruce, walk, run; file protocols: exercise_s)");
      OutputSpec o;
      o.kind = Kind::RecoveryTime;
      o.site = site;
      rd.number(t, "tolerance_mmHg", k + ".tolerance_mmHg", o.tol_mmHg, [](double v) { return v > 0; }, "must be > 0 mmHg");
      rd.number(t, "every_s", k + ".every_s", o.every_s, [](double v) { return v > 0; }, "must be > 0 s");
      if (!(c.exercise_t0 > 0)) rd.fail(&t, k + ".kind", "recovery_time needs rest before the exercise (its MAP is the reference)");
      o.t0 = c.exercise_t0, o.t1 = c.exercise_t1;
      o.name = name.empty() ? "map_" + site + "_recovery_s" : name;
      c.outputs.push_back(o);
    }
  }

  void outputs(const toml::node* n) {
    if (!n) rd.fail(nullptr, "outputs", "missing: give at least one [[outputs]] table");
    const toml::array* a = n->as_array();
    if (!a || a->empty()) rd.fail(n, "outputs", "must be an array of tables [[outputs]]");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const toml::table* t = a->get(i)->as_table();
      if (!t) rd.fail(a->get(i), "outputs[" + std::to_string(i) + "]", "must be a table");
      output(*t, i);
    }
    for (std::size_t i = 0; i < c.outputs.size(); ++i)
      for (std::size_t j = 0; j < i; ++j)
        if (c.outputs[i].name == c.outputs[j].name) rd.fail(n, "outputs", "two outputs are named \"" + c.outputs[i].name + "\" (give name = ...)");
    static const char* kinds[] = {"max", "min", "mean", "sbp", "dbp", "map", "recovery_time"};
    for (const OutputSpec& o : c.outputs) {
      res << "\n[[outputs]]\nname = " << quoted(o.name) << "\nkind = " << quoted(kinds[static_cast<int>(o.kind)]) << "\n";
      if (o.obs >= 0) res << "observable = " << quoted(o.observable) << "\nfrom_s = " << num(o.t0) << "\nto_s = " << num(o.t1) << "\n";
      else if (o.kind == Kind::RecoveryTime)
        res << "site = " << quoted(o.site) << "\ntolerance_mmHg = " << num(o.tol_mmHg) << "\nevery_s = " << num(o.every_s)
            << "  # exercise " << num(o.t0) << " to " << num(o.t1) << " s\n";
      else res << "site = " << quoted(o.site) << "\nat_s = " << num(o.t1) << "\n";
    }
  }
};

}  // namespace

std::span<const ParamInfo> StudyConfig::table() const {
  return model == ModelKind::OpenLoop ? models::OpenLoop::params() : models::ClosedLoop::params();
}

StudyConfig read_study_config(const std::filesystem::path& path) {
  return parse_study_config(data::read_file_bytes(path), path.string(), path.parent_path());
}

StudyConfig parse_study_config(std::string_view text, const std::string& source, const std::filesystem::path& base_dir) {
  Builder b{Reader{source}, base_dir, {}, {}, {}};
  const Reader& rd = b.rd;
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(source + ":" + std::to_string(e.source().begin.line) + ": " + std::string(e.description()));
  }
  rd.only(root, "", {"model", "valves", "seed", "output_dt_s", "protocol", "solver", "parameters", "fixed", "covariates",
                     "covariate_model", "design", "outputs"});
  StudyConfig& c = b.c;
  c.source = source;
  c.model = rd.choice(root, "model", "model", c.model, {ModelKind::ClosedLoop, ModelKind::OpenLoop});
  if (root.get("valves") && c.model != ModelKind::OpenLoop) rd.fail(root.get("valves"), "valves", "applies to model open-loop only");
  c.valves = rd.choice(root, "valves", "valves", c.valves);
  c.seed = static_cast<std::uint64_t>(rd.integer(root, "seed", "seed", 1, 0, INT64_MAX));
  rd.number(root, "output_dt_s", "output_dt_s", c.output_dt_s, [](double v) { return v > 0 && v <= 1; }, "must be within (0, 1] s");
  b.res << "# cvsid study: resolved configuration\nmodel = " << quoted(b.model_name()) << "\n";
  if (c.model == ModelKind::OpenLoop) b.res << "valves = " << quoted(std::string(to_string(c.valves))) << "\n";
  b.res << "seed = " << c.seed << "\noutput_dt_s = " << num(c.output_dt_s) << "\n";
  b.protocol(rd.table(root, "protocol", "protocol"));
  b.solver(rd.table(root, "solver", "solver"));
  b.parameters(rd.table(root, "fixed", "fixed"), rd.table(root, "parameters", "parameters"));
  b.covariates(rd.table(root, "covariates", "covariates"), rd.table(root, "covariate_model", "covariate_model"));
  b.design(rd.table(root, "design", "design"));
  b.outputs(root.get("outputs"));
  c.resolved = b.res.str();
  return std::move(b.c);
}

std::vector<std::string> factor_names(const StudyConfig& c) {
  std::vector<std::string> v;
  for (const Factor& f : c.factors) v.push_back(f.name);
  return v;
}

std::vector<std::string> output_names(const StudyConfig& c) {
  std::vector<std::string> v;
  for (const OutputSpec& o : c.outputs) v.push_back(o.name);
  return v;
}

}  // namespace cvsid::studies
