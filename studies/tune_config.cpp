// `cvsid tune`: reading the configuration (studies/tuning.hpp documents the keys) and the
// reference, and writing the resolved configuration back.
#include "studies/tuning.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <toml++/toml.h>

#include "base/error.hpp"
#include "base/limits.hpp"
#include "core/models/controller.hpp"
#include "data/bp_csv.hpp"
#include "data/csv.hpp"
#include "base/toml_reader.hpp"
#include "studies/tune_metrics.hpp"

namespace cvsid::studies {
// A [grid] axis' or a free parameter's scale.
enum class Scale { linear, log };
}  // namespace cvsid::studies

template <>
struct cvsid::Names<cvsid::studies::Scale> {
  static constexpr std::array<std::pair<studies::Scale, std::string_view>, 2> all{
      {{studies::Scale::linear, "linear"}, {studies::Scale::log, "log"}}};
};

namespace cvsid::studies {

using models::Controller;
using C = Controller;
using namespace tune;

namespace {

// Config reader: TomlReader (base/toml_reader.hpp) plus model C parameter look-ups.
struct Reader : TomlReader {
  // The scale `sc` names (linear when absent).
  Scale scale(const toml::node* sc, const std::string& key) const {
    if (!sc) return Scale::linear;
    const std::string s = string(*sc, key);
    const std::optional<Scale> v = from_string<Scale>(s);
    if (!v) fail(sc, key, "'" + s + "' must be \"linear\" or \"log\"");
    return *v;
  }
  int param(const toml::node& n, std::string_view name, const std::string& key) const {
    const int i = find_param(C::params(), name);
    if (i < 0) fail(&n, key, "not a model C parameter (known: " + param_names(C::params()) + ")");
    return i;
  }
  void check_value(const toml::node& n, int i, double v, const std::string& key) const {
    try {
      check_param(C::params()[i], v, key);
    } catch (const InputError& e) {
      std::string where = source;
      if (n.source().begin.line > 0) where += ":" + std::to_string(n.source().begin.line);
      throw InputError(where + ": " + e.what());
    }
  }
};

std::string metric_list() {
  std::string s;
  for (auto m : kMetrics) s += (s.empty() ? "" : ", ") + std::string(m);
  return s;
}

std::string quoted(const std::string& s) { return toml_quoted(s); }

std::string resolved_toml(const TuneConfig& c) {
  std::ostringstream os;
  os.precision(17);
  os << "[reference]\nfile = " << quoted(c.reference_file) << "\n\n[simulation]\nduration_s = " << c.duration_s
     << "\nsample_every_s = " << c.sample_every_s << "\nintegrator = " << quoted(std::string(to_string(c.integrator))) << "\nrtol = " << c.tol.rtol << "\natol = " << c.tol.atol << "\n"
     << (std::isnan(c.step_duration_s) ? "# step_duration_s: automatic (25 time constants of the slowest pole)\n"
                                       : "step_duration_s = " + significant(c.step_duration_s, 17) + "\n")
     << "step_samples = " << c.step_samples << "\n\n[params]\n";
  for (int i = 0; i < C::NP; ++i) os << C::params()[i].name << " = " << c.params[i] << "  # " << C::params()[i].unit << "\n";
  if (!c.grid.empty()) {
    os << "\n[grid]\n";
    for (const auto& a : c.grid) {
      os << a.name << " = [";
      for (size_t k = 0; k < a.values.size(); ++k) os << (k ? ", " : "") << a.values[k];
      os << "]\n";
    }
  }
  if (c.optimize) {
    os << "\n[optimize]\nminimize = " << quoted(c.minimize) << "\nxtol_rel = " << c.xtol_rel
       << "\nmax_evaluations = " << c.max_evaluations << "\nactive_tol = " << c.active_tol
       << "\nmin_decay_rate_per_s = " << c.min_decay_rate_per_s << "\n\n[optimize.free]\n";
    for (const auto& f : c.free)
      os << f.name << " = { lower = " << f.lower << ", upper = " << f.upper << ", start = " << f.start
         << ", scale = \"" << (f.log_scale ? "log" : "linear") << "\" }\n";
    os << "\n[optimize.constraints]\n";
    for (const auto& k : c.constraints) os << k.metric << " = " << k.bound << "\n";
  }
  return os.str();
}

}  // namespace

std::span<const char* const> metric_names() { return kMetrics; }

double reference_end(const data::PrefSeries& ref, double duration_s, const std::string& option) {
  const double t0 = ref.time_s.front(), span = ref.time_s.back() - t0;
  if (!(duration_s > 0)) {
    if (!(span > 0)) throw InputError(ref.source + ": a single reference sample (a constant set-point): give " + option);
    return ref.time_s.back();
  }
  if (span > 0 && duration_s > span * (1 + 1e-12))
    throw InputError(option + "=" + shortest(duration_s) + ": beyond the end of the reference (" + ref.source + " spans " +
                     shortest(span) + " s from its first sample; only a one-sample reference is held as a constant)");
  return t0 + duration_s;
}

data::PrefSeries read_reference(const std::filesystem::path& path) {
  // One read; the header decides which of the two data/ readers validates the file.
  const std::string text = data::read_file_bytes(path);
  const data::CsvTable t = data::parse_csv(text, path.string());
  const auto& h = t.header();
  auto has = [&](const char* c) { return std::find(h.begin(), h.end(), c) != h.end(); };
  if (has("p_ref_mmHg")) return data::parse_pref(text, path.string());
  if (has("sbp_mmHg") || has("dbp_mmHg"))
    return data::pref_from_readings(data::parse_bp_readings(text, path.string()), "map_mmHg");
  data::fail_at(path.string(), t.header_line(),
                "a reference needs the columns time_s,p_ref_mmHg or time_s,sbp_mmHg,dbp_mmHg (P_ref = MAP)");
}

TuneConfig read_tune_config(const std::filesystem::path& path) {
  return parse_tune_config(data::read_file_bytes(path), path.string(), path.parent_path());
}

TuneConfig parse_tune_config(std::string_view text, const std::string& source, const std::filesystem::path& base_dir) {
  Reader rd{source};
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(source + ":" + std::to_string(e.source().begin.line) + ": " + std::string(e.description()));
  }
  rd.only(root, "", {"reference", "simulation", "params", "grid", "optimize"});
  TuneConfig c;
  c.source = source;
  c.params = default_params(C::params());

