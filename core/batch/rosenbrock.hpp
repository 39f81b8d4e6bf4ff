// The vectorized multi-instance integrator: many instances of one model per call, one instance
// per SIMD lane (xsimd::batch<double>: 8 lanes with AVX-512, 4 with AVX2, 2 with SSE2 / NEON),
// each lane with its own time, step size, accept/reject decision, breakpoints and dense output.
//
// Method: RODAS4 — the stiffly accurate, L-stable Rosenbrock method of order 4 with an embedded
// order-3 solution (6 stages) and a continuous (order 3) dense output, of
//   E. Hairer, G. Wanner, Solving Ordinary Differential Equations II, 2nd ed., Springer 1996,
//   sec. IV.7 (method and coefficients as in their code RODAS, rodas.f, METH = 1).
// Each stage solves (I/(gamma h) - J) k_i = f(t + c_i h, y + sum a_ij k_j) + sum (c_ij/h) k_j
// + h d_i f_t; y_new = y + sum a_5j k_j + k_5 + k_6 (stiffly accurate), the error estimate is
// k_6 (RMS norm scaled by atol_i + rtol max(|y_i|, |y_new_i|)), and the step size follows
// Hairer-Wanner's controller with Gustafsson's predictive correction, per lane.
//   J   = df/dx, exact to rounding: the model's templated rhs() evaluated on Dual<pack> (one
//         directional derivative per state; core/dual.hpp).
//   f_t = df/dt, a forward difference with rodas.f's increment sqrt(u max(1e-5, |t|)): the model
//         concept takes t as a plain value (not differentiable), and an error of ~1e-8 in f_t
//         enters the solution only as ~h^2 d_i 1e-8 per step.
// The linear systems are solved by a lane-wise LU with partial pivoting (core/batch/lane_lu.hpp).
//
// Per lane: a step is clipped so that it ends exactly on the lane's next breakpoint
// (model.next_breakpoint(t, p): timed-valve switches, source kinks) or its end time, and t_seg
// (the midpoint of the current smooth segment) selects the RHS piece; inputs are evaluated lane
// by lane from each instance's own InputSignals. After every accepted step the lane's observers
// (core/observer.hpp: BeatReadings, Sampler, SteadyState ...) see the step through a scalar
// DenseView of RODAS4's dense output.
//
// Valve events (models with root functions, core/model_traits.hpp): after every accepted step
// the lane's roots g(t, x) are evaluated at the step's end; where a component changed sign, its
// zero is located on the lane's dense output by the Illinois variant of regula falsi (to
// 100 u max(|t|, |h|), as CVODES). The step is then not taken: it is redone so that it ends
// exactly on the earliest zero (its stages all on the old smooth piece), and the lane restarts
// there on the next piece, as the CVODES path restarts at CV_ROOT_RETURN. A zero located on a
// step across a kink is only as close as that step's dense output: a redone step that still
// crosses it is located and redone again (at most 4 times), one that stops short of it lets the
// next (short) step find it again. Zeros within
// 100 u max(|t|, |h|) of a step's start are not redone. SimOutcome::restarts counts completed
// crossings.
// A lane whose right-hand side or state turns non-finite,
// whose step size collapses below h_min, or which exhausts max_steps is stopped with its
// SimStatus and message; the others go on. Observers may also stop their lane (return false).
//
// Bit-identity: every operation on a lane's data is lane-wise (no cross-lane reductions; the
// step control is scalar code per lane), so an instance's results are bitwise the same in any
// lane, next to any neighbours, in any batch size or order and on any thread. Lanes without an
// instance (the tail of a batch) are ghosts: a copy of a real lane, frozen, results discarded.
// Finished lanes immediately take the next job (next()), so lanes do no work for a finished
// instance. Bitwise equality holds for one build (same SIMD arch and compiler flags).
//
// Model contract: the concept Model (core/model_traits.hpp). No I/O, no threads; the step arithmetic allocates nothing (outcomes and observers
// may). A RosenbrockBatch holds its work arrays inline (about 43 KB for model A, 69 KB for
// model D with AVX-512): allocate it on the heap. Thread-safety: one RosenbrockBatch per thread
// (core/batch/run_batch.hpp runs one per OpenMP thread).
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <span>
#include <string>

#include "core/batch/simd.hpp"

#include "core/batch/lane_lu.hpp"
#include "core/dual.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
#include "core/inputs.hpp"
#include "core/math.hpp"
#include "core/model_traits.hpp"
#include "core/observer.hpp"
#include "core/status.hpp"
#include "core/tolerances.hpp"

