#include "fitting/problem.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>

#include "core/batch/envelope.hpp"
#include "core/batch/group_rodas.hpp"
#include "core/dual.hpp"
#include "base/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/readings.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Fitted readings are the exact extrema of the dense output (core/readings.hpp, Extrema::Exact):
// smooth in the parameters, with the derivatives of the true extremum. On the 1 ms grid the
// max/min hop between grid points as the parameters change, and where the pressure turns
// sharply (just after the aortic valve opens) the grid points' sensitivities differ by tens of
// percent, so grid readings' derivatives depend on which point wins.
constexpr auto kExtrema = BeatReadings<models::ClosedLoop>::Extrema::Exact;

// The problem's CVODES options with a run's settings applied.
CvodesOptions settings(CvodesOptions co, const RunSettings& run) {
  co.sens_error_control = run.sens_error_control;
  co.rtol *= run.tol_scale;
  co.atol *= run.tol_scale;
  return co;
}

// Model D (or any model with beat-wise readings): BeatReadings at one site.
template <class M>
class BeatProblem final : public Problem {
 public:
  BeatProblem(InputSignals in, double t0, Readings r, std::string site, CvodesOptions opt)
      : in_(std::move(in)), t0_(t0), site_(std::move(site)), opt_(opt) {
    data_ = std::move(r);
    if (data_.time_s.empty()) throw InputError("no readings to fit");
    if (data_.time_s.front() <= t0_) throw InputError("readings must start after the first input sample");
  }
  std::span<const ParamInfo> params() const override { return M::params(); }
  std::string model_name() const override { return std::string(M::name); }
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out,
                      const RunSettings& run) const override {
    M model;
    const CvodesOptions co = settings(opt_, run);
    Cvodes<M> cv(model, p, &in_, co);
    if (!sens.empty()) cv.enable_sensitivities(sens);
    BeatReadings<M> br(model, p, &in_, data_.time_s, {site_}, t0_, 1e-3, !sens.empty(), kExtrema);
    br.set_sensitivity_params(sens);
    Observer* obs[] = {&br};
    SimOutcome o = cv.run(t0_, cv.initial_state(), data_.time_s.back(), obs);
    const ReadingSeries& s = br.series()[0];
    out.sbp = s.sbp;
    out.dbp = s.dbp;
    out.dsbp = s.dsbp;
    out.ddbp = s.ddbp;
    if (o.ok() && !br.complete()) {
      o.status = SimStatus::SolverError;
      o.message = "run ended before the last reading";
    }
    return o;
  }

 private:
  InputSignals in_;
  double t0_;
  std::string site_;
  CvodesOptions opt_;
};

// Model D on the fit kernel: lane 0 the nominal point, then for each sensitivity parameter q
// the points p_q (1 + delta) and p_q (1 - delta) (central differences), or p_q (1 + delta) only
// when 1 + 2 ns lanes do not fit in a pack (forward differences, more groups when even 1 + ns
// do not). The lanes share one step and event sequence (group_rodas.hpp), so the differences
// are derivatives of the discrete solution: delta can be small without tolerance noise.
template <class M>
class LanesBeatProblem final : public Problem {
 public:
  using Kernel = batch::GroupRodas<M>;
  static constexpr int L = Kernel::L;
  static constexpr double kCentral = 1e-4, kForward = 1e-6;  // relative perturbations
  static constexpr double kCoarsest = 1e-3;                   // loosest tolerance of a coarse stage