  const toml::table* ref = rd.table(root, "reference", "reference");
  if (!ref) rd.fail(nullptr, "reference", "missing table [reference] with file = \"REF.csv\"");
  rd.only(*ref, "reference.", {"file"});
  const toml::node* file = ref->get("file");
  if (!file) rd.fail(nullptr, "reference.file", "missing (the reference pressure CSV, relative to the config)");
  std::filesystem::path rp = rd.string(*file, "reference.file");
  if (rp.is_relative()) rp = base_dir / rp;
  c.reference_file = rp.lexically_normal().string();
  c.reference = read_reference(c.reference_file);

  double duration_s = 0;  // not given: the reference's span (reference_end)
  if (const toml::table* s = rd.table(root, "simulation", "simulation")) {
    const TomlReader::Section sec = rd.section(*s, "simulation");
    sec.only({"integrator", "duration_s", "sample_every_s", "rtol", "atol", "atol_ml", "step_duration_s", "step_samples"});
    c.integrator = sec.choice("integrator", c.integrator, {Integrator::cvodes, Integrator::batch});
    auto pos = [](double v) { return v > 0; };
    sec.number("duration_s", duration_s, pos, "must be > 0 s");
    sec.number("sample_every_s", c.sample_every_s, pos, "must be > 0 s");
    sec.number("rtol", c.tol.rtol, [](double v) { return v > 0 && v <= 0.1; }, "must be within (0, 0.1]");
    rd.number(*s, sec.renamed("atol", "atol_ml"), sec.key("atol"), c.tol.atol, pos, "must be > 0 ml");
    sec.number("step_duration_s", c.step_duration_s, pos, "must be > 0 s");
    c.step_samples = sec.integer("step_samples", c.step_samples, 10, 10000000);
  }

