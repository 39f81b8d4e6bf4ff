// Observers that turn dense output into what users read (docs/model.md "Observables"):
//   BeatReadings  — beat-wise SBP/DBP/MAP at chosen sites for readings at times t_k: the
//                   max / min / mean of the site's pressure over the preceding beat
//                   [t_k - T(t_k), t_k], on a uniform grid of spacing <= 1 ms (both ends
//                   included) joined by the integrator's own step points in the window for
//                   max/min; the mean is the trapezoid mean on the uniform grid. Optional sensitivities: the
//                   derivative of the max/min is the pressure's sensitivity at the grid point
//                   attaining it (envelope rule), of the mean the trapezoid mean of sensitivities.
//   Sampler       — states and all observables on a uniform time grid.
//   SteadyState   — stops the run once one more beat changes no compartment pressure (p_*)
//                   by more than tol mmHg and no flow (q_*) by more than tol ml/s.
// Models provide observable_names() and observables<T, V>(t, t_seg, x, p, u, out).
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/dual.hpp"
#include "base/error.hpp"
#include "core/inputs.hpp"
#include "core/observer.hpp"

namespace cvsid {

// Index of observable `name` in model M, or throws InputError naming it.
template <class M>
int observable_index(const std::string& name) {
  auto names = M::observable_names();
  for (size_t i = 0; i < names.size(); ++i)
    if (name == names[i]) return static_cast<int>(i);
  std::string known;
  for (auto n : names) known += std::string(known.empty() ? "" : ",") + n;
  throw InputError("unknown observable '" + name + "' for model " + std::string(M::name) + " (known: " + known + ")");
}

// Model D (inputs and a valve flow q_av): the observables whose beat means give the beat-wise
// flows (docs/model.md "Observables"): mean q_av (ml/s), mean p_ra and p_ao (mmHg).
template <class M>
bool has_beat_flows() {
  if constexpr (M::NU == 0) return false;
  for (auto n : M::observable_names())
    if (std::string_view(n) == "q_av") return true;
  return false;
}
inline const std::vector<std::string> kBeatFlowSeries{"q_av", "p_ra", "p_ao"};

// Beat-wise flows from the beat means of kBeatFlowSeries over the window [t_k - T, t_k]:
// SV = mean q_av T (ml), CO = mean q_av 60/1000 (l/min), SVR = (mean p_ao - mean p_ra) / mean q_av
// (mmHg s/ml; x 1333.2 for dyn s cm^-5). The window is one beat, so SV is the beat's ejection.
struct BeatFlows {
  std::vector<double> sv, co, svr;
  void push(double q_mean, double p_ra_mean, double p_ao_mean, double T) {
    sv.push_back(q_mean * T);
    co.push_back(q_mean * 0.06);
    svr.push_back((p_ao_mean - p_ra_mean) / q_mean);
  }
};

struct ReadingSeries {
  std::string site;                       // "ao", "sa", ...
  std::vector<double> sbp, dbp, map;      // mmHg, one per reading time
  // d(sbp)/dp_k etc.: [reading][k] flattened (reading-major), when sensitivities are on.
  std::vector<double> dsbp, ddbp, dmap;
};

template <class M>
class BeatReadings final : public Observer {
 public:
  // times: strictly increasing reading times (s). sites: e.g. {"ao", "sa"}. t0: start of the run
  // (windows reaching before t0 are clipped to start at t0). max_dt: grid spacing bound (s).
  // extrema: Grid (the definition above: 1 ms grid joined by step points), or Exact: per
  // integrator step, the extrema of the dense output itself (ExactStep below), the mean by
  // Simpson's 3/8 rule on the step. Exact readings equal the grid's within its interpolation
  // error (~5e-3 mmHg at the sharpest turn, after the aortic valve opens) and, unlike them, are
  // smooth functions of the parameters with derivatives those of the true extremum (the
  // parameter sensitivity at a stationary point): what fitting needs.
  enum class Extrema { Grid, Exact };
  BeatReadings(const M& model, std::span<const double> p, const InputSignals* inputs, std::vector<double> times,
               std::vector<std::string> sites, double t0, double max_dt = 1e-3, bool with_sens = false,
               Extrema extrema = Extrema::Grid)
      : model_(model), p_(p.begin(), p.end()), inputs_(inputs), times_(std::move(times)), with_sens_(with_sens),
        exact_(extrema == Extrema::Exact) {
    for (auto& s : sites) {  // a site ("ao") reads p_<site>; a full observable name ("q_av") reads itself
      site_obs_.push_back(observable_index<M>(s.find('_') == std::string::npos ? "p_" + s : s));
      series_.push_back(ReadingSeries{s, {}, {}, {}, {}, {}, {}});
    }
    const size_t R = times_.size();
    start_.resize(R);
    n_.resize(R);
    for (size_t k = 0; k < R; ++k) {
      std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
      if constexpr (M::NU > 0) inputs_->eval(times_[k], u.data());
      double T = M::beat_period(times_[k], p_.data(), u.data());
      double s = std::max(t0, times_[k] - T);
      start_[k] = s;
      n_[k] = std::max(1, static_cast<int>(std::ceil((times_[k] - s) / max_dt - 1e-9)));
    }
    for (auto& sr : series_) {
      sr.sbp.assign(R, std::numeric_limits<double>::quiet_NaN());
      sr.dbp = sr.sbp;
      sr.map = sr.sbp;
    }
    acc_.assign(R * series_.size(), Acc{});
    next_j_.assign(R, 0);
  }

  bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) override {
    const int ns = with_sens_ ? dense.n_sensitivities() : 0;
    if (ns > 0 && acc_.front().dmax.empty())
      for (auto& a : acc_) a.dmax.assign(ns, 0.0), a.dmin.assign(ns, 0.0), a.dsum.assign(ns, 0.0);
    std::array<double, M::NX> x{};
    std::vector<double> obs(M::observable_names().size());
    std::vector<std::array<double, M::NX>> s(ns);
    if (exact_) {
      for (size_t k = first_; k < times_.size() && start_[k] <= t_hi; ++k) {
        const double a = std::max(t_lo, start_[k]), b = std::min(t_hi, times_[k]);
        if (b >= a) exact_step(k, a, b, t_seg, dense, ns);
        if (t_hi >= times_[k]) {
          next_j_[k] = n_[k] + 1;
          finish(k, ns);
        }
      }
      while (first_ < times_.size() && next_j_[first_] > n_[first_]) ++first_;
      return true;
    }
    for (size_t k = first_; k < times_.size() && start_[k] <= t_hi; ++k) {
      // The step's end point inside the window also counts for max/min (not for the mean):
      // extrema narrower than the grid (the aortic dip at a timed valve opening) are caught.
      if (t_hi > start_[k] && t_hi < times_[k]) {
        dense.state(t_hi, x.data());
        for (int q = 0; q < ns; ++q) dense.sensitivity(t_hi, q, s[q].data());
        std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
        if constexpr (M::NU > 0) inputs_->eval(t_hi, u.data());
        model_.template observables<double, double>(t_hi, t_seg, x.data(), p_.data(), u.data(), obs.data());
        for (size_t si = 0; si < series_.size(); ++si) {
          Acc& a = acc_[k * series_.size() + si];
          const double P = obs[site_obs_[si]];
          const bool new_max = P > a.max, new_min = P < a.min;
          if (new_max) a.max = P;
          if (new_min) a.min = P;
          for (int q = 0; q < ns && (new_max || new_min); ++q) {
            const double dP = pressure_sens(t_hi, t_seg, x.data(), s[q].data(), u.data(), site_obs_[si], sens_param(q));
            if (new_max) a.dmax[q] = dP;
            if (new_min) a.dmin[q] = dP;
          }
        }
      }
      while (next_j_[k] <= n_[k]) {
        const int j = next_j_[k];
        double t = (j == n_[k]) ? times_[k] : start_[k] + j * ((times_[k] - start_[k]) / n_[k]);
        if (t > t_hi) break;
        t = std::clamp(t, t_lo, t_hi);
        dense.state(t, x.data());
        for (int q = 0; q < ns; ++q) dense.sensitivity(t, q, s[q].data());
        std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
        if constexpr (M::NU > 0) inputs_->eval(t, u.data());
        model_.template observables<double, double>(t, t_seg, x.data(), p_.data(), u.data(), obs.data());
        const double w = (j == 0 || j == n_[k]) ? 0.5 : 1.0;  // trapezoid weights
        for (size_t si = 0; si < series_.size(); ++si) {
          Acc& a = acc_[k * series_.size() + si];
          const double P = obs[site_obs_[si]];
          const bool new_max = P > a.max, new_min = P < a.min;
          if (new_max) a.max = P;
          if (new_min) a.min = P;
          a.sum += w * P;
          if (ns > 0) {
            for (int q = 0; q < ns; ++q) {
              const double dP = pressure_sens(t, t_seg, x.data(), s[q].data(), u.data(), site_obs_[si], sens_param(q));
              if (new_max) a.dmax[q] = dP;
              if (new_min) a.dmin[q] = dP;
              a.dsum[q] += w * dP;
            }
          }
        }
        ++next_j_[k];
      }
      if (next_j_[k] > n_[k]) finish(k, ns);
    }
    while (first_ < times_.size() && next_j_[first_] > n_[first_]) ++first_;
    return true;
  }

