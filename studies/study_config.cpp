// Reading a study configuration (studies/study.hpp documents the keys): parse_study_config, and
// writing it back resolved: to_toml, every key with its value, defaults included, so the file's
// `config` attribute says exactly what ran and `--resume` can refuse a file written by a
// different study.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>
#include <stdexcept>
#include <variant>
#include <toml++/toml.h>

#include "core/batch/run_batch.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
#include "base/limits.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/open_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/readings.hpp"
#include "core/simulation_config.hpp"
#include "data/csv.hpp"
#include "data/protocols.hpp"
#include "studies/study.hpp"
#include "base/toml_reader.hpp"

namespace cvsid::studies {

namespace {

using Kind = OutputSpec::Kind;

std::string quoted(const std::string& s) { return toml_quoted(s); }

using Reader = TomlReader;

// The numeric options of the built-in protocols, in the order the resolved configuration lists
// them (the reader and to_toml share the table). Bruce's rest_s and n_stages come first.
template <class O>
struct OptionField {
  const char* key;
  double O::*member;
};
constexpr OptionField<data::RestOptions> kRestFields[] = {
    {"duration_s", &data::RestOptions::duration_s}, {"hr_bpm", &data::RestOptions::hr_bpm}, {"dt_s", &data::RestOptions::dt_s}};
using Exercise = data::SteadyExerciseOptions;
constexpr OptionField<Exercise> kExerciseFields[] = {
    {"duration_s", &Exercise::duration_s}, {"hr_rest_bpm", &Exercise::hr_rest_bpm}, {"hr_bpm", &Exercise::hr_bpm},
    {"workload", &Exercise::workload},     {"hr_lag_s", &Exercise::hr_lag_s},       {"workload_lag_s", &Exercise::workload_lag_s},
    {"dt_s", &Exercise::dt_s}};
using Bruce = data::BruceOptions;
constexpr OptionField<Bruce> kBruceFields[] = {
    {"stage_s", &Bruce::stage_s},       {"recovery_s", &Bruce::recovery_s},         {"hr_rest_bpm", &Bruce::hr_rest_bpm},
    {"hr_peak_bpm", &Bruce::hr_peak_bpm}, {"hr_recovery_bpm", &Bruce::hr_recovery_bpm}, {"hr_lag_s", &Bruce::hr_lag_s},
    {"workload_lag_s", &Bruce::workload_lag_s}, {"dt_s", &Bruce::dt_s}};

// [[outputs]] kind of each OutputSpec::Kind in the resolved configuration.
constexpr const char* kOutputKinds[] = {"max", "min", "mean", "sbp", "dbp", "map", "recovery_time"};

// The [[outputs]] kinds a config may request (Names below): the window kinds first (up to
// peak_sbp), then the readings, then recovery_time. One request gives one or more OutputSpecs.
enum class Request { max, min, mean, range, peak_sbp, sbp, dbp, map, recovery_time };
bool window_request(Request r) { return r <= Request::peak_sbp; }

}  // namespace
}  // namespace cvsid::studies

template <>
struct cvsid::Names<cvsid::studies::Request> {
  using R = studies::Request;
  static constexpr std::array<std::pair<R, std::string_view>, 9> all{
      {{R::max, "max"}, {R::min, "min"}, {R::mean, "mean"}, {R::range, "range"}, {R::peak_sbp, "peak_sbp"},
       {R::sbp, "sbp"}, {R::dbp, "dbp"}, {R::map, "map"}, {R::recovery_time, "recovery_time"}}};
};