namespace cvsid::batch {

struct BatchOptions : Tolerances {
  double h_init = 1e-5;        // s: first step of every instance
  double h_min = 1e-12;        // s: a lane whose step size falls below is stopped (StepCollapse)
  // Throws InputError naming the field, value and rule.
  void validate() const;
};

// One instance to integrate. The spans and pointers must outlive the run.
struct BatchJob {
  std::span<const double> params;         // M::NP values, docs/model.md units
  const InputSignals* inputs = nullptr;   // M::NU channels; may be null when M::NU == 0
  double t0 = 0.0;                        // s
  double t_end = 0.0;                     // s, > t0
  std::span<const double> x0;             // initial state (SI); empty: model.initial_state(params)
  std::span<Observer* const> observers;   // called after each accepted step of this instance
  // run_lanes only: jobs share a pack only when their keys are equal (and they are consecutive),
  // so a caller that cuts its work differently (MPI ranks, resumed batches) can still give every
  // instance the same pack-mates: key = global index / lanes_pack_width.
  std::size_t pack_key = 0;
};

// Work counters of one integrator (summed over runs). Utilisation = attempts / lane_slots.
struct BatchStats {
  long iterations = 0;  // pack steps (each computes all lanes)
  long lane_slots = 0;  // iterations * lanes
  long attempts = 0;    // step attempts of lanes holding an instance
  long accepted = 0;
  long rejected = 0;
  long redone = 0;      // steps redone to end on a located root (valve event)
};

// RODAS4 coefficients (Hairer & Wanner 1996, sec. IV.7; rodas.f ROCOE, METH = 1).
struct Rodas4 {
  static constexpr double gamma = 0.25;
  static constexpr double c2 = 0.386, c3 = 0.21, c4 = 0.63;
  static constexpr double d1 = 0.25, d2 = -0.1043, d3 = 0.1035, d4 = -0.3620000000000023e-01;
  static constexpr double a21 = 0.1544000000000000e+01;
  static constexpr double a31 = 0.9466785280815826e+00, a32 = 0.2557011698983284e+00;
  static constexpr double a41 = 0.3314825187068521e+01, a42 = 0.2896124015972201e+01,
                          a43 = 0.9986419139977817e+00;
  static constexpr double a51 = 0.1221224509226641e+01, a52 = 0.6019134481288629e+01,
                          a53 = 0.1253708332932087e+02, a54 = -0.6878860361058950e+00;
  static constexpr double c21 = -0.5668800000000000e+01;
  static constexpr double c31 = -0.2430093356833875e+01, c32 = -0.2063599157091915e+00;
  static constexpr double c41 = -0.1073529058151375e+00, c42 = -0.9594562251023355e+01,
                          c43 = -0.2047028614809616e+02;
  static constexpr double c51 = 0.7496443313967647e+01, c52 = -0.1024680431464352e+02,
                          c53 = -0.3399990352819905e+02, c54 = 0.1170890893206160e+02;
  static constexpr double c61 = 0.8083246795921522e+01, c62 = -0.7981132988064893e+01,
                          c63 = -0.3152159432874371e+02, c64 = 0.1631930543123136e+02,
                          c65 = -0.6058818238834054e+01;
  static constexpr double d21 = 0.1012623508344586e+02, d22 = -0.7487995877610167e+01,
                          d23 = -0.3480091861555747e+02, d24 = -0.7992771707568823e+01,
                          d25 = 0.1025137723295662e+01;
  static constexpr double d31 = -0.6762803392801253e+00, d32 = 0.6087714651680015e+01,
                          d33 = 0.1643084320892478e+02, d34 = 0.2476722511418386e+02,
                          d35 = -0.6594389125716872e+01;
  static constexpr int order = 4;
};

// Checks the jobs' shapes (parameter count, t_end > t0, x0 size, inputs present when NU > 0).
// Throws InputError naming the job index.
template <class M>
void validate_jobs(std::span<const BatchJob> jobs) {
  for (size_t j = 0; j < jobs.size(); ++j) {
    const BatchJob& b = jobs[j];
    const std::string head = "batch job " + std::to_string(j) + ": ";
    if (b.params.size() != static_cast<size_t>(M::NP))
      throw InputError(head + "has " + std::to_string(b.params.size()) + " parameters, model " +
                       std::string(M::name) + " needs " + std::to_string(M::NP));
    if (!(b.t_end > b.t0)) throw InputError(head + "t_end must be > t0");
    if (!b.x0.empty() && b.x0.size() != static_cast<size_t>(M::NX)) throw InputError(head + "x0 has the wrong size");
    if (M::NU > 0 && (b.inputs == nullptr || b.inputs->channels.size() != static_cast<size_t>(M::NU)))
      throw InputError(head + "needs " + std::to_string(M::NU) + " input channels");
  }
}

// The six RODAS4 stages of one step in every lane (rodas.f): from the state x, f0 = f(t, x),
// ft = df/dt and the step h; f(slot, t, y, dy) evaluates the right-hand side at t + c2 h, c3 h,
// c4 h (slots 1, 2, 3) and t + h (slot 4); solve(v) solves (I / (gamma h) - J) v = b in place.
// Leaves the new state in ynew, the RMS error estimate (scaled by atol_i + rtol max(|x_i|,
// |ynew_i|)) in err, the lanes whose new state is finite in finite, and the dense-output
// coefficients (rodas.f CONTRO) c3 in ys and c4 in fs. Shared by RosenbrockBatch and the fit
// kernel (group_rodas.hpp).
template <class Pack, int NX, class F, class Solve>
void rodas4_stages(const Pack& t, const Pack& h, const std::array<Pack, NX>& x, const std::array<Pack, NX>& f0,
                   const std::array<Pack, NX>& ft, F&& f, Solve&& solve, const std::array<double, NX>& atol,
                   double rtol_, std::array<std::array<Pack, NX>, 6>& k, std::array<Pack, NX>& ys,
                   std::array<Pack, NX>& fs, std::array<Pack, NX>& ynew, Pack& err,
                   typename Pack::batch_bool_type& finite) {
  using R = Rodas4;
  const Pack hc21 = Pack(R::c21) / h, hc31 = Pack(R::c31) / h, hc32 = Pack(R::c32) / h;
  const Pack hc41 = Pack(R::c41) / h, hc42 = Pack(R::c42) / h, hc43 = Pack(R::c43) / h;
  const Pack hc51 = Pack(R::c51) / h, hc52 = Pack(R::c52) / h, hc53 = Pack(R::c53) / h,
             hc54 = Pack(R::c54) / h;
  const Pack hc61 = Pack(R::c61) / h, hc62 = Pack(R::c62) / h, hc63 = Pack(R::c63) / h,
             hc64 = Pack(R::c64) / h, hc65 = Pack(R::c65) / h;
  const Pack hd1 = h * Pack(R::d1), hd2 = h * Pack(R::d2), hd3 = h * Pack(R::d3), hd4 = h * Pack(R::d4);
  auto& k1 = k[0];
  auto& k2 = k[1];
  auto& k3 = k[2];
  auto& k4 = k[3];
  auto& k5 = k[4];
  auto& k6 = k[5];
  for (int i = 0; i < NX; ++i) k1[i] = f0[i] + hd1 * ft[i];
  solve(k1.data());
  for (int i = 0; i < NX; ++i) ys[i] = x[i] + Pack(R::a21) * k1[i];
  f(1, t + Pack(R::c2) * h, ys.data(), fs.data());
  for (int i = 0; i < NX; ++i) k2[i] = fs[i] + hd2 * ft[i] + hc21 * k1[i];
  solve(k2.data());
  for (int i = 0; i < NX; ++i) ys[i] = x[i] + Pack(R::a31) * k1[i] + Pack(R::a32) * k2[i];
  f(2, t + Pack(R::c3) * h, ys.data(), fs.data());
  for (int i = 0; i < NX; ++i) k3[i] = fs[i] + hd3 * ft[i] + hc31 * k1[i] + hc32 * k2[i];
  solve(k3.data());
  for (int i = 0; i < NX; ++i)
    ys[i] = x[i] + Pack(R::a41) * k1[i] + Pack(R::a42) * k2[i] + Pack(R::a43) * k3[i];
  f(3, t + Pack(R::c4) * h, ys.data(), fs.data());
  for (int i = 0; i < NX; ++i) k4[i] = fs[i] + hd4 * ft[i] + hc41 * k1[i] + hc42 * k2[i] + hc43 * k3[i];
  solve(k4.data());
  for (int i = 0; i < NX; ++i)
    ys[i] = x[i] + Pack(R::a51) * k1[i] + Pack(R::a52) * k2[i] + Pack(R::a53) * k3[i] + Pack(R::a54) * k4[i];
  const Pack t1 = t + h;
  f(4, t1, ys.data(), fs.data());
  for (int i = 0; i < NX; ++i) k5[i] = fs[i] + hc51 * k1[i] + hc52 * k2[i] + hc53 * k3[i] + hc54 * k4[i];
  solve(k5.data());
  for (int i = 0; i < NX; ++i) ys[i] = ys[i] + k5[i];  // embedded (order 3) solution
  f(4, t1, ys.data(), fs.data());
  for (int i = 0; i < NX; ++i)
    k6[i] = fs[i] + hc61 * k1[i] + hc62 * k2[i] + hc63 * k3[i] + hc64 * k4[i] + hc65 * k5[i];
  solve(k6.data());

  Pack sum(0.0);
  finite = typename Pack::batch_bool_type(true);
  const Pack rtol(rtol_);
  for (int i = 0; i < NX; ++i) {
    ynew[i] = ys[i] + k6[i];
    finite = finite & xsimd::isfinite(ynew[i]);
    const Pack sk = Pack(atol[i]) + rtol * xsimd::max(xsimd::abs(x[i]), xsimd::abs(ynew[i]));
    const Pack e = k6[i] / sk;
    sum = sum + e * e;
  }
  err = xsimd::sqrt(sum / Pack(double(NX)));
  for (int i = 0; i < NX; ++i) {
    ys[i] = Pack(R::d21) * k1[i] + Pack(R::d22) * k2[i] + Pack(R::d23) * k3[i] + Pack(R::d24) * k4[i] + Pack(R::d25) * k5[i];
    fs[i] = Pack(R::d31) * k1[i] + Pack(R::d32) * k2[i] + Pack(R::d33) * k3[i] + Pack(R::d34) * k4[i] + Pack(R::d35) * k5[i];
  }
}

template <class M, class Pack = xsimd::batch<double>>
class RosenbrockBatch {
  static_assert(Model<M>, "the model contract: core/model_traits.hpp");
 public:
  using pack = Pack;
  using mask = typename Pack::batch_bool_type;
  static constexpr int L = static_cast<int>(Pack::size);  // lanes
  static constexpr int NX = M::NX, NP = M::NP, NU = M::NU > 0 ? M::NU : 1;
  static constexpr int NG = n_roots<M>(), NGA = NG > 0 ? NG : 1;