  // Parameter index of sensitivity q (must match the integrator's enable_sensitivities list).
  void set_sensitivity_params(std::vector<int> idx) { sens_idx_ = std::move(idx); }
  const std::vector<ReadingSeries>& series() const { return series_; }
  const std::vector<double>& times() const { return times_; }
  bool complete() const { return first_ >= times_.size(); }

 private:
  struct Acc {
    double max = -std::numeric_limits<double>::infinity();
    double min = std::numeric_limits<double>::infinity();
    double sum = 0;
    std::vector<double> dmax, dmin, dsum;
  };
  int sens_param(int q) const { return sens_idx_.at(q); }
  double pressure_sens(double t, double t_seg, const double* x, const double* s, const double* u, int obs, int ip) const {
    std::array<Dual<double>, M::NX> xd;
    std::array<Dual<double>, M::NP> pd;
    for (int i = 0; i < M::NX; ++i) xd[i] = Dual<double>(x[i], s[i]);
    for (int i = 0; i < M::NP; ++i) pd[i] = Dual<double>(p_[i], i == ip ? 1.0 : 0.0);
    std::vector<Dual<double>> out(M::observable_names().size());
    model_.template observables<Dual<double>, double>(t, t_seg, xd.data(), pd.data(), u, out.data());
    return out[obs].d;
  }
  // Site pressures (and their sensitivities, [site][q]) at time t of the current step.
  void eval_point(double t, double t_seg, const DenseView& dense, int ns, double* P, double* dP) {
    std::array<double, M::NX> x{};
    dense.state(t, x.data());
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    if constexpr (M::NU > 0) inputs_->eval(t, u.data());
    obs_.resize(M::observable_names().size());
    model_.template observables<double, double>(t, t_seg, x.data(), p_.data(), u.data(), obs_.data());
    std::array<double, M::NX> sq{};
    for (int q = 0; q < ns; ++q) {
      dense.sensitivity(t, q, sq.data());
      for (size_t si = 0; si < series_.size(); ++si)
        dP[si * ns + q] = pressure_sens(t, t_seg, x.data(), sq.data(), u.data(), site_obs_[si], sens_param(q));
    }
    for (size_t si = 0; si < series_.size(); ++si) P[si] = obs_[site_obs_[si]];
  }
  // Window k's part [a, b] of one step: the pressure at a, b and four equally spaced points
  // (a cubic through them: exact for RODAS4's cubic dense output of a pressure linear in the
  // state, as P = K V), the cubic's stationary points inside, evaluated on the dense output, as
  // max/min candidates; the integral by Simpson's 3/8 rule on the four points.
  void exact_step(size_t k, double a, double b, double t_seg, const DenseView& dense, int ns) {
    const size_t S = series_.size();
    std::vector<double>& P = ex_P_;
    std::vector<double>& dP = ex_dP_;
    P.resize(4 * S);
    dP.resize(4 * S * ns);
    const double len = b - a;
    const int npts = len > 0 ? 4 : 1;
    for (int i = 0; i < npts; ++i)
      eval_point(i == 3 ? b : a + i * len / 3, t_seg, dense, ns, &P[i * S], &dP[i * S * ns]);
    auto offer = [&](Acc& acc, double v, const double* dv) {
      if (v > acc.max) {
        acc.max = v;
        std::copy(dv, dv + ns, acc.dmax.begin());
      }
      if (v < acc.min) {
        acc.min = v;
        std::copy(dv, dv + ns, acc.dmin.begin());
      }
    };
    std::vector<double> Pc(S), dPc(S * ns);
    for (size_t si = 0; si < S; ++si) {
      Acc& acc = acc_[k * S + si];
      for (int i = 0; i < npts; ++i) offer(acc, P[i * S + si], &dP[(i * S + si) * ns]);
      if (npts == 1) continue;
      const double f0 = P[si], f1 = P[S + si], f2 = P[2 * S + si], f3 = P[3 * S + si];
      acc.sum += len / 8 * (f0 + 3 * f1 + 3 * f2 + f3);
      for (int q = 0; q < ns; ++q)
        acc.dsum[q] += len / 8 * (dP[si * ns + q] + 3 * dP[(S + si) * ns + q] + 3 * dP[(2 * S + si) * ns + q] +
                                  dP[(3 * S + si) * ns + q]);
      // p(u) = f0 + d1 u + d2 u (u - 1) + d3 u (u - 1) (u - 2), u = 3 (t - a) / len in [0, 3].
      const double d1 = f1 - f0, d2 = (f2 - 2 * f1 + f0) / 2, d3 = (f3 - 3 * f2 + 3 * f1 - f0) / 6;
      const double A = 3 * d3, B = 2 * d2 - 6 * d3, C = d1 - d2 + 2 * d3;
      double roots[2];
      int nr = 0;
      const double scale = std::abs(A) + std::abs(B) + std::abs(C);
      if (std::abs(A) > 1e-12 * scale) {
        const double disc = B * B - 4 * A * C;
        if (disc >= 0) {
          const double sq = std::sqrt(disc), qq = -0.5 * (B + (B >= 0 ? sq : -sq));
          roots[nr++] = qq / A;
          if (qq != 0) roots[nr++] = C / qq;
        }
      } else if (std::abs(B) > 1e-12 * scale) {
        roots[nr++] = -C / B;
      }
      for (int r = 0; r < nr; ++r)
        if (roots[r] > 0 && roots[r] < 3) {
          eval_point(a + roots[r] * len / 3, t_seg, dense, ns, Pc.data(), dPc.data());
          offer(acc, Pc[si], &dPc[si * ns]);
        }
    }
  }
  void finish(size_t k, int ns) {
    for (size_t si = 0; si < series_.size(); ++si) {
      Acc& a = acc_[k * series_.size() + si];
      ReadingSeries& sr = series_[si];
      sr.sbp[k] = a.max;
      sr.dbp[k] = a.min;
      sr.map[k] = exact_ ? a.sum / (times_[k] - start_[k]) : a.sum / n_[k];
      if (ns > 0) {
        if (sr.dsbp.empty()) {
          sr.dsbp.assign(times_.size() * ns, 0.0);
          sr.ddbp = sr.dsbp;
          sr.dmap = sr.dsbp;
        }
        for (int q = 0; q < ns; ++q) {
          sr.dsbp[k * ns + q] = a.dmax[q];
          sr.ddbp[k * ns + q] = a.dmin[q];
          sr.dmap[k * ns + q] = exact_ ? a.dsum[q] / (times_[k] - start_[k]) : a.dsum[q] / n_[k];
        }
      }
      a = Acc{};  // release memory
    }
  }