  // envelope: the beats followed along their envelope (core/batch/envelope.hpp) instead of all
  // integrated.
  LanesBeatProblem(InputSignals in, double t0, Readings r, std::string site, const CvodesOptions& opt,
                   std::optional<batch::EnvelopeOptions> envelope = std::nullopt)
      : in_(std::move(in)), t0_(t0), site_(std::move(site)), envelope_(envelope) {
    data_ = std::move(r);
    if (data_.time_s.empty()) throw InputError("no readings to fit");
    if (data_.time_s.front() <= t0_) throw InputError("readings must start after the first input sample");
    if (!(opt.rtol <= kCoarsest))
      throw InputError("rtol=" + std::to_string(opt.rtol) + ": the lanes fit kernel needs rtol <= 1e-3 (looser steps "
                       "miss valve events of model D; use --integrator cvodes for looser tolerances)");
    bo_.rtol = opt.rtol;
    bo_.atol = opt.atol;
    // Step budget: 5000 steps per simulated second, about 10x what model D takes at rtol 1e-6,
    // so a run whose step sequence stalls fails with a status in bounded time.
    bo_.max_steps = std::min<long>(opt.max_steps, static_cast<long>(5000 * (data_.time_s.back() - t0_)) + 10000);
    bo_.h_max = opt.h_max;
    bo_.validate();
  }
  std::span<const ParamInfo> params() const override { return M::params(); }
  std::string model_name() const override { return std::string(M::name); }
  bool derivatives_free() const override { return true; }
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out,
                      const RunSettings& run) const override {
    const size_t ns = sens.size(), R = data_.time_s.size();
    const bool central = 1 + 2 * ns <= static_cast<size_t>(L);
    const size_t per_group = central ? ns : static_cast<size_t>(L - 1);
    const double delta = central ? kCentral : kForward;
    out.dsbp.assign(R * ns, 0.0);
    out.ddbp.assign(R * ns, 0.0);
    SimOutcome total;
    M model;
    // A coarse stage never goes looser than kCoarsest: at rtol 1e-2 steps cross valve events
    // unseen (measured on UCI records: 1 % of the events missed, readings off by 1 mmHg); at
    // 1e-3 readings are within 0.03 mmHg of tight CVODES runs (docs/benchmarks.md).
    batch::BatchOptions bo = bo_;
    bo.rtol = std::min(bo.rtol * run.tol_scale, std::max(bo.rtol, kCoarsest));
    bo.atol = std::min(bo.atol * run.tol_scale, std::max(bo.atol, kCoarsest));
    auto kernel = std::make_unique<Kernel>(model, bo);
    std::unique_ptr<batch::EnvelopeRodas<M>> env;
    if (envelope_) env = std::make_unique<batch::EnvelopeRodas<M>>(model, bo, *envelope_);
    for (size_t first = 0; first == 0 || first < ns; first += std::max<size_t>(per_group, 1)) {
      const size_t n_here = std::min(per_group, ns - first);
      std::vector<std::vector<double>> lanes(1, std::vector<double>(p.begin(), p.end()));
      for (size_t j = 0; j < n_here; ++j) {
        const int q = sens[first + j];
        for (double sgn : central ? std::vector<double>{1.0, -1.0} : std::vector<double>{1.0}) {
          lanes.emplace_back(p.begin(), p.end());
          lanes.back()[q] = p[q] * (1 + sgn * delta);
        }
      }
      std::vector<ReadingSeries> series;  // per lane
      SimOutcome o = env ? env->run(lanes, &in_, t0_, data_.time_s, site_, series) : run_all_beats(*kernel, model, lanes, series);
      if (first == 0) {
        total = o;
        out.sbp = series[0].sbp;
        out.dbp = series[0].dbp;
      } else {
        total.steps += o.steps;
        if (!o.ok()) total = o;
      }
      if (!o.ok()) return total;
      for (size_t j = 0; j < n_here; ++j) {
        const int q = sens[first + j];
        const size_t col = first + j;
        const auto& up = series[1 + (central ? 2 * j : j)];
        const auto& dn = central ? series[2 + 2 * j] : series[0];
        const double step = (central ? 2 : 1) * delta * p[q];
        for (size_t k = 0; k < R; ++k) {
          out.dsbp[k * ns + col] = (up.sbp[k] - dn.sbp[k]) / step;
          out.ddbp[k * ns + col] = (up.dbp[k] - dn.dbp[k]) / step;
        }
      }
      if (ns == 0) break;
    }
    return total;
  }

 private:
  // Every beat integrated: each lane's readings from its own observer.
  SimOutcome run_all_beats(Kernel& kernel, const M& model, const std::vector<std::vector<double>>& lanes,
                           std::vector<ReadingSeries>& series) const {
    std::vector<std::unique_ptr<BeatReadings<M>>> br;
    std::vector<std::vector<Observer*>> obs;
    for (const auto& lp : lanes) {
      br.push_back(std::make_unique<BeatReadings<M>>(model, lp, &in_, data_.time_s, std::vector<std::string>{site_}, t0_,
                                                     1e-3, false, kExtrema));
      obs.push_back({br.back().get()});
    }
    SimOutcome o = kernel.run(lanes, &in_, t0_, data_.time_s.back(), obs);
    for (const auto& b : br) {
      if (o.ok() && !b->complete()) {
        o.status = SimStatus::SolverError;
        o.message = "run ended before the last reading";
      }
      series.push_back(b->series()[0]);
    }
    return o;
  }

  InputSignals in_;
  double t0_;
  std::string site_;
  batch::BatchOptions bo_;
  std::optional<batch::EnvelopeOptions> envelope_;
};