  RosenbrockBatch(const M& model, const BatchOptions& opt) : model_(model), opt_(opt) {
    opt_.validate();
    for (int i = 0; i < NX; ++i) atol_[i] = opt_.atol * M::state_scale(i);
  }

  // Integrates the jobs whose indices next() hands out (each index in [0, jobs.size()) at most
  // once; next() returns a negative value when none is left) and writes out[index]. Lanes are
  // refilled from next() as soon as their instance finishes. Numerical failures become statuses;
  // nothing here throws once the jobs are valid (observer exceptions become SolverError).
  template <class Next>
  void run(std::span<const BatchJob> jobs, std::span<SimOutcome> out, Next&& next);

  // All jobs, in order.
  void run(std::span<const BatchJob> jobs, std::span<SimOutcome> out) {
    long i = 0;
    const long n = static_cast<long>(jobs.size());
    run(jobs, out, [&] { return i < n ? i++ : -1L; });
  }

  const BatchStats& stats() const { return stats_; }

 private:
  static constexpr double uround = std::numeric_limits<double>::epsilon();
  static constexpr double safe = 0.9, fac_min = 1.0 / 6.0, fac_max = 5.0;  // 1/6 <= h/h_new <= 5

  struct Lane {
    long job = -1;       // job index in this lane; -1: ghost (no instance)
    bool ghost_ready = false;
    const BatchJob* src = nullptr;  // job whose parameters/inputs the lane computes with
    double t = 0, t_end = 0, seg_end = 0, t_seg = 0;
    double event_t = std::numeric_limits<double>::infinity();  // located zero the next step ends on
    int event_c = -1;     // which component
    int redos = 0;        // redone steps for this zero
    bool clip_event = false;  // this attempt ends on event_t (not on seg_end)
    double h = 0, h_prop = 0, h_try = 0, h_acc = 0, err_acc = 0;
    long steps = 0, acc_in_seg = 0, events = 0;
    std::array<double, NGA> g{};  // root functions at t (NG > 0)
    int n_singular = 0;
    bool clipped = false, reject = false, last_nonfinite = false;
  };