namespace cvsid::studies {
namespace {

struct Builder {
  Reader rd;
  std::filesystem::path base_dir;
  StudyConfig c;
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
      return;
    }
    if (!t) rd.fail(nullptr, k, "missing table [protocol] (builtin = \"rest\"|\"walk\"|\"run\"|\"bruce\", or file = \"inputs.csv\")");
    const toml::node* b = t->get("builtin");
    const toml::node* f = t->get("file");
    if (!b == !f) rd.fail(t, k, "needs exactly one of builtin = \"rest\"|\"walk\"|\"run\"|\"bruce\" or file = \"inputs.csv\"");
    // Every option of a built-in protocol is optional; the protocol function checks its rules.
    auto opts = [&](auto& o, const auto& fields) {
      for (const auto& f : fields) rd.number(*t, f.key, k + "." + f.key, o.*f.member, [](double) { return true; }, "");
    };
    if (b) {
      const data::Protocol proto = *rd.optional_choice<data::Protocol>(*t, "builtin", k + ".builtin");
      const std::string name(to_string(proto));
      c.protocol = name;
      if (proto == data::Protocol::rest) {
        rd.only(*t, k + ".", {"builtin", "end_s", "duration_s", "hr_bpm", "dt_s"});
        data::RestOptions& o = c.protocol_options.emplace<data::RestOptions>();
        opts(o, kRestFields);
        rd.checked(t, k, [&] { c.inputs = data::rest_protocol(o); });
        c.phases = {{"rest", 0, o.duration_s}};
      } else if (proto == data::Protocol::walk || proto == data::Protocol::run) {
        rd.only(*t, k + ".", {"builtin", "end_s", "duration_s", "hr_rest_bpm", "hr_bpm", "workload", "hr_lag_s", "workload_lag_s", "dt_s"});
        Exercise& o = c.protocol_options.emplace<Exercise>(proto == data::Protocol::walk ? data::walk_defaults() : data::run_defaults());
        opts(o, kExerciseFields);
        rd.checked(t, k, [&] { c.inputs = data::steady_exercise_protocol(o, name); });
        c.phases = {{"exercise", 0, o.duration_s}};
        c.has_exercise = true;
        c.exercise_t0 = 0;
        c.exercise_t1 = o.duration_s;
      } else {
        rd.only(*t, k + ".", {"builtin", "end_s", "rest_s", "n_stages", "stage_s", "recovery_s", "hr_rest_bpm", "hr_peak_bpm",
                              "hr_recovery_bpm", "hr_lag_s", "workload_lag_s", "dt_s"});
        Bruce& o = c.protocol_options.emplace<Bruce>();
        rd.number(*t, "rest_s", k + ".rest_s", o.rest_s, [](double) { return true; }, "");
        o.n_stages = static_cast<int>(rd.integer(*t, "n_stages", k + ".n_stages", o.n_stages, 1, 100));
        opts(o, kBruceFields);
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
      c.files.push_back(c.protocol);
      c.inputs = data::read_inputs(c.protocol);
      const double end = c.inputs.time_s.back();
      if (const toml::node* s = t->get("stage_ends_s")) {
        double prev = c.inputs.time_s.front();
        for (double e : rd.numbers(*s, k + ".stage_ends_s")) {
          if (!(e > prev && e <= end)) rd.fail(s, k + ".stage_ends_s", significant(e) + " must increase and lie within the inputs' time span");
          c.phases.push_back({"stage" + std::to_string(c.phases.size() + 1), prev, e});
          prev = e;
        }
      }
      if (const toml::node* e = t->get("exercise_s")) {
        const auto v = rd.numbers(*e, k + ".exercise_s");
        if (v.size() != 2 || !(v[0] < v[1]) || v[0] < c.inputs.time_s.front() || v[1] > end)
          rd.fail(e, k + ".exercise_s", "must be [start, end] with start < end within the inputs' time span");
        c.has_exercise = true;
        c.exercise_t0 = v[0];
        c.exercise_t1 = v[1];
      }
    }
    c.t_end = c.inputs.time_s.back();
    if (const toml::node* e = t->get("end_s")) {
      const double v = rd.number(*e, k + ".end_s");
      if (!(v > c.inputs.time_s.front() && v <= c.t_end))
        rd.fail(e, k + ".end_s", significant(v) + " must lie after the first input sample and not after its end " + significant(c.t_end));
      c.t_end = v;
    }
  }

  void solver(const toml::table* t) {
    const std::string k = "solver";
    SolverSpec& s = c.solver;
    // Model D runs on the fit kernel unless the study asks otherwise (docs/benchmarks.md: a fifth of
    // the batch integrator's time for the same readings).
    s.integrator = c.model == ModelKind::ClosedLoop ? Integrator::lanes : Integrator::batch;
    if (t) {
      const Reader::Section sec = rd.section(*t, k);
      sec.only({"integrator", "rtol", "atol", "h_max", "max_steps"});
      s.integrator = sec.choice("integrator", s.integrator, {Integrator::batch, Integrator::cvodes, Integrator::lanes});
      if (const std::string why = lanes_violation(s.integrator, to_string(c.model)); !why.empty())
        rd.fail(t->get("integrator"), k + ".integrator", why);
      auto any = [](double) { return true; };
      sec.number("rtol", s.tol.rtol, any, "");
      sec.number("atol", s.tol.atol, any, "");
      sec.number("h_max", s.tol.h_max, any, "");
      s.tol.max_steps = sec.integer("max_steps", s.tol.max_steps, 1, 1000000000000L);
    }
    rd.checked(t, k, [&] { batch::check_tolerances(s.integrator, s.tol); });
  }

