// Per-instance integrator on SUNDIALS CVODES (6.4): BDF, Newton iteration with a dense direct
// linear solver (Eigen fixed-size LU, core/eigen_linsol.hpp) and an exact Jacobian obtained by evaluating the model's templated right-hand
// side on dual numbers (core/dual.hpp) — exact to rounding, not a difference quotient.
// Optional forward sensitivities with an exact sensitivity RHS (J s_k + df/dp_k, again by duals).
//
// The integrator stops exactly at every breakpoint the model reports (timed-valve switches,
// source kinks) and re-initialises CVODES there, so discontinuous RHS pieces are never
// straddled by a step. Steps are taken in CV_ONE_STEP mode; observers see dense output of each
// step (CVodeGetDky / CVodeGetSensDky1).
//
// Model contract: the concept Model (core/model_traits.hpp).
// Thread-safety: one Cvodes object per thread; each owns its SUNContext.
#pragma once
#include <array>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "core/dual.hpp"
#include "base/error.hpp"
#include "core/inputs.hpp"
#include "core/model_traits.hpp"
#include "core/observer.hpp"
#include "core/status.hpp"
#include "core/eigen_linsol.hpp"
#include "core/sundials.hpp"
#include "core/tolerances.hpp"

namespace cvsid {

struct CvodesOptions : Tolerances {
  int max_order = 5;         // BDF order limit (1..5)
  bool sens_error_control = true;  // include sensitivities in the local error test
  // Throws InputError naming the field, value and rule.
  void validate() const;
};

template <class M>
class Cvodes {
  static_assert(Model<M>, "the model contract: core/model_traits.hpp");

 public:
  Cvodes(const M& model, std::span<const double> params, const InputSignals* inputs, CvodesOptions opt)
      : model_(model), p_(params.begin(), params.end()), inputs_(inputs), opt_(opt) {
    opt_.validate();
    if (p_.size() != static_cast<size_t>(M::NP)) throw InputError("Cvodes: wrong number of parameters");
  }

  // Forward sensitivities with respect to these parameter indices (call before run()).
  void enable_sensitivities(std::vector<int> param_indices) { sens_params_ = std::move(param_indices); }

  // Initial state of the model for the stored parameters, and its parameter sensitivities.
  std::vector<double> initial_state() const {
    std::vector<double> x(M::NX);
    model_.initial_state(p_.data(), x.data());
    return x;
  }

  // Integrates from (t0, x0) to t_end. Never throws for numerical failure: returns a status.
  SimOutcome run(double t0, std::span<const double> x0, double t_end, std::span<Observer* const> observers);

