// `cvsid tune`: the grid (in parallel) and the NLopt COBYLA optimum (studies/tuning.hpp).
#include "studies/tuning.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <nlopt.hpp>

#include "base/error.hpp"
#include "core/models/controller.hpp"
#include "studies/tune_metrics.hpp"

namespace cvsid::studies {

using models::Controller;
using C = Controller;
using namespace tune;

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
  enum Sense { at_most, at_least };  // /tune's constraint_sense "<=", ">="
  auto add = [&](std::string name, Sense sense, double bound, double value) {
    const double tol = c.active_tol * std::max(std::abs(bound), 1e-12);
    const bool ok = sense == at_most ? value <= bound + tol : value >= bound - tol;
    out.feasible = out.feasible && ok;
    out.constraint_names.push_back(std::move(name)), out.constraint_sense.push_back(sense == at_most ? "<=" : ">=");
    out.constraint_bounds.push_back(bound), out.constraint_values.push_back(value);
    out.active.push_back(std::abs(value - bound) <= tol ? 1 : 0);
  };
  out.feasible = e.stable && e.status == SimStatus::Ok;
  for (const auto& k : c.constraints) add(k.metric, at_most, k.bound, e.metrics[k.index]);
  add("max_pole_real_per_s", at_most, -c.min_decay_rate_per_s, e.max_pole_real);
  for (const auto& f : c.free) {
    add(f.name + ":lower", at_least, f.lower, out.params[f.index]);
    add(f.name + ":upper", at_most, f.upper, out.params[f.index]);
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
               " evaluations, " + c.minimize + " = " + significant(res.optimum->objective, 17) +
               (res.optimum->feasible ? "" : " (constraints NOT met)"));
  }
  return res;
}

}  // namespace cvsid::studies