  if (const toml::table* ps = rd.table(root, "params", "params"))
    for (auto&& [k, v] : *ps) {
      const std::string key = "params." + std::string(k.str());
      const int i = rd.param(v, k.str(), key);
      const double x = rd.number(v, key);
      rd.check_value(v, i, x, key);
      c.params[i] = x;
    }

  if (const toml::table* gs = rd.table(root, "grid", "grid")) {
    double points = 1;
    for (auto&& [k, v] : *gs) {
      const std::string key = "grid." + std::string(k.str());
      GridAxis a{std::string(k.str()), rd.param(v, k.str(), key), {}};
      if (const toml::array* arr = v.as_array()) {
        if (arr->empty()) rd.fail(&v, key, "must hold at least one value");
        for (const toml::node& e : *arr) a.values.push_back(rd.number(e, key));
      } else if (const toml::table* t = v.as_table()) {
        rd.only(*t, key + ".", {"from", "to", "count", "scale"});
        for (const char* need : {"from", "to", "count"})
          if (!t->get(need)) rd.fail(&v, key + "." + need, "missing (an axis table needs from, to, count)");
        double from = 0, to = 0;
        rd.number(*t, "from", key + ".from", from, [](double) { return true; }, "");
        rd.number(*t, "to", key + ".to", to, [](double) { return true; }, "");
        const int n = rd.integer(*t, "count", key + ".count", 0, 1, 1000000);
        const bool log = rd.scale(t->get("scale"), key + ".scale") == Scale::log;
        if (log && !(from > 0 && to > 0)) rd.fail(&v, key, "a log axis needs from > 0 and to > 0");
        for (int j = 0; j < n; ++j) {
          const double w = n == 1 ? 0.0 : static_cast<double>(j) / (n - 1);
          a.values.push_back(log ? std::exp(std::log(from) + w * (std::log(to) - std::log(from)))
                                            : from + w * (to - from));
        }
        if (n > 1) a.values.back() = to;  // exact end point
      } else {
        rd.fail(&v, key, "must be an array of values or a table {from, to, count, scale}");
      }
      for (double x : a.values) rd.check_value(v, a.index, x, key);
      points *= static_cast<double>(a.values.size());
      if (points > 1e6) rd.fail(&v, key, "the grid would have more than 1e6 points");
      c.grid.push_back(std::move(a));
    }
    std::sort(c.grid.begin(), c.grid.end(), [](const GridAxis& x, const GridAxis& y) { return x.index < y.index; });
  }

