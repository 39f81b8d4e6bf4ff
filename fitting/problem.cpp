#include "fitting/problem.hpp"

#include <array>
#include <cmath>
#include <limits>

#include "core/dual.hpp"
#include "core/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/readings.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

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
                      bool sens_error_control) const override {
    M model;
    CvodesOptions co = opt_;
    co.sens_error_control = sens_error_control;
    Cvodes<M> cv(model, p, &in_, co);
    if (!sens.empty()) cv.enable_sensitivities(sens);
    BeatReadings<M> br(model, p, &in_, data_.time_s, {site_}, t0_, 1e-3, !sens.empty());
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
                      bool sens_error_control) const override {
    M model;
    model.p_ref0 = in_.channels[0].at(t0_);  // start at the steady state of the first reference
    CvodesOptions co = opt_;
    co.sens_error_control = sens_error_control;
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
                                                  const std::string& site, const CvodesOptions& opt) {
  return std::make_unique<BeatProblem<models::ClosedLoop>>(inputs, t0, std::move(r), site, opt);
}

std::unique_ptr<Problem> make_closed_loop_problem(const data::PatientData& d, const std::string& site,
                                                  const CvodesOptions& opt, double until_s) {
  InputSignals in;
  in.channels = {PiecewiseLinear{d.inputs.time_s, d.inputs.hr_bpm}, PiecewiseLinear{d.inputs.time_s, d.inputs.workload}};
  Readings r{d.measurements.time_s, d.measurements.sbp_mmHg, d.measurements.dbp_mmHg};
  return make_closed_loop_problem(in, d.inputs.time_s.front(), truncate(std::move(r), until_s, d.measurements.source),
                                  site, opt);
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
