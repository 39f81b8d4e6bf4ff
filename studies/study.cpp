// Per-sample simulation and outputs of a study, and its analysis (studies/study.hpp).
#include "studies/study.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>

#include "core/batch/run_batch.hpp"
#include "base/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"

namespace cvsid::studies {

namespace {

using Kind = OutputSpec::Kind;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Max / min / trapezoid mean of observables over windows [t0, t1], evaluated once per time on
// the union of the grid k * dt and the windows' end points; max / min also see every step's end
// point inside a window (narrow extrema, as core/readings.hpp's BeatReadings does).
template <class M>
class WindowStats final : public Observer {
 public:
  struct Window {
    int obs;
    double t0, t1;
    double max = -INFINITY, min = INFINITY, integral = 0, t_prev = NAN, f_prev = NAN;
  };
  WindowStats(const M& model, std::span<const double> p, const InputSignals* in, std::vector<Window> w, double dt)
      : model_(model), p_(p), in_(in), w_(std::move(w)), dt_(dt), obs_(M::observable_names().size()) {
    for (const Window& x : w_) ends_.push_back(x.t0), ends_.push_back(x.t1);
    std::sort(ends_.begin(), ends_.end());
    t_last_ = ends_.empty() ? -INFINITY : ends_.back();
  }
  bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) override {
    for (double t = next_time(); t <= t_hi && t <= t_last_; t = advance()) eval(std::max(t, t_lo), t_seg, dense, true);
    const bool inside = std::any_of(w_.begin(), w_.end(), [&](const Window& x) { return t_hi > x.t0 && t_hi < x.t1; });
    if (inside) eval(t_hi, t_seg, dense, false);
    return true;
  }
  double value(std::size_t i, Kind k) const {
    const Window& x = w_[i];
    if (k == Kind::Max) return std::isfinite(x.max) ? x.max : kNaN;
    if (k == Kind::Min) return std::isfinite(x.min) ? x.min : kNaN;
    return x.t_prev >= x.t1 ? x.integral / (x.t1 - x.t0) : kNaN;  // mean only once complete
  }

 private:
  double next_time() const {
    const double g = static_cast<double>(k_) * dt_;
    return e_ < ends_.size() ? std::min(g, ends_[e_]) : g;
  }
  double advance() {
    const double t = next_time();
    while (static_cast<double>(k_) * dt_ <= t) ++k_;
    while (e_ < ends_.size() && ends_[e_] <= t) ++e_;
    return next_time();
  }
  // grid: a point of the evaluation grid (enters the mean); else a step end (max/min only).
  void eval(double t, double t_seg, const DenseView& dense, bool grid) {
    bool any = false;
    for (const Window& x : w_) any |= t >= x.t0 && t <= x.t1;
    if (!any) return;
    std::array<double, M::NX> xs{};
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    dense.state(t, xs.data());
    if constexpr (M::NU > 0) in_->eval(t, u.data());
    model_.template observables<double, double>(t, t_seg, xs.data(), p_.data(), u.data(), obs_.data());
    for (Window& x : w_) {
      if (!(t >= x.t0 && t <= x.t1)) continue;
      const double f = obs_[x.obs];
      x.max = std::max(x.max, f);
      x.min = std::min(x.min, f);
      if (!grid) continue;
      if (x.t_prev == x.t_prev) x.integral += 0.5 * (f + x.f_prev) * (t - x.t_prev);
      x.t_prev = t, x.f_prev = f;
    }
  }