  if (const toml::table* o = rd.table(root, "optimize", "optimize")) {
    c.optimize = true;
    rd.only(*o, "optimize.", {"minimize", "xtol_rel", "max_evaluations", "active_tol", "min_decay_rate_per_s", "free",
                              "constraints"});
    rd.number(*o, "xtol_rel", "optimize.xtol_rel", c.xtol_rel, [](double v) { return v > 0 && v < 1; }, "must be within (0, 1)");
    rd.number(*o, "active_tol", "optimize.active_tol", c.active_tol, [](double v) { return v > 0 && v < 1; }, "must be within (0, 1)");
    rd.number(*o, "min_decay_rate_per_s", "optimize.min_decay_rate_per_s", c.min_decay_rate_per_s,
              [](double v) { return v >= 0; }, "must be >= 0 (1/s)");
    c.max_evaluations = rd.integer(*o, "max_evaluations", "optimize.max_evaluations", c.max_evaluations, 1, 1000000);
    const toml::table* fr = rd.table(*o, "free", "optimize.free");
    if (!fr || fr->empty()) rd.fail(o->get("free"), "optimize.free", "missing: name the free parameters, e.g. alpha = {lower = 1, upper = 90}");
    for (auto&& [k, v] : *fr) {
      const std::string key = "optimize.free." + std::string(k.str());
      FreeParam f{std::string(k.str()), rd.param(v, k.str(), key), 0, 0, 0, false};
      const toml::table* t = v.as_table();
      if (!t) rd.fail(&v, key, "must be a table {lower, upper, start, scale}");
      rd.only(*t, key + ".", {"lower", "upper", "start", "scale"});
      for (const char* need : {"lower", "upper"})
        if (!t->get(need)) rd.fail(&v, key + "." + need, "missing");
      rd.number(*t, "lower", key + ".lower", f.lower, [](double) { return true; }, "");
      rd.number(*t, "upper", key + ".upper", f.upper, [](double) { return true; }, "");
      rd.check_value(v, f.index, f.lower, key + ".lower");
      rd.check_value(v, f.index, f.upper, key + ".upper");
      if (!(f.lower < f.upper)) rd.fail(&v, key, "lower = " + significant(f.lower, 17) + " must be < upper = " + significant(f.upper, 17));
      f.log_scale = rd.scale(t->get("scale"), key + ".scale") == Scale::log;
      if (f.log_scale && !(f.lower > 0)) rd.fail(&v, key + ".lower", "a log-scaled parameter needs lower > 0");
      f.start = f.log_scale ? std::sqrt(f.lower * f.upper) : 0.5 * (f.lower + f.upper);
      rd.number(*t, "start", key + ".start", f.start, [&](double s) { return s >= f.lower && s <= f.upper; },
                "must be within [lower, upper] = [" + significant(f.lower, 17) + ", " + significant(f.upper, 17) + "]");
      c.free.push_back(f);
    }
    if (const toml::table* cs = rd.table(*o, "constraints", "optimize.constraints"))
      for (auto&& [k, v] : *cs) {
        const std::string key = "optimize.constraints." + std::string(k.str());
        const int q = metric_index(k.str());
        if (q < 0) rd.fail(&v, key, "not a metric (known: " + metric_list() + ")");
        c.constraints.push_back({std::string(k.str()), q, rd.number(v, key)});
      }
    c.minimize = "alpha";
    if (const toml::node* m = o->get("minimize")) c.minimize = rd.string(*m, "optimize.minimize");
    const bool is_free = std::any_of(c.free.begin(), c.free.end(), [&](const FreeParam& f) { return f.name == c.minimize; });
    if (!is_free && metric_index(c.minimize) < 0)
      rd.fail(o->get("minimize"), "optimize.minimize",
              "'" + c.minimize + "' is neither a free parameter nor a metric (" + metric_list() + ")");
  }
  if (c.grid.empty() && !c.optimize) rd.fail(nullptr, "grid", "nothing to do: give a [grid] and/or an [optimize] table");
  // Cross-checks last, so that a bad key is reported as such first.
  rd.checked(root.get("simulation"), "simulation.duration_s",
             [&] {
               const double end = reference_end(c.reference, duration_s, "duration_s");
               c.duration_s = duration_s > 0 ? duration_s : end - c.reference.time_s.front();
             });
  if (c.sample_every_s > c.duration_s)
    rd.fail(nullptr, "simulation.sample_every_s", significant(c.sample_every_s, 17) + " must be <= duration_s = " + significant(c.duration_s, 17));
  {  // every evaluation samples its run on this grid (the optimum keeps 4 traces): the result-size rule
    const double samples = c.duration_s / c.sample_every_s + 1;
    limits::check_bytes(8.0 * 4.0 * samples, limits::kDefaultMaxOutputGB * 1e9,
                        rd.source + ": simulation.sample_every_s = " + significant(c.sample_every_s),
                        limits::count_text(samples) + " samples of 4 traces", "the result limit",
                        "raise sample_every_s");
  }
  c.resolved = resolved_toml(c);
  return c;
}

}  // namespace cvsid::studies