// Point values of one observable (and their sensitivities) at the reading times.
template <class M>
class PointReadings final : public Observer {
 public:
  PointReadings(const M& m, std::span<const double> p, const InputSignals* in, const std::vector<double>& times,
                int obs, std::vector<int> sens)
      : m_(m), p_(p.begin(), p.end()), in_(in), times_(times), obs_(obs), sens_(std::move(sens)) {
    value.assign(times.size(), kNaN);
    dvalue.assign(times.size() * sens_.size(), 0.0);
  }
  bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) override {
    std::array<double, M::NX> x{}, s{};
    std::array<Dual<double>, M::NX> xd;
    std::array<Dual<double>, M::NP> pd;
    std::vector<Dual<double>> od(M::observable_names().size());
    std::array<double, M::NU> u{};
    for (; next_ < times_.size() && times_[next_] <= t_hi; ++next_) {
      const double t = std::max(times_[next_], t_lo);
      dense.state(t, x.data());
      in_->eval(t, u.data());
      const size_t ns = sens_.size();
      for (size_t q = 0; q < std::max<size_t>(ns, 1); ++q) {  // one pass per sensitivity (value on pass 0)
        if (ns > 0) dense.sensitivity(t, int(q), s.data());
        for (int i = 0; i < M::NX; ++i) xd[i] = Dual<double>(x[i], ns > 0 ? s[i] : 0.0);
        for (int i = 0; i < M::NP; ++i) pd[i] = Dual<double>(p_[i], ns > 0 && i == sens_[q] ? 1.0 : 0.0);
        m_.template observables<Dual<double>, double>(t, t_seg, xd.data(), pd.data(), u.data(), od.data());
        value[next_] = od[obs_].v;
        if (ns > 0) dvalue[next_ * ns + q] = od[obs_].d;
      }
    }
    return true;
  }
  bool complete() const { return next_ >= times_.size(); }
  std::vector<double> value, dvalue;

 private:
  const M& m_;
  std::vector<double> p_;
  const InputSignals* in_;
  const std::vector<double>& times_;
  int obs_;
  std::vector<int> sens_;
  size_t next_ = 0;
};

class ControllerProblem final : public Problem {
 public:
  using M = models::Controller;
  ControllerProblem(PiecewiseLinear p_ref, Readings r, CvodesOptions opt) : opt_(opt) {
    in_.channels = {std::move(p_ref)};
    data_ = std::move(r);
    if (data_.time_s.empty()) throw InputError("no readings to fit");
    t0_ = in_.channels[0].t.front();
    if (data_.time_s.front() < t0_) throw InputError("readings start before the reference P_ref");
  }
  std::span<const ParamInfo> params() const override { return M::params(); }
  std::string model_name() const override { return std::string(M::name); }
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out,
                      const RunSettings& run) const override {
    M model;
    model.p_ref0 = in_.channels[0].at(t0_);  // start at the steady state of the first reference
    const CvodesOptions co = settings(opt_, run);
    Cvodes<M> cv(model, p, &in_, co);
    if (!sens.empty()) cv.enable_sensitivities(sens);
    PointReadings<M> pr(model, p, &in_, data_.time_s, observable_index<M>("p_sa"), sens);
    Observer* obs[] = {&pr};
    SimOutcome o = cv.run(t0_, cv.initial_state(), data_.time_s.back(), obs);
    out.sbp = pr.value;
    out.dsbp = pr.dvalue;
    out.dbp.assign(pr.value.size(), kNaN);
    out.ddbp.assign(pr.dvalue.size(), 0.0);
    if (o.ok() && !pr.complete()) {
      o.status = SimStatus::SolverError;
      o.message = "run ended before the last reading";
    }
    return o;
  }

 private:
  InputSignals in_;
  double t0_ = 0;
  CvodesOptions opt_;
};

}  // namespace