 private:
  struct Ud {
    const M* model;
    const double* p;
    const InputSignals* inputs;
    const std::vector<int>* sens;
    double t_seg;
    std::string last_error;
  };
  static void eval_u(const Ud& d, double t, double* u) {
    if constexpr (M::NU > 0) d.inputs->eval(t, u);
  }
  static int f(sunrealtype t, N_Vector y, N_Vector ydot, void* ud) {
    auto& d = *static_cast<Ud*>(ud);
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    eval_u(d, t, u.data());
    d.model->template rhs<double, double>(t, d.t_seg, N_VGetArrayPointer(y), d.p, u.data(), N_VGetArrayPointer(ydot));
    const double* dx = N_VGetArrayPointer(ydot);
    for (int i = 0; i < M::NX; ++i)
      if (!std::isfinite(dx[i])) return 1;  // recoverable: CVODES retries with a smaller step
    return 0;
  }
  static int jac(sunrealtype t, N_Vector y, N_Vector, SUNMatrix J, void* ud, N_Vector, N_Vector, N_Vector) {
    auto& d = *static_cast<Ud*>(ud);
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    eval_u(d, t, u.data());
    const double* yv = N_VGetArrayPointer(y);
    std::array<Dual<double>, M::NX> x, dx;
    std::array<Dual<double>, M::NP> p;
    for (int k = 0; k < M::NP; ++k) p[k] = Dual<double>(d.p[k]);
    for (int j = 0; j < M::NX; ++j) {
      for (int i = 0; i < M::NX; ++i) x[i] = Dual<double>(yv[i], i == j ? 1.0 : 0.0);
      d.model->template rhs<Dual<double>, double>(t, d.t_seg, x.data(), p.data(), u.data(), dx.data());
      double* col = SM_COLUMN_D(J, j);
      for (int i = 0; i < M::NX; ++i) col[i] = dx[i].d;
    }
    return 0;
  }
  static int fsens(int, sunrealtype t, N_Vector y, N_Vector, int iS, N_Vector yS, N_Vector ySdot, void* ud,
                   N_Vector, N_Vector) {
    auto& d = *static_cast<Ud*>(ud);
    std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
    eval_u(d, t, u.data());
    const double* yv = N_VGetArrayPointer(y);
    const double* sv = N_VGetArrayPointer(yS);
    std::array<Dual<double>, M::NX> x, dx;
    std::array<Dual<double>, M::NP> p;
    const int ip = (*d.sens)[iS];
    for (int k = 0; k < M::NP; ++k) p[k] = Dual<double>(d.p[k], k == ip ? 1.0 : 0.0);
    for (int i = 0; i < M::NX; ++i) x[i] = Dual<double>(yv[i], sv[i]);
    d.model->template rhs<Dual<double>, double>(t, d.t_seg, x.data(), p.data(), u.data(), dx.data());
    double* out = N_VGetArrayPointer(ySdot);
    for (int i = 0; i < M::NX; ++i) out[i] = dx[i].d;
    return 0;
  }
  // Kink locations (model roots, e.g. a diode valve's dP = 0): CVODES locates them and the run
  // restarts there, so no step straddles a kink (far fewer rejected steps than crossing blindly).
  static int gfn(sunrealtype t, N_Vector y, sunrealtype* g, void* ud) {
    if constexpr (n_roots<M>() > 0) {
      auto& d = *static_cast<Ud*>(ud);
      std::array<double, (M::NU > 0 ? M::NU : 1)> u{};
      eval_u(d, t, u.data());
      d.model->roots(t, N_VGetArrayPointer(y), d.p, u.data(), g);
    }
    return 0;
  }
  static void err_handler(int, const char* module, const char* function, char* msg, void* ud) {
    static_cast<Ud*>(ud)->last_error = std::string(module) + "/" + function + ": " + msg;
  }

  class View final : public DenseView {
   public:
    View(void* mem, N_Vector tmp, int ns) : mem_(mem), tmp_(tmp), ns_(ns) {}
    void state(double t, double* x) const override {
      sun::check(CVodeGetDky(mem_, t, 0, tmp_), "CVodeGetDky");
      const double* v = N_VGetArrayPointer(tmp_);
      for (int i = 0; i < M::NX; ++i) x[i] = v[i];
    }
    void sensitivity(double t, int k, double* s) const override {
      sun::check(CVodeGetSensDky1(mem_, t, 0, k, tmp_), "CVodeGetSensDky1");
      const double* v = N_VGetArrayPointer(tmp_);
      for (int i = 0; i < M::NX; ++i) s[i] = v[i];
    }
    int n_sensitivities() const override { return ns_; }

   private:
    void* mem_;
    N_Vector tmp_;
    int ns_;
  };