  const M& model_;
  std::vector<double> p_;
  const InputSignals* inputs_;
  std::vector<double> times_, start_;
  std::vector<int> n_, next_j_;
  std::vector<int> site_obs_;
  std::vector<ReadingSeries> series_;
  std::vector<Acc> acc_;
  std::vector<int> sens_idx_;
  size_t first_ = 0;
  bool with_sens_, exact_;
  std::vector<double> obs_, ex_P_, ex_dP_;  // scratch of the exact mode
};

// States and observables on the grid t_a, t_a + dt, ... <= t_b.
template <class M>
class Sampler final : public Observer {
 public:
  Sampler(const M& model, std::span<const double> p, const InputSignals* inputs, double t_a, double t_b, double dt)
      : model_(model), p_(p.begin(), p.end()), inputs_(inputs), t_a_(t_a), dt_(dt) {
    if (!(dt > 0)) throw InputError("sample interval must be > 0 s");
    n_ = t_b >= t_a ? static_cast<long>(std::floor((t_b - t_a) / dt + 1e-9)) + 1 : 0;
    nobs_ = M::observable_names().size();
  }
  bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) override {
    std::array<double, M::NX> x{};
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    while (next_ < n_) {
      double t = t_a_ + next_ * dt_;
      if (t > t_hi) break;
      if (t >= t_lo || next_ == 0) {
        t = std::clamp(t, t_lo, t_hi);
        dense.state(t, x.data());
        if constexpr (M::NU > 0) inputs_->eval(t, u.data());
        time.push_back(t);
        states.insert(states.end(), x.begin(), x.end());
        size_t o = obs.size();
        obs.resize(o + nobs_);
        model_.template observables<double, double>(t, t_seg, x.data(), p_.data(), u.data(), obs.data() + o);
      }
      ++next_;
    }
    return true;
  }
  std::vector<double> time;    // (T)
  std::vector<double> states;  // (T, NX) row-major, SI
  std::vector<double> obs;     // (T, n_obs) row-major, observable units

 private:
  const M& model_;
  std::vector<double> p_;
  const InputSignals* inputs_;
  double t_a_, dt_;
  long n_ = 0, next_ = 0;
  size_t nobs_ = 0;
};