Readings truncate(Readings r, double until_s, const std::string& who) {
  size_t n = 0;
  while (n < r.time_s.size() && r.time_s[n] <= until_s) ++n;
  if (n == 0) throw InputError(who + ": no reading at or before --until " + std::to_string(until_s) + " s");
  r.time_s.resize(n);
  r.sbp.resize(n);
  r.dbp.resize(n);
  return r;
}

std::unique_ptr<Problem> make_closed_loop_problem(const InputSignals& inputs, double t0, Readings r,
                                                  const std::string& site, const CvodesOptions& opt,
                                                  FitIntegrator integrator, double envelope_tol) {
  if (integrator == FitIntegrator::lanes)
    return std::make_unique<LanesBeatProblem<models::ClosedLoop>>(inputs, t0, std::move(r), site, opt);
  if (integrator == FitIntegrator::envelope) {
    batch::EnvelopeOptions eo;
    if (!std::isnan(envelope_tol)) eo.tol = envelope_tol;
    eo.validate();
    return std::make_unique<LanesBeatProblem<models::ClosedLoop>>(inputs, t0, std::move(r), site, opt, eo);
  }
  return std::make_unique<BeatProblem<models::ClosedLoop>>(inputs, t0, std::move(r), site, opt);
}

std::unique_ptr<Problem> make_closed_loop_problem(const data::PatientData& d, const std::string& site,
                                                  const CvodesOptions& opt, double until_s, FitIntegrator integrator,
                                                  double envelope_tol) {
  InputSignals in;
  in.channels = {PiecewiseLinear{d.inputs.time_s, d.inputs.hr_bpm}, PiecewiseLinear{d.inputs.time_s, d.inputs.workload}};
  Readings r{d.measurements.time_s, d.measurements.sbp_mmHg, d.measurements.dbp_mmHg};
  return make_closed_loop_problem(in, d.inputs.time_s.front(), truncate(std::move(r), until_s, d.measurements.source),
                                  site, opt, integrator, envelope_tol);
}

std::unique_ptr<Problem> make_controller_problem(const PiecewiseLinear& p_ref, Readings r, const CvodesOptions& opt) {
  return std::make_unique<ControllerProblem>(p_ref, std::move(r), opt);
}

std::unique_ptr<Problem> make_controller_problem(const data::Patient& patient, const CvodesOptions& opt,
                                                 double until_s) {
  data::BpReadOptions bo;
  bo.allow_missing = true;
  data::PrefSeries ref = patient.p_ref_column.empty()
                             ? data::read_pref(patient.inputs_path)
                             : data::pref_from_readings(data::read_bp_readings(patient.inputs_path, bo), patient.p_ref_column);
  const data::BpReadings m = data::read_bp_readings(patient.measurements_path, bo);
  Readings r;
  for (size_t k = 0; k < m.time_s.size(); ++k) {
    if (!std::isfinite(m.sbp_mmHg[k]) || !std::isfinite(m.dbp_mmHg[k])) continue;  // MAP needs both
    r.time_s.push_back(m.time_s[k]);
    r.sbp.push_back(m.dbp_mmHg[k] + (m.sbp_mmHg[k] - m.dbp_mmHg[k]) / 3.0);
    r.dbp.push_back(kNaN);
  }
  if (r.time_s.empty()) throw InputError(m.source + ": no reading with both SBP and DBP (model C fits their MAP)");
  return make_controller_problem(PiecewiseLinear{ref.time_s, ref.p_ref_mmHg}, truncate(std::move(r), until_s, m.source),
                                 opt);
}

}  // namespace cvsid::fitting