  // `parameter_set` (core/models/parameter_sets.hpp) gives the defaults [fixed] starts from; the
  // resolved config lists every value under [fixed], so it needs no parameter_set of its own.
  void parameters(const toml::node* set, const toml::table* fixed, const toml::table* params) {
    const auto table = c.table();
    const std::string set_name = set ? rd.string(*set, "parameter_set") : "";
    rd.checked(set, "parameter_set", [&] { c.base = models::set_defaults(table, model_name(), set_name, "parameter_set"); });
    if (fixed)
      for (auto&& [k, v] : *fixed) {
        const std::string key = "fixed." + std::string(k.str());
        const int i = find_param(table, k.str());
        if (i < 0) rd.fail(&v, key, "not a parameter of model " + model_name() + " (known: " + param_names(table) + ")");
        const double x = rd.number(v, key);
        rd.checked(&v, key, [&] { check_param(table[i], x, "value"); });
        c.base[i] = x;
      }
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
        f.dist = rd.choice(*t, "dist", key + ".dist", Dist::Uniform);
        const std::string d(to_string(f.dist));
        auto need = [&](const char* name, double& out) {
          const toml::node* n = t->get(name);
          if (!n) rd.fail(v, key + "." + name, "missing (a " + d + " distribution needs it)");
          out = rd.number(*n, key + "." + name);
        };
        if (f.dist == Dist::Uniform || f.dist == Dist::LogUniform) {
          rd.only(*t, key + ".", {"dist", "min", "max", "levels"});
          need("min", f.a);
          need("max", f.b);
          f.levels = static_cast<int>(rd.integer(*t, "levels", key + ".levels", 0, 1, 100000));
        } else if (f.dist == Dist::Normal) {
          rd.only(*t, key + ".", {"dist", "mean", "sd"});
          need("mean", f.a);
          need("sd", f.b);
          if (!(f.b > 0)) rd.fail(v, key + ".sd", significant(f.b) + " must be > 0");
        } else {
          rd.only(*t, key + ".", {"dist", "median", "sigma_log"});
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
      } else {
        c.age = rd.number(*a, k + ".age");
        if (!(c.age >= 0 && c.age <= 120)) rd.fail(a, k + ".age", significant(c.age) + " must be within 0-120 years");
      }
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
    } else {
      c.sex_female = sexes[0] == "F" ? 1.0 : 0.0;
    }
    if (model) {
      for (auto&& [name, v] : *model) rules.emplace_back(std::string(name.str()), rd.string(v, "covariate_model." + std::string(name.str())));
    } else {
      rules.emplace_back(kDefaultCovariateParam, kDefaultCovariateFormula);
      c.covariate_model_default = true;
    }
    std::string where = rd.source;
    if (model && model->source().begin.line > 0) where += ":" + std::to_string(model->source().begin.line);
    c.covariate_model = CovariateModel(c.table(), rules, where + ": covariate_model");
  }

