#include "studies/tuning.hpp"

#include <algorithm>
#include <cmath>
#include <nlopt.hpp>
#include <sstream>
#include <toml++/toml.h>

#include "core/batch/solo.hpp"
#include "core/error.hpp"
#include "core/models/controller.hpp"
#include "data/bp_csv.hpp"
#include "data/csv.hpp"
#include "studies/toml_reader.hpp"

namespace cvsid::studies {

using models::Controller;
using C = Controller;

namespace {

constexpr const char* kMetrics[] = {"rms_error_mmHg", "max_error_mmHg", "steady_state_error",
                                    "overshoot_pct",  "peak_u_mmHg",    "settling_time_s"};
enum Metric { RMS, MAXERR, SSE, OVERSHOOT, PEAK_U, SETTLING, NQ };

std::string num(double v) { return significant(v, 17); }


// Config reader: TomlReader (studies/toml_reader.hpp) plus model C parameter look-ups.
struct Reader : TomlReader {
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

int metric_index(std::string_view name) {
  for (int q = 0; q < NQ; ++q)
    if (name == kMetrics[q]) return q;
  return -1;
}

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
                                       : "step_duration_s = " + num(c.step_duration_s) + "\n")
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
  const double span = c.reference.time_s.back() - c.reference.time_s.front();