  const M& model_;
  std::vector<double> p_;
  const InputSignals* inputs_;
  CvodesOptions opt_;
  std::vector<int> sens_params_;
};

// ---- implementation -------------------------------------------------------------------------

template <class M>
SimOutcome Cvodes<M>::run(double t0, std::span<const double> x0, double t_end, std::span<Observer* const> observers) {
  SimOutcome out;
  out.t_reached = t0;
  if (x0.size() != static_cast<size_t>(M::NX)) throw InputError("Cvodes::run: wrong state size");
  auto ctx = sun::make_context();
  auto y = sun::make_vector(M::NX, ctx.get());
  auto atol = sun::make_vector(M::NX, ctx.get());
  auto tmp = sun::make_vector(M::NX, ctx.get());
  for (int i = 0; i < M::NX; ++i) {
    NV_Ith_S(y.get(), i) = x0[i];
    NV_Ith_S(atol.get(), i) = opt_.atol * M::state_scale(i);
  }
  sun::CvodeMem mem(CVodeCreate(CV_BDF, ctx.get()));
  if (!mem) throw LibraryError("CVodeCreate returned NULL");
  Ud ud{&model_, p_.data(), inputs_, &sens_params_, t0, {}};
  double seg_end = std::min(model_.next_breakpoint(t0, p_.data()), t_end);
  ud.t_seg = 0.5 * (t0 + seg_end);
  sun::check(CVodeInit(mem.get(), f, t0, y.get()), "CVodeInit");
  sun::check(CVodeSetErrHandlerFn(mem.get(), err_handler, &ud), "CVodeSetErrHandlerFn");
  sun::check(CVodeSetUserData(mem.get(), &ud), "CVodeSetUserData");
  sun::check(CVodeSVtolerances(mem.get(), opt_.rtol, atol.get()), "CVodeSVtolerances");
  auto A = sun::Matrix(SUNDenseMatrix(M::NX, M::NX, ctx.get()));
  auto LS = sun::EigenDenseSolver<M::NX>::make(ctx.get());
  if (!A || !LS) throw LibraryError("SUNDenseMatrix/SUNLinSol_Dense returned NULL");
  sun::check(CVodeSetLinearSolver(mem.get(), LS.get(), A.get()), "CVodeSetLinearSolver");
  sun::check(CVodeSetJacFn(mem.get(), jac), "CVodeSetJacFn");
  sun::check(CVodeSetMaxOrd(mem.get(), opt_.max_order), "CVodeSetMaxOrd");
  if (opt_.h_max > 0) sun::check(CVodeSetMaxStep(mem.get(), opt_.h_max), "CVodeSetMaxStep");
  sun::check(CVodeSetMaxNumSteps(mem.get(), 100000), "CVodeSetMaxNumSteps");

  const int ns = static_cast<int>(sens_params_.size());
  sun::VectorArray yS;
  std::vector<double> pbar;
  if (ns > 0) {
    yS = sun::VectorArray(ns, y.get());
    // Initial sensitivities dx0/dp_k: differentiate the model's initial state exactly.
    std::array<Dual<double>, M::NP> pd;
    std::array<Dual<double>, M::NX> xd;
    for (int k = 0; k < ns; ++k) {
      for (int j = 0; j < M::NP; ++j) pd[j] = Dual<double>(p_[j], j == sens_params_[k] ? 1.0 : 0.0);
      model_.initial_state(pd.data(), xd.data());
      // The caller's x0 may differ from the model's initial state (a restart): then the
      // sensitivities of x0 are unknown and taken as those of the model's initial state.
      for (int i = 0; i < M::NX; ++i) NV_Ith_S(yS[k], i) = xd[i].d;
      pbar.push_back(std::abs(p_[sens_params_[k]]) > 0 ? std::abs(p_[sens_params_[k]]) : 1.0);
    }
    sun::check(CVodeSensInit1(mem.get(), ns, CV_STAGGERED, fsens, yS.get()), "CVodeSensInit1");
    sun::check(CVodeSetSensParams(mem.get(), nullptr, pbar.data(), nullptr), "CVodeSetSensParams");
    sun::check(CVodeSensEEtolerances(mem.get()), "CVodeSensEEtolerances");
    sun::check(CVodeSetSensErrCon(mem.get(), opt_.sens_error_control ? SUNTRUE : SUNFALSE), "CVodeSetSensErrCon");
  }
  sun::check(CVodeSetStopTime(mem.get(), seg_end), "CVodeSetStopTime");
  if constexpr (n_roots<M>() > 0) {
    sun::check(CVodeRootInit(mem.get(), n_roots<M>(), gfn), "CVodeRootInit");
    sun::check(CVodeSetNoInactiveRootWarn(mem.get()), "CVodeSetNoInactiveRootWarn");
  }

  View view(mem.get(), tmp.get(), ns);
  auto keep_state = [&] {
    out.x_end.assign(N_VGetArrayPointer(y.get()), N_VGetArrayPointer(y.get()) + M::NX);
    long v = 0;
    CVodeGetNumErrTestFails(mem.get(), &v); out.err_test_fails += v;
    CVodeGetNumNonlinSolvConvFails(mem.get(), &v); out.conv_fails += v;
    CVodeGetNumRhsEvals(mem.get(), &v); out.rhs_evals += v;
  };
  double t = t0;
  while (t < t_end) {
    double tret = t;
    int rc = CVode(mem.get(), seg_end, y.get(), &tret, CV_ONE_STEP);
    if (rc < 0) {
      out.status = (rc == CV_ERR_FAILURE || rc == CV_CONV_FAILURE || rc == CV_TOO_CLOSE) ? SimStatus::StepCollapse
                   : (rc == CV_RHSFUNC_FAIL || rc == CV_FIRST_RHSFUNC_ERR || rc == CV_REPTD_RHSFUNC_ERR ||
                      rc == CV_UNREC_RHSFUNC_ERR)
                       ? SimStatus::NonFinite
                       : SimStatus::SolverError;
      out.message = "CVode failed at t=" + std::to_string(t) + " s with code " + std::to_string(rc) +
                    (ud.last_error.empty() ? "" : " (" + ud.last_error + ")");
      return out;
    }
    ++out.steps;
    for (int i = 0; i < M::NX; ++i)
      if (!std::isfinite(NV_Ith_S(y.get(), i))) {
        out.status = SimStatus::NonFinite;
        out.message = "state " + std::to_string(i) + " became non-finite at t=" + std::to_string(tret) + " s";
        return out;
      }
    if (std::string why = implausible_state<M>(N_VGetArrayPointer(y.get()), p_.data()); !why.empty()) {
      out.status = SimStatus::Implausible;
      out.message = why + " at t=" + std::to_string(tret) + " s";
      return out;
    }
    bool go_on = true;
    for (Observer* o : observers) go_on = o->on_step(t, tret, ud.t_seg, view) && go_on;
    t = tret;
    out.t_reached = t;
    if (!go_on) { keep_state(); return out; }
    if (out.steps >= opt_.max_steps) {
      out.status = SimStatus::TooManySteps;
      out.message = "step budget max_steps=" + std::to_string(opt_.max_steps) + " exhausted at t=" + std::to_string(t) + " s";
      return out;
    }
    const bool at_break = t >= seg_end;
    if (at_break || rc == CV_ROOT_RETURN) {  // at a breakpoint or kink: restart on the next smooth piece
      if (at_break) {
        t = seg_end;
        if (t >= t_end) break;
        seg_end = std::min(model_.next_breakpoint(t, p_.data()), t_end);
        ud.t_seg = 0.5 * (t + seg_end);
      }
      if (ns > 0) sun::check(CVodeGetSens(mem.get(), &tret, yS.get()), "CVodeGetSens");
      keep_state();  // counters restart with CVodeReInit
      ++out.restarts;
      sun::check(CVodeReInit(mem.get(), t, y.get()), "CVodeReInit");
      if (ns > 0) sun::check(CVodeSensReInit(mem.get(), CV_STAGGERED, yS.get()), "CVodeSensReInit");
      sun::check(CVodeSetStopTime(mem.get(), seg_end), "CVodeSetStopTime");
    }
  }
  keep_state();
  return out;
}

}  // namespace cvsid