  // Dense output of lane l's last accepted step [t0, t0 + h] (rodas.f CONTRO):
  //   y(t0 + s h) = (1 - s) y0 + s (y1 + (1 - s) (c3 + s c4)).
  class LaneView final : public DenseView {
   public:
    LaneView(const RosenbrockBatch& b, int lane, double t0, double h) : b_(b), l_(lane), t0_(t0), h_(h) {}
    void state(double t, double* x) const override {
      const double s = (t - t0_) / h_;
      for (int i = 0; i < NX; ++i)
        x[i] = b_.y0_[i][l_] * (1 - s) + s * (b_.y1_[i][l_] + (1 - s) * (b_.c3_[i][l_] + s * b_.c4_[i][l_]));
    }
    void sensitivity(double, int, double*) const override {
      throw LibraryError("the batch integrator computes no sensitivities (use the CVODES integrator)");
    }
    int n_sensitivities() const override { return 0; }

   private:
    const RosenbrockBatch& b_;
    int l_;
    double t0_, h_;
  };

  void f(const Pack& t, const Pack* x, const Pack* u, Pack* dx) const {
    model_.template rhs<Pack, Pack>(t, tseg_, x, p_.data(), u, dx);
  }
  void eval_inputs(int slot, const Pack& t);
  void load(int l, long j, const BatchJob& job);
  void start_segment(int l);
  void finish(int l, SimStatus st, const std::string& msg, std::span<SimOutcome> out);
  void make_ghost(int l, int from);
  void step(std::span<SimOutcome> out);
  void decide(int l, double err, bool bad_rhs, bool singular, bool finite, std::span<SimOutcome> out);
  void lane_roots(int l, double t, const double* x, double* g) const;
  // Earliest zero of lane l's roots on its step [t_old, t_old + h] (state at the end in y1_), or
  // false. Sets ln.event_t and ln.event_c; g1 = the roots at the step's end.
  bool locate_event(int l, double t_old, double h, std::array<double, NGA>& g1);
  static double root4(double v) { return std::sqrt(std::sqrt(v)); }  // v^(1/4), cheaper than pow