  c.duration_s = span;
  if (const toml::table* s = rd.table(root, "simulation", "simulation")) {
    const TomlReader::Section sec = rd.section(*s, "simulation");
    sec.only({"integrator", "duration_s", "sample_every_s", "rtol", "atol", "atol_ml", "step_duration_s", "step_samples"});
    c.integrator = sec.choice("integrator", c.integrator, {Integrator::cvodes, Integrator::batch});
    auto pos = [](double v) { return v > 0; };
    sec.number("duration_s", c.duration_s, pos, "must be > 0 s");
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
        std::string scale = "linear";
        if (const toml::node* sc = t->get("scale")) scale = rd.string(*sc, key + ".scale");
        if (scale != "linear" && scale != "log") rd.fail(t->get("scale"), key + ".scale", "'" + scale + "' must be \"linear\" or \"log\"");
        if (scale == "log" && !(from > 0 && to > 0)) rd.fail(&v, key, "a log axis needs from > 0 and to > 0");
        for (int j = 0; j < n; ++j) {
          const double w = n == 1 ? 0.0 : static_cast<double>(j) / (n - 1);
          a.values.push_back(scale == "log" ? std::exp(std::log(from) + w * (std::log(to) - std::log(from)))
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
      if (!(f.lower < f.upper)) rd.fail(&v, key, "lower = " + num(f.lower) + " must be < upper = " + num(f.upper));
      if (const toml::node* sc = t->get("scale")) {
        const std::string s = rd.string(*sc, key + ".scale");
        if (s != "linear" && s != "log") rd.fail(sc, key + ".scale", "'" + s + "' must be \"linear\" or \"log\"");
        f.log_scale = s == "log";
      }
      if (f.log_scale && !(f.lower > 0)) rd.fail(&v, key + ".lower", "a log-scaled parameter needs lower > 0");
      f.start = f.log_scale ? std::sqrt(f.lower * f.upper) : 0.5 * (f.lower + f.upper);
      rd.number(*t, "start", key + ".start", f.start, [&](double s) { return s >= f.lower && s <= f.upper; },
                "must be within [lower, upper] = [" + num(f.lower) + ", " + num(f.upper) + "]");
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
  if (!(c.duration_s > 0))
    rd.fail(nullptr, "simulation.duration_s",
            "the reference " + c.reference_file + " has a single sample: give the simulated time (> 0 s)");
  if (c.sample_every_s > c.duration_s)
    rd.fail(nullptr, "simulation.sample_every_s", num(c.sample_every_s) + " must be <= duration_s = " + num(c.duration_s));
  c.resolved = resolved_toml(c);
  return c;
}

Evaluation evaluate(const TuneConfig& c, const std::vector<double>& p, bool traces) {
  Evaluation ev;
  ev.metrics.assign(NQ, std::numeric_limits<double>::quiet_NaN());
  ev.max_pole_real = C::max_pole_real(p.data());
  ev.stable = ev.max_pole_real < 0;
  if (!ev.stable) {
    ev.message = "closed loop unstable (largest pole real part " + num(ev.max_pole_real) + " 1/s): not simulated";
    return ev;
  }
  const CvodesOptions opt{c.tol};
  const batch::BatchOptions bopt{c.tol};
  auto run = [&](const PiecewiseLinear& ref, double t0, double t1, double dt, double p_ref0) {
    return c.integrator == Integrator::batch ? models::simulate_controller<batch::Solo<C>>(p, ref, t0, t1, dt, bopt, p_ref0)
                                   : models::simulate_controller(p, ref, t0, t1, dt, opt, p_ref0);
  };
  // Tracking of the reference, from the steady state of its first sample.
  const double t0 = c.reference.time_s.front();
  auto r = run(as_signal(c.reference), t0, t0 + c.duration_s, c.sample_every_s, std::numeric_limits<double>::quiet_NaN());
  if (!r.outcome.ok()) {
    ev.status = r.outcome.status;
    ev.message = "reference run: " + r.outcome.message;
    return ev;
  }
  const size_t nq = r.obs_names.size(), T = r.time.size();
  double sum2 = 0, emax = 0, umax = -std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < T; ++k) {
    const double psa = r.obs[k * nq + 0], u = r.obs[k * nq + 1], pref = r.obs[k * nq + 2];  // observable_names order
    sum2 += (psa - pref) * (psa - pref);
    emax = std::max(emax, std::abs(psa - pref));
    umax = std::max(umax, u);
    if (traces) ev.time_s.push_back(r.time[k]), ev.p_ref.push_back(pref), ev.p_sa.push_back(psa), ev.u.push_back(u);
  }
  ev.metrics[RMS] = std::sqrt(sum2 / T);
  ev.metrics[MAXERR] = emax;
  ev.metrics[PEAK_U] = umax;
  // Unit step of P_ref from rest; its end value is the steady state to e^-25 unless configured.
  const double Ts = std::isnan(c.step_duration_s) ? std::clamp(25.0 / -ev.max_pole_real, 1.0, 3600.0) : c.step_duration_s;
  auto s = run(PiecewiseLinear{{0.0}, {1.0}}, 0.0, Ts, Ts / c.step_samples, 0.0);
  if (!s.outcome.ok()) {
    ev.status = s.outcome.status;
    ev.message = "step run: " + s.outcome.message;
    return ev;
  }
  const size_t S = s.time.size();
  const double y_end = s.obs[(S - 1) * nq + 0];
  double ymax = -std::numeric_limits<double>::infinity();
  size_t last_out = S;  // last sample outside the 2% band (S: none)
  for (size_t k = 0; k < S; ++k) {
    const double y = s.obs[k * nq + 0];
    ymax = std::max(ymax, y);
    if (std::abs(y - y_end) > 0.02 * std::abs(y_end)) last_out = k;
  }
  ev.metrics[SSE] = 1.0 - y_end;  // unit step
  ev.metrics[OVERSHOOT] = 100.0 * std::max(0.0, ymax - y_end) / y_end;
  ev.metrics[SETTLING] = last_out == S ? 0.0 : s.time[std::min(last_out + 1, S - 1)];
  return ev;
}

namespace {

// The optimisation problem on z in [0, 1]^n. NLopt asks for the objective and each constraint
// at the same point in turn: the last evaluation is cached.
struct Problem {
  const TuneConfig* c;
  const std::function<void(const std::string&)>* progress;
  std::vector<double> last_z;
  Evaluation last;
  int evaluations = 0;

  std::vector<double> params_at(const std::vector<double>& z) const {
    std::vector<double> p = c->params;
    for (size_t i = 0; i < c->free.size(); ++i) {
      const FreeParam& f = c->free[i];
      const double w = std::clamp(z[i], 0.0, 1.0);
      p[f.index] = f.log_scale ? std::exp(std::log(f.lower) + w * (std::log(f.upper) - std::log(f.lower)))
                               : f.lower + w * (f.upper - f.lower);
    }
    return p;
  }
  const Evaluation& at(const std::vector<double>& z) {
    if (z != last_z) {
      last_z = z;
      try {
        last = evaluate(*c, params_at(z));
      } catch (const std::exception& e) {  // never let an exception unwind through NLopt's C code
        last = Evaluation{};
        last.metrics.assign(NQ, std::numeric_limits<double>::quiet_NaN());
        last.status = SimStatus::SolverError;
        last.message = e.what();
      }
      ++evaluations;
      if (*progress && evaluations % 10 == 0) (*progress)("optimize: " + std::to_string(evaluations) + " evaluations");
    }
    return last;
  }
  // A metric constraint in units of its bound; NaN metrics (unstable or failed point) count as
  // violated, more so the more unstable, so COBYLA is pushed back into the stable region.
  double metric_violation(int q, double bound) {
    const Evaluation& e = at(last_z);
    const double v = e.metrics[q];
    if (std::isnan(v)) return 1.0 + std::max(e.max_pole_real, 0.0);
    return (v - bound) / std::max(std::abs(bound), 1e-12);
  }
};

struct ConstraintData {
  Problem* pb;
  int q;          // metric index, or -1 for stability
  double bound;
};

double objective(const std::vector<double>& z, std::vector<double>&, void* d) {
  auto& pb = *static_cast<Problem*>(d);
  const Evaluation& e = pb.at(z);
  const auto& fr = pb.c->free;
  for (size_t i = 0; i < fr.size(); ++i)
    if (fr[i].name == pb.c->minimize) return pb.params_at(z)[fr[i].index];
  const double v = e.metrics[metric_index(pb.c->minimize)];
  return std::isnan(v) ? 1e6 * (1.0 + std::max(e.max_pole_real, 0.0)) : v;
}

double constraint(const std::vector<double>& z, std::vector<double>&, void* d) {
  auto& cd = *static_cast<ConstraintData*>(d);
  const Evaluation& e = cd.pb->at(z);
  if (cd.q < 0) return (e.max_pole_real + cd.pb->c->min_decay_rate_per_s) / std::max(cd.pb->c->min_decay_rate_per_s, 1.0);
  return cd.pb->metric_violation(cd.q, cd.bound);
}

std::string result_name(nlopt::result r) { return nlopt_result_to_string(static_cast<nlopt_result>(r)); }

TuneOptimum optimise(const TuneConfig& c, const std::function<void(const std::string&)>& progress) {
  const unsigned n = static_cast<unsigned>(c.free.size());
  Problem pb{&c, &progress, {}, {}, 0};
  std::vector<ConstraintData> cds;
  cds.reserve(c.constraints.size() + 1);
  for (const auto& k : c.constraints) cds.push_back({&pb, k.index, k.bound});
  cds.push_back({&pb, -1, 0.0});
  std::vector<double> z(n);
  for (unsigned i = 0; i < n; ++i) {
    const FreeParam& f = c.free[i];
    z[i] = f.log_scale ? std::log(f.start / f.lower) / std::log(f.upper / f.lower) : (f.start - f.lower) / (f.upper - f.lower);
  }
  TuneOptimum out;
  out.minimize = c.minimize;
  // The nlopt C++ API reports every failing call by an exception; none may escape as anything
  // but a result string (a batch never aborts on one optimisation).
  try {
    nlopt::opt o(nlopt::LN_COBYLA, n);
    o.set_lower_bounds(std::vector<double>(n, 0.0));
    o.set_upper_bounds(std::vector<double>(n, 1.0));
    o.set_min_objective(objective, &pb);
    for (auto& cd : cds) o.add_inequality_constraint(constraint, &cd, 1e-10);
    o.set_xtol_rel(c.xtol_rel);
    o.set_maxeval(c.max_evaluations);
    o.set_initial_step(std::vector<double>(n, 0.1));
    double f = 0;
    out.result = result_name(o.optimize(z, f));
  } catch (const nlopt::roundoff_limited&) {
    out.result = "ROUNDOFF_LIMITED";
  } catch (const nlopt::forced_stop&) {
    out.result = "FORCED_STOP";
  } catch (const std::exception& e) {
    out.result = std::string("FAILURE: ") + e.what();
  }
  out.evaluations = pb.evaluations;
  out.params = pb.params_at(z);
  for (const auto& f : c.free) out.param_names.push_back(f.name), out.param_values.push_back(out.params[f.index]);
  Evaluation e = evaluate(c, out.params, true);
  out.metrics = e.metrics;
  out.stable = e.stable;
  out.max_pole_real = e.max_pole_real;
  out.time_s = std::move(e.time_s), out.p_ref = std::move(e.p_ref), out.p_sa = std::move(e.p_sa), out.u = std::move(e.u);
  const int qm = metric_index(c.minimize);
  out.objective = qm >= 0 ? e.metrics[qm] : out.params[find_param(C::params(), c.minimize)];
  auto add = [&](std::string name, std::string sense, double bound, double value) {
    const double tol = c.active_tol * std::max(std::abs(bound), 1e-12);
    const bool ok = sense == "<=" ? value <= bound + tol : value >= bound - tol;
    out.feasible = out.feasible && ok;
    out.constraint_names.push_back(std::move(name)), out.constraint_sense.push_back(std::move(sense));
    out.constraint_bounds.push_back(bound), out.constraint_values.push_back(value);
    out.active.push_back(std::abs(value - bound) <= tol ? 1 : 0);
  };
  out.feasible = e.stable && e.status == SimStatus::Ok;
  for (const auto& k : c.constraints) add(k.metric, "<=", k.bound, e.metrics[k.index]);
  add("max_pole_real_per_s", "<=", -c.min_decay_rate_per_s, e.max_pole_real);
  for (const auto& f : c.free) {
    add(f.name + ":lower", ">=", f.lower, out.params[f.index]);
    add(f.name + ":upper", "<=", f.upper, out.params[f.index]);
  }
  return out;
}

}  // namespace

TuneResult run_tune(const TuneConfig& c, int threads, const std::function<void(const std::string&)>& progress) {
  TuneResult res;
  res.reference_file = c.reference_file;
  for (auto m : kMetrics) res.metric_names.push_back(m);
  const size_t P = c.grid.size();
  size_t M = P ? 1 : 0;
  for (const auto& a : c.grid) res.param_names.push_back(a.name), M *= a.values.size();
  res.grid.resize(M * P);
  res.metrics.assign(M * NQ, std::numeric_limits<double>::quiet_NaN());
  res.stable.assign(M, 0);
  res.status.assign(M, 0);
  res.max_pole_real.assign(M, 0.0);
  res.message.assign(M, "");
  for (size_t i = 0; i < M; ++i) {  // row-major: the last axis varies fastest
    size_t r = i;
    for (size_t j = P; j-- > 0;) {
      res.grid[i * P + j] = c.grid[j].values[r % c.grid[j].values.size()];
      r /= c.grid[j].values.size();
    }
  }
  long done = 0;
#pragma omp parallel for schedule(dynamic) num_threads(std::max(threads, 1))
  for (long i = 0; i < static_cast<long>(M); ++i) {
    std::vector<double> p = c.params;
    for (size_t j = 0; j < P; ++j) p[c.grid[j].index] = res.grid[i * P + j];
    Evaluation ev;
    try {
      ev = evaluate(c, p);
    } catch (const std::exception& e) {  // exceptions never cross the OpenMP region
      ev.metrics.assign(NQ, std::numeric_limits<double>::quiet_NaN());
      ev.status = SimStatus::SolverError;
      ev.message = e.what();
    }
    std::copy(ev.metrics.begin(), ev.metrics.end(), res.metrics.begin() + i * NQ);
    res.stable[i] = ev.stable ? 1 : 0;
    res.status[i] = static_cast<std::int64_t>(ev.status);
    res.max_pole_real[i] = ev.max_pole_real;
    res.message[i] = ev.message;
#pragma omp critical(cvsid_tune_progress)
    {
      ++done;
      if (progress && (done % 10 == 0 || done == static_cast<long>(M)))
        progress("grid: " + std::to_string(done) + "/" + std::to_string(M) + " points");
    }
  }
  if (c.optimize) {
    res.optimum = optimise(c, progress);
    if (progress)
      progress("optimize: " + res.optimum->result + " after " + std::to_string(res.optimum->evaluations) +
               " evaluations, " + c.minimize + " = " + num(res.optimum->objective) +
               (res.optimum->feasible ? "" : " (constraints NOT met)"));
  }
  return res;
}

}  // namespace cvsid::studies