  void design(const toml::table* t) {
    const std::string k = "design";
    if (!t) rd.fail(nullptr, k, "missing table [design] (type = \"grid\"|\"lhs\"|\"sobol\"|\"morris\")");
    const std::optional<DesignKind> kind = rd.optional_choice<DesignKind>(*t, "type", k + ".type");
    if (!kind) rd.fail(t, k + ".type", "missing (\"grid\", \"lhs\", \"sobol\" or \"morris\")");
    const std::string type(to_string(*kind));
    DesignSpec& d = c.design;
    d.seed = c.seed;
    d.kind = *kind;
    if (c.factors.empty()) rd.fail(t, k, "the study varies nothing: give [parameters] or varying [covariates]");
    switch (d.kind) {
      case DesignKind::Grid:
        rd.only(*t, k + ".", {"type", "levels"});
        d.levels = static_cast<int>(rd.integer(*t, "levels", k + ".levels", 3, 1, 100000));
        break;
      case DesignKind::Lhs:
        rd.only(*t, k + ".", {"type", "N"});
        d.n = rd.integer(*t, "N", k + ".N", 0, 1, 100000000);
        if (!d.n) rd.fail(t, k + ".N", "missing (number of samples)");
        break;
      case DesignKind::Saltelli:
        rd.only(*t, k + ".", {"type", "N", "bootstrap", "confidence"});
        d.n = rd.integer(*t, "N", k + ".N", 0, 2, 100000000);
        if (!d.n) rd.fail(t, k + ".N", "missing (base samples; the study runs N (P + 2) samples)");
        c.bootstrap = static_cast<int>(rd.integer(*t, "bootstrap", k + ".bootstrap", c.bootstrap, 0, 100000));
        rd.number(*t, "confidence", k + ".confidence", c.confidence, [](double v) { return v > 0 && v < 1; }, "must be within (0, 1)");
        break;
      case DesignKind::Morris:
        rd.only(*t, k + ".", {"type", "r", "levels"});
        d.r = rd.integer(*t, "r", k + ".r", 0, 2, 10000000);
        if (!d.r) rd.fail(t, k + ".r", "missing (number of trajectories)");
        d.levels = static_cast<int>(rd.integer(*t, "levels", k + ".levels", 4, 2, 1000));
        if (d.levels % 2) rd.fail(t->get("levels"), k + ".levels", std::to_string(d.levels) + " must be even (Morris' Delta = p / (2 (p - 1)))");
        break;
    }
    if (d.kind == DesignKind::Grid || d.kind == DesignKind::Morris)
      for (const Factor& f : c.factors)
        if (!f.bounded())
          rd.fail(t, k + ".type", "\"" + type + "\" needs bounded factors (uniform, log-uniform): " + f.name + " is " +
                                      std::string(to_string(f.dist)) + " (use lhs or sobol)");
  }