// Stops once a beat changes no p_* by more than tol mmHg and no q_* by more than tol ml/s.
// Beats are [t0 + (k-1)T, t0 + kT] with the model's period at t0 (models with a fixed period).
template <class M>
class SteadyState final : public Observer {
 public:
  SteadyState(const M& model, std::span<const double> p, double t0, double tol)
      : model_(model), p_(p.begin(), p.end()), t0_(t0), tol_(tol) {
    double u[1] = {0};
    T_ = M::beat_period(t0, p_.data(), u);
    auto names = M::observable_names();
    for (size_t i = 0; i < names.size(); ++i) {
      std::string n = names[i];
      if ((n.rfind("p_", 0) == 0 && n != "p_lv" && n != "p_rv") || n.rfind("q_", 0) == 0) idx_.push_back(int(i));
    }
  }
  bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) override {
    const double tb = t0_ + (beats_ + 1) * T_;
    if (tb > t_hi + 1e-12 * (1 + std::abs(t_hi))) return true;
    (void)t_lo;
    std::array<double, M::NX> x{};
    double u[1] = {0};
    dense.state(std::min(tb, t_hi), x.data());
    std::vector<double> o(M::observable_names().size());
    model_.template observables<double, double>(tb, t_seg, x.data(), p_.data(), u, o.data());
    ++beats_;
    if (!prev_.empty()) {
      change = 0;
      for (int i : idx_) change = std::max(change, std::abs(o[i] - prev_[i]));
      if (change <= tol_) { steady = true; return false; }
    }
    prev_ = o;
    return true;
  }
  bool steady = false;
  double change = std::numeric_limits<double>::infinity();  // last beat-to-beat change
  int beats() const { return beats_; }

 private:
  const M& model_;
  std::vector<double> p_;
  double t0_, tol_, T_ = 0;
  int beats_ = 0;
  std::vector<int> idx_;
  std::vector<double> prev_;
};

}  // namespace cvsid