  const M& model_;
  std::span<const double> p_;
  const InputSignals* in_;
  std::vector<Window> w_;
  std::vector<double> ends_;
  double dt_, t_last_;
  long k_ = 0;
  std::size_t e_ = 0;
  std::vector<double> obs_;
};

// The observers of one sample and the reduction of their results to the output row.
template <class M>
struct SampleRun {
  std::vector<double> p;
  std::unique_ptr<WindowStats<M>> windows;
  std::unique_ptr<BeatReadings<M>> readings;
  std::vector<Observer*> observers;
  std::vector<std::size_t> window_of;  // output -> window index (window kinds)
};

// Reading times and sites every sample needs (the union over all outputs).
struct ReadingPlan {
  std::vector<double> times;
  std::vector<std::string> sites;
  std::size_t time_index(double t) const {
    return static_cast<std::size_t>(std::lower_bound(times.begin(), times.end(), t) - times.begin());
  }
  std::size_t site_index(const std::string& s) const {
    return static_cast<std::size_t>(std::find(sites.begin(), sites.end(), s) - sites.begin());
  }
};

ReadingPlan reading_plan(const StudyConfig& c) {
  ReadingPlan r;
  for (const OutputSpec& o : c.outputs) {
    if (o.kind == Kind::Sbp || o.kind == Kind::Dbp || o.kind == Kind::Map) {
      r.times.push_back(o.t1);
    } else if (o.kind == Kind::RecoveryTime) {
      r.times.push_back(o.t0);
      for (long j = 0;; ++j) {
        const double t = o.t1 + static_cast<double>(j) * o.every_s;
        if (t > c.t_end) break;
        r.times.push_back(t);
      }
    } else {
      continue;
    }
    if (std::find(r.sites.begin(), r.sites.end(), o.site) == r.sites.end()) r.sites.push_back(o.site);
  }
  std::sort(r.times.begin(), r.times.end());
  r.times.erase(std::unique(r.times.begin(), r.times.end()), r.times.end());
  return r;
}

template <class M>
void output_row(const StudyConfig& c, const ReadingPlan& plan, const SampleRun<M>& s, double* out) {
  for (std::size_t q = 0; q < c.outputs.size(); ++q) {
    const OutputSpec& o = c.outputs[q];
    if (o.obs >= 0) {
      out[q] = s.windows->value(s.window_of[q], o.kind);
      continue;
    }
    const ReadingSeries& r = s.readings->series()[plan.site_index(o.site)];
    if (o.kind == Kind::RecoveryTime) {
      const double ref = r.map[plan.time_index(o.t0)];
      out[q] = kNaN;
      for (std::size_t k = plan.time_index(o.t1); k < plan.times.size() && std::isfinite(ref); ++k)
        if (std::abs(r.map[k] - ref) <= o.tol_mmHg) {
          out[q] = plan.times[k] - o.t1;
          break;
        }
      continue;
    }
    const std::size_t k = plan.time_index(o.t1);
    out[q] = o.kind == Kind::Sbp ? r.sbp[k] : o.kind == Kind::Dbp ? r.dbp[k] : r.map[k];
  }
}

template <class M>
void evaluate_model(const M& model, const StudyConfig& c, const Design& d, std::span<const std::size_t> rows,
                    int threads, std::span<double> outputs, std::span<RowStatus> status) {
  const std::size_t Q = c.outputs.size(), n = rows.size();
  InputSignals sig;
  if constexpr (M::NU > 0)
    sig.channels = {PiecewiseLinear{c.inputs.time_s, c.inputs.hr_bpm}, PiecewiseLinear{c.inputs.time_s, c.inputs.workload}};
  const InputSignals* in = M::NU > 0 ? &sig : nullptr;
  const ReadingPlan plan = reading_plan(c);
  std::vector<SampleRun<M>> runs(n);
  std::vector<batch::BatchJob> jobs;
  std::vector<std::size_t> job_of;  // job -> k
  for (std::size_t k = 0; k < n; ++k) {
    SampleParams sp = sample_params(c, d, rows[k]);
    std::fill_n(&outputs[k * Q], Q, kNaN);
    if (!sp.invalid.empty()) {
      status[k] = RowStatus::Invalid;
      continue;
    }
    SampleRun<M>& s = runs[k];
    s.p = std::move(sp.p);
    std::vector<typename WindowStats<M>::Window> w;
    s.window_of.assign(Q, 0);
    for (std::size_t q = 0; q < Q; ++q)
      if (c.outputs[q].obs >= 0) {
        s.window_of[q] = w.size();
        w.push_back({c.outputs[q].obs, c.outputs[q].t0, c.outputs[q].t1});
      }
    if (!w.empty()) {
      s.windows = std::make_unique<WindowStats<M>>(model, s.p, in, std::move(w), c.output_dt_s);
      s.observers.push_back(s.windows.get());
    }
    if (!plan.times.empty()) {
      s.readings = std::make_unique<BeatReadings<M>>(model, s.p, in, plan.times, plan.sites, 0.0);
      s.observers.push_back(s.readings.get());
    }
    batch::BatchJob j;
    j.params = s.p;
    j.inputs = in;
    j.t0 = 0;
    j.t_end = c.t_end;
    j.observers = s.observers;
    j.pack_key = rows[k] / sample_unit(c);
    jobs.push_back(j);
    job_of.push_back(k);
  }
  const std::vector<SimOutcome> res = batch::run_jobs(model, std::span<const batch::BatchJob>(jobs), c.solver.integrator, c.solver.tol, threads);
  for (std::size_t j = 0; j < jobs.size(); ++j) {
    const std::size_t k = job_of[j];
    status[k] = row_status(res[j].status);
    if (res[j].ok()) output_row(c, plan, runs[k], &outputs[k * Q]);
  }
}

}  // namespace