  M model_;
  BatchOptions opt_;
  std::array<double, NX> atol_{};
  std::array<Lane, L> lanes_{};
  BatchStats stats_{};

  // Structure of arrays [variable][lane] for everything scalar code reads per lane.
  alignas(64) double x_[NX][L] = {};   // state at the lane's time t
  alignas(64) double p_soa_[NP][L] = {};
  alignas(64) double y0_[NX][L] = {}, y1_[NX][L] = {}, c3_[NX][L] = {}, c4_[NX][L] = {};  // dense output
  alignas(64) double tmp_[8][L] = {};  // scalar <-> pack staging

  // Pack work arrays of one step.
  Pack t_{}, h_{}, tseg_{};
  std::array<Pack, NP> p_{};
  std::array<Dual<Pack>, NP> pd_{};
  std::array<std::array<Pack, NU>, 6> u_{};  // inputs at t, t+c2 h, t+c3 h, t+c4 h, t+h, t+delta
  std::array<Pack, NX> x_p_{}, f0_{}, ft_{}, ys_{}, fs_{}, ynew_{};
  std::array<std::array<Pack, NX>, 6> k_{};
  std::array<Dual<Pack>, NX> xd_{}, dxd_{};
  LaneLU<Pack, NX> lu_{};
};

// ---- implementation -------------------------------------------------------------------------

template <class M, class Pack>
template <class Next>
void RosenbrockBatch<M, Pack>::run(std::span<const BatchJob> jobs, std::span<SimOutcome> out, Next&& next) {
  validate_jobs<M>(jobs);
  if (out.size() < jobs.size()) throw InputError("RosenbrockBatch::run: fewer outcomes than jobs");
  lanes_.fill(Lane{});
  bool exhausted = false;
  for (;;) {
    for (int l = 0; l < L; ++l)
      while (lanes_[l].job < 0 && !exhausted) {
        const long j = next();
        if (j < 0 || j >= static_cast<long>(jobs.size())) {
          exhausted = true;
          break;
        }
        load(l, j, jobs[static_cast<size_t>(j)]);
      }
    int first = -1;
    for (int l = 0; l < L && first < 0; ++l)
      if (lanes_[l].job >= 0) first = l;
    if (first < 0) break;
    for (int l = 0; l < L; ++l)
      if (lanes_[l].job < 0 && !lanes_[l].ghost_ready) make_ghost(l, first);
    step(out);
  }
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::load(int l, long j, const BatchJob& job) {
  Lane& ln = lanes_[l];
  ln = Lane{};
  ln.job = j;
  ln.src = &job;
  std::array<double, NX> x{};
  if (job.x0.empty())
    model_.template initial_state<double>(job.params.data(), x.data());
  else
    std::copy(job.x0.begin(), job.x0.end(), x.begin());
  for (int i = 0; i < NX; ++i) x_[i][l] = x[i];
  for (int k = 0; k < NP; ++k) p_soa_[k][l] = job.params[k];
  ln.t = job.t0;
  ln.t_end = job.t_end;
  ln.h = opt_.h_init;
  if constexpr (NG > 0) lane_roots(l, ln.t, x.data(), ln.g.data());
  start_segment(l);
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::lane_roots(int l, double t, const double* x, double* g) const {
  double u[NU] = {};
  const BatchJob& job = *lanes_[l].src;
  if constexpr (M::NU > 0) job.inputs->eval(t, u);
  model_.roots(t, x, job.params.data(), u, g);
}

// See the header ("Valve events").
template <class M, class Pack>
bool RosenbrockBatch<M, Pack>::locate_event(int l, double t_old, double h, std::array<double, NGA>& g1) {
  Lane& ln = lanes_[l];
  const double t1 = t_old + h;
  std::array<double, NX> x;
  for (int i = 0; i < NX; ++i) x[i] = y1_[i][l];
  std::array<double, NGA> gm{};
  lane_roots(l, t1, x.data(), g1.data());
  const LaneView view(*this, l, t_old, h);
  const double ttol = 100 * uround * std::max(std::abs(t1), std::abs(h));
  auto g_at = [&](double t, int c) {
    view.state(t, x.data());
    lane_roots(l, t, x.data(), gm.data());
    return gm[c];
  };
  double t_root = t1;
  int which = -1;
  for (int c = 0; c < NG; ++c) {
    const double g0 = ln.g[c];
    if (g0 == 0 || g1[c] == 0 || (g0 < 0) == (g1[c] < 0)) continue;
    double a = t_old, ga = g0, b = t1, gb = g1[c];
    int side = 0;
    for (int it = 0; it < 100 && b - a > ttol; ++it) {  // Illinois: b always on the new side
      double tm = b - gb * (b - a) / (gb - ga);
      tm = std::min(std::max(tm, a + 0.5 * ttol), b - 0.5 * ttol);
      const double g = g_at(tm, c);
      if (g == 0) {
        b = tm;
        break;
      }
      if ((g < 0) == (gb < 0)) {
        b = tm;
        gb = g;
        if (side == -1) ga *= 0.5;
        side = -1;
      } else {
        a = tm;
        ga = g;
        if (side == 1) gb *= 0.5;
        side = 1;
      }
    }
    if (b < t_root) {
      t_root = b;
      which = c;
    }
  }
  if (which < 0 || !(t_root < t1 - ttol) || !(t_root > t_old + ttol)) return false;
  ln.event_t = t_root;
  ln.event_c = which;
  return true;
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::start_segment(int l) {
  Lane& ln = lanes_[l];
  ln.seg_end = std::min(model_.next_breakpoint(ln.t, ln.src->params.data()), ln.t_end);
  ln.t_seg = 0.5 * (ln.t + ln.seg_end);
  ln.acc_in_seg = 0;
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::make_ghost(int l, int from) {
  Lane& ln = lanes_[l];
  ln = lanes_[from];
  ln.job = -1;
  ln.ghost_ready = true;
  for (int i = 0; i < NX; ++i) x_[i][l] = x_[i][from];
  for (int k = 0; k < NP; ++k) p_soa_[k][l] = p_soa_[k][from];
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::finish(int l, SimStatus st, const std::string& msg, std::span<SimOutcome> out) {
  Lane& ln = lanes_[l];
  SimOutcome& o = out[static_cast<size_t>(ln.job)];
  o.status = st;
  o.message = msg;
  o.t_reached = ln.t;
  o.steps = ln.steps;
  o.restarts = ln.events;
  o.x_end.resize(NX);
  for (int i = 0; i < NX; ++i) o.x_end[i] = x_[i][l];
  ln.job = -1;
  ln.ghost_ready = false;
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::eval_inputs(int slot, const Pack& t) {
  if constexpr (M::NU > 0) {
    t.store_aligned(tmp_[0]);
    alignas(64) double u[NU][L];
    for (int l = 0; l < L; ++l) {
      double ul[NU];
      lanes_[l].src->inputs->eval(tmp_[0][l], ul);
      for (int c = 0; c < NU; ++c) u[c][l] = ul[c];
    }
    for (int c = 0; c < NU; ++c) u_[slot][c] = Pack::load_aligned(u[c]);
  } else {
    (void)slot;
    (void)t;
  }
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::step(std::span<SimOutcome> out) {
  using R = Rodas4;
  ++stats_.iterations;
  stats_.lane_slots += L;
  // Per-lane step of this attempt: the proposal, limited by h_max, stretched or clipped so that
  // it ends exactly on the segment end when it would come within 0.01 % of it.
  for (int l = 0; l < L; ++l) {
    Lane& ln = lanes_[l];
    double h = ln.h;
    if (opt_.h_max > 0) h = std::min(h, opt_.h_max);
    ln.h_prop = h;
    const double stop = std::min(ln.seg_end, ln.event_t);
    ln.clipped = ln.t + 1.0001 * h >= stop;
    ln.clip_event = ln.clipped && ln.event_t < ln.seg_end;
    if (ln.clipped) h = stop - ln.t;
    ln.h_try = h;
    tmp_[0][l] = ln.t;
    tmp_[1][l] = h;
    tmp_[2][l] = ln.t_seg;
  }
  t_ = Pack::load_aligned(tmp_[0]);
  h_ = Pack::load_aligned(tmp_[1]);
  tseg_ = Pack::load_aligned(tmp_[2]);
  for (int i = 0; i < NX; ++i) x_p_[i] = Pack::load_aligned(x_[i]);
  for (int k = 0; k < NP; ++k) {
    p_[k] = Pack::load_aligned(p_soa_[k]);
    pd_[k] = Dual<Pack>(p_[k]);
  }
  const Pack delta = xsimd::sqrt(Pack(uround) * xsimd::max(Pack(1e-5), xsimd::abs(t_)));
  eval_inputs(0, t_);
  eval_inputs(1, t_ + Pack(R::c2) * h_);
  eval_inputs(2, t_ + Pack(R::c3) * h_);
  eval_inputs(3, t_ + Pack(R::c4) * h_);
  eval_inputs(4, t_ + h_);
  eval_inputs(5, t_ + delta);

  // Exact Jacobian, one column per dual evaluation; the value part of column 0 is f(t, x).
  mask bad(false);
  for (int j = 0; j < NX; ++j) {
    for (int i = 0; i < NX; ++i) xd_[i] = Dual<Pack>(x_p_[i], Pack(i == j ? 1.0 : 0.0));
    model_.template rhs<Dual<Pack>, Pack>(t_, tseg_, xd_.data(), pd_.data(), u_[0].data(), dxd_.data());
    for (int i = 0; i < NX; ++i) {
      lu_.a[i * NX + j] = dxd_[i].d;
      bad = bad | !xsimd::isfinite(dxd_[i].d);
    }
    if (j == 0)
      for (int i = 0; i < NX; ++i) {
        f0_[i] = dxd_[i].v;
        bad = bad | !xsimd::isfinite(f0_[i]);
      }
  }
  // f_t by a forward difference (see the header).
  f(t_ + delta, x_p_.data(), u_[5].data(), fs_.data());
  for (int i = 0; i < NX; ++i) ft_[i] = (fs_[i] - f0_[i]) / delta;
  // Iteration matrix W = I / (gamma h) - J, factorised lane-wise.
  const Pack fac = Pack(1.0) / (h_ * Pack(R::gamma));
  for (int i = 0; i < NX; ++i)
    for (int j = 0; j < NX; ++j) lu_.a[i * NX + j] = (i == j ? fac : Pack(0.0)) - lu_.a[i * NX + j];
  const mask singular = lu_.factor();

  Pack err;
  mask finite;
  rodas4_stages<Pack, NX>(
      t_, h_, x_p_, f0_, ft_,
      [&](int slot, const Pack& t, const Pack* y, Pack* dy) { f(t, y, u_[slot].data(), dy); },
      [&](Pack* v) { lu_.solve(v); }, atol_, opt_.rtol, k_, ys_, fs_, ynew_, err, finite);
  for (int i = 0; i < NX; ++i) {
    x_p_[i].store_aligned(y0_[i]);
    ynew_[i].store_aligned(y1_[i]);
    ys_[i].store_aligned(c3_[i]);  // rodas4_stages leaves the dense-output coefficients in ys, fs
    fs_[i].store_aligned(c4_[i]);
  }
  err.store_aligned(tmp_[3]);
  xsimd::select(bad, Pack(1.0), Pack(0.0)).store_aligned(tmp_[4]);
  xsimd::select(singular, Pack(1.0), Pack(0.0)).store_aligned(tmp_[5]);
  xsimd::select(finite, Pack(1.0), Pack(0.0)).store_aligned(tmp_[6]);
  for (int l = 0; l < L; ++l)
    if (lanes_[l].job >= 0) decide(l, tmp_[3][l], tmp_[4][l] != 0, tmp_[5][l] != 0, tmp_[6][l] != 0, out);
}

template <class M, class Pack>
void RosenbrockBatch<M, Pack>::decide(int l, double err, bool bad_rhs, bool singular, bool finite,
                                       std::span<SimOutcome> out) {
  Lane& ln = lanes_[l];
  ++stats_.attempts;
  const double h = ln.h_try;
  if (bad_rhs) {
    finish(l, SimStatus::NonFinite, "right-hand side or Jacobian non-finite at t=" + significant(ln.t, 9) + " s", out);
    return;
  }
  if (singular || !finite || !std::isfinite(err) || err > 1.0) {  // reject
    ++stats_.rejected;
    ln.reject = true;
    ln.last_nonfinite = !singular && (!finite || !std::isfinite(err));
    if (singular) {
      ln.h = 0.5 * h;
      if (++ln.n_singular >= 5) {
        finish(l, SimStatus::StepCollapse, "iteration matrix repeatedly singular at t=" + significant(ln.t, 9) + " s", out);
        return;
      }
    } else if (ln.last_nonfinite) {
      ln.h = h * fac_min;  // shrink as far as the controller ever does
    } else {
      ln.h = h / std::max(fac_min, std::min(fac_max, root4(err) / safe));
    }
    if (ln.h < opt_.h_min || 0.1 * ln.h <= std::abs(ln.t) * uround)
      finish(l, ln.last_nonfinite ? SimStatus::NonFinite : SimStatus::StepCollapse,
             std::string(ln.last_nonfinite ? "state became non-finite; " : "") + "step size " + significant(ln.h, 9) +
                 " s fell below h_min=" + significant(opt_.h_min, 9) + " s at t=" + significant(ln.t, 9) + " s",
             out);
    return;
  }
  // Accepted, unless a root function changed sign inside: then redo it to end on the zero.
  std::array<double, NGA> g1{};
  if constexpr (NG > 0) {
    // A redone step that still crosses the zero locates it again, closer (at most 4 redos).
    const bool may_locate = !ln.clip_event || ln.redos < 4;
    if (!may_locate) {
      std::array<double, NX> x;
      for (int i = 0; i < NX; ++i) x[i] = y1_[i][l];
      lane_roots(l, ln.t + h, x.data(), g1.data());
    } else if (locate_event(l, ln.t, h, g1)) {
      ++ln.redos;
      ++stats_.redone;
      return;  // ln.h unchanged: the redo is clipped to the zero
    }
  }
  ++stats_.accepted;
  double fac = std::max(fac_min, std::min(fac_max, root4(err) / safe));
  if (ln.acc_in_seg > 0) {  // Gustafsson's predictive controller (rodas.f PRED)
    double fg = (ln.h_acc / h) * root4(err * err / ln.err_acc) / safe;
    fac = std::max(fac, std::max(fac_min, std::min(fac_max, fg)));
  }
  double h_new = h / fac;
  if (ln.reject) h_new = std::min(h_new, h);
  if (ln.clipped) h_new = std::max(h_new, ln.h_prop);  // a clipped step says nothing against the proposal
  if (ln.clip_event) ln.acc_in_seg = -1;  // a restart: no step history across the kink (0 below)
  ln.h_acc = h;
  ln.err_acc = std::max(1e-2, err);
  ++ln.acc_in_seg;
  ln.reject = false;
  ln.n_singular = 0;
  ln.last_nonfinite = false;
  ln.h = h_new;
  const double t_old = ln.t;
  ln.t = ln.clipped ? (ln.clip_event ? ln.event_t : ln.seg_end) : ln.t + h;
  ++ln.steps;
  for (int i = 0; i < NX; ++i) x_[i][l] = y1_[i][l];
  if constexpr (NG > 0) {
    if (ln.clip_event) {
      // Short of the zero (it was located on a step across the kink, to that step's accuracy):
      // the next step crosses it within a short distance and locates it again, more closely.
      const int c = ln.event_c;
      if (g1[c] == 0 || (g1[c] < 0) != (ln.g[c] < 0)) ++ln.events;
      ln.event_t = std::numeric_limits<double>::infinity();
      ln.event_c = -1;
      ln.redos = 0;
    }
    ln.g = g1;
  }

  {  // the plausibility rule, as CVODES applies it (core/model_traits.hpp)
    double xl[NX], pl[NP];
    for (int i = 0; i < NX; ++i) xl[i] = x_[i][l];
    for (int k = 0; k < NP; ++k) pl[k] = p_soa_[k][l];
    if (std::string why = implausible_state<M>(xl, pl); !why.empty()) {
      finish(l, SimStatus::Implausible, why + " at t=" + significant(ln.t, 9) + " s", out);
      return;
    }
  }
  bool go_on = true;
  try {
    LaneView view(*this, l, t_old, h);
    for (Observer* o : ln.src->observers) go_on = o->on_step(t_old, ln.t, ln.t_seg, view) && go_on;
  } catch (const std::exception& e) {
    finish(l, SimStatus::SolverError, std::string("observer failed at t=") + significant(ln.t, 9) + " s: " + e.what(), out);
    return;
  }
  if (!go_on || ln.t >= ln.t_end) {
    finish(l, SimStatus::Ok, "", out);
    return;
  }
  if (ln.steps >= opt_.max_steps) {
    finish(l, SimStatus::TooManySteps,
           "step budget max_steps=" + std::to_string(opt_.max_steps) + " exhausted at t=" + significant(ln.t, 9) + " s", out);
    return;
  }
  if (ln.clipped && !ln.clip_event) start_segment(l);
}

}  // namespace cvsid::batch