  // One [[outputs]] entry -> one or more columns.
  void output(const toml::table& t, std::size_t idx) {
    const std::string k = "outputs[" + std::to_string(idx) + "]";
    const std::optional<Request> request = rd.optional_choice<Request>(t, "kind", k + ".kind");
    if (!request) rd.fail(&t, k + ".kind", "missing (" + names_list<Request>() + ")");
    const Request req = *request;
    const std::string kind(to_string(req));
    const std::string name = rd.string(t, "name", k + ".name", "");
    const std::string site = rd.string(t, "site", k + ".site", "ao");
    if (window_request(req)) {
      if (req == Request::peak_sbp)
        rd.only(t, k + ".", {"kind", "name", "site", "window", "from_s", "to_s"});
      else
        rd.only(t, k + ".", {"kind", "name", "observable", "window", "from_s", "to_s"});
      OutputSpec o;
      if (req == Request::peak_sbp) {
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
      if (req == Request::peak_sbp) add(Kind::Max, name.empty() ? "peak_sbp_" + site + suffix : name);
      else if (req == Request::range) {
        const std::string base = name.empty() ? o.observable : name;
        add(Kind::Min, base + "_min" + (name.empty() ? suffix : ""));
        add(Kind::Max, base + "_max" + (name.empty() ? suffix : ""));
      } else {
        const Kind kk = req == Request::max ? Kind::Max : req == Request::min ? Kind::Min : Kind::Mean;
        add(kk, name.empty() ? o.observable + "_" + kind + suffix : name);
      }
    } else if (req != Request::recovery_time) {  // sbp, dbp, map
      rd.only(t, k + ".", {"kind", "name", "site", "at_s", "at"});
      observable(t.get("site"), k + ".site", "p_" + site);
      OutputSpec o;
      o.kind = req == Request::sbp ? Kind::Sbp : req == Request::dbp ? Kind::Dbp : Kind::Map;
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
  }
};

template <class O, std::size_t N>
void write_fields(std::ostream& res, const O& o, const OptionField<O> (&fields)[N]) {
  for (const auto& f : fields) res << f.key << " = " << shortest_float(o.*f.member) << "\n";
}

void write_protocol(std::ostream& res, const StudyConfig& c) {
  res << "\n[protocol]\n";
  if (c.model == ModelKind::OpenLoop) {
    res << "duration_s = " << shortest_float(c.t_end) << "\n";
    return;
  }
  if (const auto* o = std::get_if<data::RestOptions>(&c.protocol_options)) {
    res << "builtin = " << quoted(c.protocol) << "\n";
    write_fields(res, *o, kRestFields);
  } else if (const auto* o = std::get_if<Exercise>(&c.protocol_options)) {
    res << "builtin = " << quoted(c.protocol) << "\n";
    write_fields(res, *o, kExerciseFields);
  } else if (const auto* o = std::get_if<Bruce>(&c.protocol_options)) {
    res << "builtin = " << quoted(c.protocol) << "\nrest_s = " << shortest_float(o->rest_s) << "\nn_stages = " << o->n_stages << "\n";
    write_fields(res, *o, kBruceFields);
  } else {
    res << "file = " << quoted(c.protocol) << "\n";
    if (!c.phases.empty()) {  // a file protocol's phases are its stage_ends_s
      res << "stage_ends_s = [";
      for (std::size_t i = 0; i < c.phases.size(); ++i) res << (i ? ", " : "") << shortest_float(c.phases[i].t1);
      res << "]\n";
    }
    if (c.has_exercise) res << "exercise_s = [" << shortest_float(c.exercise_t0) << ", " << shortest_float(c.exercise_t1) << "]\n";
  }
  res << "end_s = " << shortest_float(c.t_end) << "\n";
}

void write_parameters(std::ostream& res, const StudyConfig& c) {
  const auto table = c.table();
  res << "\n[fixed]  # every parameter of the model before the design and the covariate model\n";
  for (std::size_t i = 0; i < table.size(); ++i) res << table[i].name << " = " << shortest_float(c.base[i]) << "  # " << table[i].unit << "\n";
  res << "\n[parameters]\n";
  for (std::size_t k = 0; k < c.factors.size(); ++k) {
    if (c.factor_param[k] < 0) continue;  // age, sex: [covariates]
    const Factor& f = c.factors[k];
    res << f.name << " = { dist = " << quoted(std::string(to_string(f.dist)));
    switch (f.dist) {
      case Dist::Uniform:
      case Dist::LogUniform:
        res << ", min = " << shortest_float(f.a) << ", max = " << shortest_float(f.b);
        if (f.levels) res << ", levels = " << f.levels;
        break;
      case Dist::Normal: res << ", mean = " << shortest_float(f.a) << ", sd = " << shortest_float(f.b); break;
      default: res << ", median = " << shortest_float(f.a) << ", sigma_log = " << shortest_float(f.b); break;
    }
    res << " }  # " << f.unit << "\n";
  }
}

void write_covariates(std::ostream& res, const StudyConfig& c) {
  if (!c.covariates) return;
  res << "\n[covariates]\n";
  const Factor* age = nullptr;
  const Factor* sex = nullptr;
  for (std::size_t k = 0; k < c.factors.size(); ++k) {
    if (c.factor_param[k] == kFactorAge) age = &c.factors[k];
    if (c.factor_param[k] == kFactorSex) sex = &c.factors[k];
  }
  if (age)
    res << "age = { min = " << shortest_float(age->a) << ", max = " << shortest_float(age->b)
        << (age->levels ? ", levels = " + std::to_string(age->levels) : "") << " }  # years\n";
  else
    res << "age = " << shortest_float(c.age) << "\n";
  if (sex)
    res << "sex = [" << quoted(sex->labels[0]) << ", " << quoted(sex->labels[1]) << "]\n";
  else
    res << "sex = " << quoted(c.sex_female == 1.0 ? "F" : "M") << "\n";
  const auto table = c.table();
  res << "\n[covariate_model]" << (c.covariate_model_default ? "  # docs/model.md default (Kardos 2001, Laitinen 1998)" : "") << "\n";
  for (const CovariateRule& r : c.covariate_model.rules()) res << table[r.param].name << " = " << quoted(r.formula.text()) << "\n";
}

void write_design(std::ostream& res, const StudyConfig& c) {
  const DesignSpec& d = c.design;
  res << "\n[design]\ntype = " << quoted(std::string(to_string(d.kind))) << "\n";
  switch (d.kind) {
    case DesignKind::Grid: res << "levels = " << d.levels << "\n"; break;
    case DesignKind::Lhs: res << "N = " << d.n << "\n"; break;
    case DesignKind::Saltelli:
      res << "N = " << d.n << "\nbootstrap = " << c.bootstrap << "\nconfidence = " << shortest_float(c.confidence) << "\n";
      break;
    case DesignKind::Morris: res << "r = " << d.r << "\nlevels = " << d.levels << "\n"; break;
  }
}

void write_outputs(std::ostream& res, const StudyConfig& c) {
  for (const OutputSpec& o : c.outputs) {
    res << "\n[[outputs]]\nname = " << quoted(o.name) << "\nkind = " << quoted(kOutputKinds[static_cast<int>(o.kind)]) << "\n";
    if (o.obs >= 0) res << "observable = " << quoted(o.observable) << "\nfrom_s = " << shortest_float(o.t0) << "\nto_s = " << shortest_float(o.t1) << "\n";
    else if (o.kind == Kind::RecoveryTime)
      res << "site = " << quoted(o.site) << "\ntolerance_mmHg = " << shortest_float(o.tol_mmHg) << "\nevery_s = " << shortest_float(o.every_s)
          << "  # exercise " << shortest_float(o.t0) << " to " << shortest_float(o.t1) << " s\n";
    else res << "site = " << quoted(o.site) << "\nat_s = " << shortest_float(o.t1) << "\n";
  }
}

}  // namespace

std::span<const ParamInfo> StudyConfig::table() const {
  return model == ModelKind::OpenLoop ? models::OpenLoop::params() : models::ClosedLoop::params();
}

StudyConfig read_study_config(const std::filesystem::path& path) {
  return parse_study_config(data::read_file_bytes(path), path.string(), path.parent_path());
}

StudyConfig parse_study_config(std::string_view text, const std::string& source, const std::filesystem::path& base_dir) {
  Builder b{Reader{source}, base_dir, {}, {}};
  const Reader& rd = b.rd;
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(source + ":" + std::to_string(e.source().begin.line) + ": " + std::string(e.description()));
  }
  rd.only(root, "", {"model", "valves", "seed", "output_dt_s", "protocol", "solver", "parameters", "fixed", "covariates",
                     "covariate_model", "design", "outputs", "parameter_set"});
  StudyConfig& c = b.c;
  c.source = source;
  c.model = rd.choice(root, "model", "model", c.model, {ModelKind::ClosedLoop, ModelKind::OpenLoop});
  if (root.get("valves") && c.model != ModelKind::OpenLoop) rd.fail(root.get("valves"), "valves", "applies to model open-loop only");
  c.valves = rd.choice(root, "valves", "valves", c.valves);
  c.seed = static_cast<std::uint64_t>(rd.integer(root, "seed", "seed", 1, 0, INT64_MAX));
  rd.number(root, "output_dt_s", "output_dt_s", c.output_dt_s, [](double v) { return v > 0 && v <= 1; }, "must be within (0, 1] s");
  b.protocol(rd.table(root, "protocol", "protocol"));
  if (const double points = c.t_end / c.output_dt_s; !(points <= limits::kMaxOutputPoints))
    rd.fail(root.get("output_dt_s"), "output_dt_s",
            shortest_float(c.output_dt_s) + " s gives " + significant(points, 3) + " output points over the protocol's " +
                significant(c.t_end) + " s, above the limit of " + significant(limits::kMaxOutputPoints) +
                " per sample (docs/limits.md); raise output_dt_s");
  b.solver(rd.table(root, "solver", "solver"));
  b.parameters(root.get("parameter_set"), rd.table(root, "fixed", "fixed"), rd.table(root, "parameters", "parameters"));
  b.covariates(rd.table(root, "covariates", "covariates"), rd.table(root, "covariate_model", "covariate_model"));
  b.design(rd.table(root, "design", "design"));
  b.outputs(root.get("outputs"));
  c.resolved = to_toml(c);
  return std::move(b.c);
}

std::string to_toml(const StudyConfig& c) {
  std::ostringstream res;
  res << "# cvsid study: resolved configuration\nmodel = " << quoted(std::string(to_string(c.model))) << "\n";
  if (c.model == ModelKind::OpenLoop) res << "valves = " << quoted(std::string(to_string(c.valves))) << "\n";
  res << "seed = " << c.seed << "\noutput_dt_s = " << shortest_float(c.output_dt_s) << "\n";
  write_protocol(res, c);
  res << "\n[solver]\nintegrator = " << quoted(std::string(to_string(c.solver.integrator))) << "\nrtol = " << shortest_float(c.solver.tol.rtol)
      << "\natol = " << shortest_float(c.solver.tol.atol) << "\nh_max = " << shortest_float(c.solver.tol.h_max)
      << "\nmax_steps = " << c.solver.tol.max_steps << "\n";
  write_parameters(res, c);
  write_covariates(res, c);
  write_design(res, c);
  write_outputs(res, c);
  return res.str();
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