SampleParams sample_params(const StudyConfig& c, const Design& d, std::size_t row) {
  SampleParams s;
  s.p = c.base;
  s.age = c.age;
  s.sex_female = c.sex_female;
  for (std::size_t j = 0; j < c.factors.size(); ++j) {
    const double x = d.values[row * d.P + j];
    const int where = c.factor_param[j];
    if (where == kFactorAge) s.age = x;
    else if (where == kFactorSex) s.sex_female = x;
    else s.p[static_cast<std::size_t>(where)] = x;
  }
  c.covariate_model.apply(s.age, s.sex_female, s.p);
  const auto table = c.table();
  for (std::size_t i = 0; i < table.size() && s.invalid.empty(); ++i) {
    try {
      check_param(table[i], s.p[i], "sample " + std::to_string(row));
    } catch (const InputError& e) {
      s.invalid = e.what();
    }
  }
  if (s.invalid.empty()) try {
      check_relations(table, s.p, "sample " + std::to_string(row));
    } catch (const InputError& e) {
      s.invalid = e.what();
    }
  return s;
}

std::size_t sample_unit(const StudyConfig& c) {
  return c.solver.integrator == Integrator::lanes ? batch::lanes_pack_width<models::ClosedLoop>() : 1;
}

std::size_t batch_end(const StudyConfig& c, std::span<const std::size_t> pending, std::size_t b, std::size_t B) {
  const std::size_t unit = sample_unit(c);
  std::size_t e = std::min(b + std::max<std::size_t>(B, 1), pending.size());
  while (e < pending.size() && pending[e] / unit == pending[e - 1] / unit) ++e;
  return e;
}

std::size_t default_batch_size(const StudyConfig& c, int threads, std::size_t pending) {
  const std::size_t lanes = c.solver.integrator == Integrator::cvodes  ? 1
                            : c.solver.integrator == Integrator::lanes ? sample_unit(c)
                                                                       : batch::RosenbrockBatch<models::ClosedLoop>::L;
  const std::size_t busy = lanes * static_cast<std::size_t>(std::max(threads, 1));
  return std::clamp((pending + 9) / 10, busy, 16 * busy);
}

void evaluate_samples(const StudyConfig& c, const Design& d, std::span<const std::size_t> rows, int threads,
                      std::span<double> outputs, std::span<RowStatus> status) {
  // Buffer sizes are the caller's, not the user's: std::invalid_argument (a programming error).
  if (outputs.size() < rows.size() * c.outputs.size() || status.size() < rows.size())
    throw std::invalid_argument("evaluate_samples: outputs/status too small");
  if (c.model == ModelKind::OpenLoop) {
    models::OpenLoop m;
    m.valves = c.valves;
    evaluate_model(m, c, d, rows, threads, outputs, status);
  } else {
    evaluate_model(models::ClosedLoop{}, c, d, rows, threads, outputs, status);
  }
}

Analysis analyze(const StudyConfig& c, const Design& d, std::span<const double> outputs) {
  const std::size_t Q = c.outputs.size();
  if (outputs.size() != d.M * Q) throw std::invalid_argument("analyze: outputs must be (M, Q)");
  Analysis a;
  if (d.kind == DesignKind::Saltelli)
    a.sobol = sobol_indices(outputs, static_cast<std::size_t>(d.N), d.P, Q, c.bootstrap, c.confidence, c.seed);
  if (d.kind == DesignKind::Morris) a.morris = morris_indices(d.unit, d.values, outputs, static_cast<std::size_t>(d.r), d.P, Q);
  if (c.covariates) {
    const auto table = c.table();
    for (const CovariateRule& r : c.covariate_model.rules()) a.covariate_params.emplace_back(table[r.param].name);
    a.covariate_values.assign(a.covariate_params.size(), {});
    for (std::size_t i = 0; i < d.M; ++i) {
      const SampleParams s = sample_params(c, d, i);
      a.age.push_back(s.age);
      a.sex.push_back(s.sex_female != 0 ? "F" : "M");
      for (std::size_t k = 0; k < a.covariate_params.size(); ++k)
        a.covariate_values[k].push_back(s.p[static_cast<std::size_t>(c.covariate_model.rules()[k].param)]);
    }
  }
  return a;
}

}  // namespace cvsid::studies
