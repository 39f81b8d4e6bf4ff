// The fit kernel: one instance and its parameter perturbations integrated in the lanes of one
// SIMD pack that share ONE step sequence and ONE event sequence, so that differences across
// lanes are derivatives of the discretised solution (internal numerical differentiation,
// H. G. Bock, "Numerical treatment of inverse problems in chemical reaction kinetics", 1981):
// smooth in the parameters, free of the tolerance noise that differences of independent
// adaptive runs carry.
//
// Method: RODAS4 as in core/batch/rosenbrock.hpp (Hairer & Wanner 1996, sec. IV.7), with
//   - one step size for the group: accept/reject on the largest lane error, the next step from
//     that error (Hairer-Wanner controller with Gustafsson's predictive correction);
//   - held modes: the model's discrete states (model D: the four valves, systole, beat index;
//     ClosedLoop::rhs_held) are fixed during a step and switched only at located events, so no
//     step straddles a kink and the right-hand side is smooth on every step;
//   - events located per lane: when any lane's event function turns negative on a step, the
//     group's earliest event (component c) is chosen and EVERY lane locates its own zero of
//     component c on its dense output (Illinois regula falsi; extrapolated slightly past the
//     step end for a lane whose zero lies just beyond it); the step is redone with each lane
//     ending on its own zero, and component c switches in every lane. The event time therefore
//     depends smoothly on each lane's parameters, and since the right-hand side is continuous
//     at every event of model D, the differences already contain the event-time derivative;
//   - input knots (the piecewise-linear HR / workload samples, common to all lanes) and the
//     end time are breakpoints every lane lands on exactly;
//   - the Jacobian df/dx exact from dual numbers, compressed: columns that share no row are
//     seeded together (greedy colouring of the sparsity pattern found on the first run), so
//     model D's 20 columns cost a handful of dual evaluations;
//   - the linear systems solved by a sparse LU without pivoting on that pattern in a
//     minimum-degree order (factor_w, solve_w).
// Lane 0 holds the nominal instance; lanes 1.. the perturbed ones; unused lanes are frozen
// copies of lane 0 whose results are discarded. The lanes should stay close (a fit's
// perturbations): each lane's zero of an event is sought within a quarter step past the group's
// step (a lane without one there ends the step with the group and switches on its own event
// function); lanes that reach an input knot first wait there for the others. Observers see each lane's accepted steps through
// a scalar DenseView, as with the other integrators.
//
// A failure of any lane (non-finite state, step collapse, step budget, observer error) stops the
// group with that status: the derivatives need every lane.
//
// Model concept: the held-mode form (ClosedLoop: NH, NE, held_init, events, switch_held,
// rhs_held), plus NX, NP, NU, state_scale and initial_state. No I/O or threads; one object per
// thread.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <limits>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/batch/rosenbrock.hpp"
#include "core/batch/simd.hpp"
#include "core/batch/sparse_lu_plan.hpp"
#include "core/dual.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
#include "core/inputs.hpp"
#include "core/observer.hpp"
#include "core/status.hpp"

namespace cvsid::batch {

// Models with held modes (see the header).
template <class M>
concept HeldModeModel = requires(const M& m, double t, const double* x, const double* p, const double* u,
                                 double* h, double* g) {
  { M::NH } -> std::convertible_to<int>;
  { M::NE } -> std::convertible_to<int>;
  m.held_init(t, x, p, u, h);
  m.template events<double>(t, x, p, u, h, g);
  M::switch_held(0, h);
};

// Work counters of one GroupRodas (summed over runs).
struct GroupStats {
  long attempts = 0, accepted = 0, rejected = 0, redone = 0, events = 0, jac_evals = 0;
};

template <HeldModeModel M, class Pack = KernelPack>
class GroupRodas {
 public:
  static constexpr int L = static_cast<int>(Pack::size);
  static constexpr int NX = M::NX, NP = M::NP, NU = M::NU > 0 ? M::NU : 1, NH = M::NH, NE = M::NE;
  using mask = typename Pack::batch_bool_type;

  GroupRodas(const M& model, const BatchOptions& opt) : model_(model), opt_(opt) {
    opt_.validate();
    for (int i = 0; i < NX; ++i) atol_[i] = opt_.atol * M::state_scale(i);
  }

  // Integrates lane_params.size() (1..L) instances sharing the inputs from t0 to t_end, each
  // from x0[l] (x0 empty: the model's initial state), its held states those the state implies;
  // observers[l] see lane l's steps (may be fewer than lanes). x_end is lane 0's.
  SimOutcome run(std::span<const std::vector<double>> lane_params, const InputSignals* inputs, double t0,
                 double t_end, std::span<const std::vector<Observer*>> observers,
                 std::span<const std::vector<double>> x0 = {});

  // With isolation on (batches of independent instances: run_lanes in core/batch/run_batch.hpp),
  // an instance whose integration fails (non-finite values, the plausible band, a singular
  // iteration matrix, a step it drives below h_min, its observer throwing) retires from the
  // group with its own outcome, its lane turns into a copy of a live one, and the others go on.
  // Off (fits: the lanes are one instance and its perturbations), any lane's failure ends the run.
  void isolate_failures(bool on) { isolate_ = on; }
  // Per lane holding an instance: its outcome of the last run (its own status, t_reached, x_end).
  const std::vector<SimOutcome>& lane_outcomes() const { return lane_out_; }

  const GroupStats& stats() const { return stats_; }
  // First step of the next runs (0: BatchOptions::h_init), and the step size the last run
  // would have taken next: a caller that integrates one stretch after another (the envelope,
  // core/batch/envelope.hpp) starts each where the last left off instead of at h_init again.
  void set_first_step(double h) { first_step_ = h; }
  double next_step() const { return next_step_; }
  // Structure found on the first run: Jacobian colours (dual evaluations per step), non-zeros
  // of J and of the filled LU factors (of NX * NX).
  int colours() const { return n_colours_; }
  int jacobian_nonzeros() const { return static_cast<int>(jac_pos_.size()); }
  int lu_nonzeros() const { return static_cast<int>(lu_nz_.size()); }

 private:
  static constexpr double uround = std::numeric_limits<double>::epsilon();
  static constexpr double safe = 0.9, fac_min = 1.0 / 6.0, fac_max = 5.0;

  class LaneView final : public DenseView {
   public:
    LaneView(const GroupRodas& g, int lane, double t0, double h) : g_(g), l_(lane), t0_(t0), h_(h) {}
    void state(double t, double* x) const override { g_.dense(l_, (t - t0_) / h_, x); }
    void sensitivity(double, int, double*) const override {
      throw LibraryError("the fit kernel gives derivatives as lane differences, not sensitivities");
    }
    int n_sensitivities() const override { return 0; }

   private:
    const GroupRodas& g_;
    int l_;
    double t0_, h_;
  };

  // RODAS4 dense output of lane l's last step at fraction s (s > 1 extrapolates).
  void dense(int l, double s, double* x) const {
    for (int i = 0; i < NX; ++i)
      x[i] = y0_[i][l] * (1 - s) + s * (y1_[i][l] + (1 - s) * (c3_[i][l] + s * c4_[i][l]));
  }
  void lane_events(int l, double t, const double* x, double* g) const {
    double u[NU] = {};
    if constexpr (M::NU > 0) inputs_->eval(t, u);
    model_.template events<double>(t, x, params_[l].data(), u, held_[l].data(), g);
  }
  void find_pattern();
  void attempt();
  // Zeros of event c on the lanes' last steps, as fractions of each lane's step in
  // (0, s_max[l]], for the lanes in `want`; NaN where none is bracketed there (the value at the
  // step start is g_[l][c]). All lanes iterate together, one pack evaluation of the dense
  // output and the event functions per iteration: locating lane by lane was a seventh of the
  // kernel's time.
  std::array<double, L> locate(int c, const std::array<bool, L>& want, const std::array<double, L>& s_max) const;
  double next_knot(double t) const;

  M model_;
  BatchOptions opt_;
  std::array<double, NX> atol_{};
  GroupStats stats_{};
  double first_step_ = 0, next_step_ = 0;
  const InputSignals* inputs_ = nullptr;
  int n_lanes_ = 0;  // lanes holding an instance
  bool isolate_ = false;
  std::array<bool, L> live_{};  // holds an instance that has not failed (run())
  std::vector<SimOutcome> lane_out_;
  std::array<std::vector<double>, L> params_;
  std::array<std::array<double, NH>, L> held_{};
  std::array<std::array<double, NE>, L> g_{};  // event functions at the lane's t
  std::array<double, L> t_{}, h_lane_{};
  // The inputs' linear piece of the last attempt (every lane's step lies in it): y_a + slope (t - t_a).
  std::array<double, NU> in_ya_{}, in_ta_{}, in_slope_{};
  double t_ref_ = 0;  // time of a lane that is not waiting at a breakpoint (attempt's input piece)
  // Jacobian colouring: colour_of_[j], and for each (row i, colour k) the column it belongs to.
  bool have_pattern_ = false;
  bool jac_current_ = false;  // jd_, f0_, ft_ belong to the current t_, x_, held_ (attempt())
  int n_colours_ = 0;
  std::array<int, NX> colour_of_{};
  std::array<std::array<int, NX>, NX> col_of_{};  // [k][i] column of colour k touching row i, -1 none
  // Sparse LU of W = I / (gamma h) - J without pivoting, in a minimum-degree order: W is
  // dominated by its diagonal at the step sizes the error control allows (a passive network's
  // Jacobian plus a weak, slow reflex loop), so no pivot is needed; a lane whose pivot vanishes
  // is reported singular and its step halved. plan_ holds the order (plan_.perm[r] is the
  // state of row/column r), the filled pattern and the substitutions; the lists hold the entries
  // of the filled pattern, row-major [r * NX + c].
  std::vector<int> jac_pos_;     // for each state entry (i, j) of J's pattern: its position (r, c), packed
  std::vector<int> jac_src_;     // ... and the (colour k, row i) it is read from: k * NX + i
  std::vector<int> lu_nz_;       // every filled (r, c), r * NX + c (zeroed before each assembly)
  std::array<std::vector<int>, NX> below_, right_;  // per pivot k: rows r > k, columns c > k
  LuPlan<NX> plan_{};
  // A model that declares its Jacobian pattern (bit j of kJacobianRows[i]: dx_i depends on x_j)
  // has its plan compiled in and the solve unrolled (core/batch/sparse_lu_plan.hpp).
  static constexpr bool kStaticPattern = requires { M::kJacobianRows; };
  static constexpr LuPlan<NX> static_plan() {
    if constexpr (kStaticPattern) return plan_lu<NX>(pattern_of_rows<NX>(M::kJacobianRows));
    else return LuPlan<NX>{};
  }
  static constexpr LuPlan<NX> kPlan = static_plan();
  template <std::size_t... R, std::size_t... F, std::size_t... B>
  [[gnu::always_inline]] inline void solve_unrolled(Pack* b, std::index_sequence<R...>, std::index_sequence<F...>,
                                                    std::index_sequence<B...>) const;
  template <std::size_t... I>
  [[gnu::always_inline]] inline void factor_unrolled(std::index_sequence<I...>);
  alignas(64) std::array<Pack, NX * NX> w_{};
  std::array<Pack, NX> w_inv_{};
  void factor_w();
  void solve_w(Pack* b) const;

  alignas(64) double x_[NX][L] = {};
  alignas(64) double p_soa_[NP][L] = {};
  alignas(64) double hd_soa_[NH][L] = {};
  alignas(64) double y0_[NX][L] = {}, y1_[NX][L] = {}, c3_[NX][L] = {}, c4_[NX][L] = {};
  alignas(64) double tmp_[8][L] = {};

  Pack tp_{}, hp_{};
  std::array<Pack, NP> p_{};
  std::array<Dual<Pack>, NP> pd_{};
  std::array<Pack, NH> hm_{};
  std::array<std::array<Pack, NU>, 6> u_{};
  std::array<Pack, NX> x_p_{}, f0_{}, ft_{}, ys_{}, fs_{}, ynew_{};
  std::array<std::array<Pack, NX>, 6> k_{};
  std::array<Dual<Pack>, NX> xd_{}, dxd_{};
  std::array<Pack, NX * NX> jd_{};  // compressed Jacobian [colour][row]
  Pack err_{};
  mask bad_{}, singular_{}, finite_{};
};

// ---- implementation -------------------------------------------------------------------------

// Sparsity of df/dx from dense dual Jacobians at a few scattered states (systole, every valve
// open and closed, non-zero flows: no entry is zero there by accident), then a greedy colouring
// of the columns (two columns share a colour when no row has both).
template <HeldModeModel M, class Pack>
void GroupRodas<M, Pack>::find_pattern() {
  Pattern<NX> nz{};
  bool finite_probe = true;
  const std::vector<double>& p = params_[0];
  std::array<double, NX> x0{};
  model_.template initial_state<double>(p.data(), x0.data());
  double u[NU] = {};
  if constexpr (M::NU > 0) inputs_->eval(t_[0], u);
  for (int probe = 0; probe < 4; ++probe) {
    std::array<Dual<double>, NX> xd, dxd;
    std::array<Dual<double>, NP> pd;
    for (int k = 0; k < NP; ++k) pd[k] = Dual<double>(p[k]);
    std::array<double, NH> held{};
    for (int k = 0; k < NH; ++k) held[k] = (probe + k) % 2;  // valves open and closed across probes
    std::array<double, NX> xs = x0;
    for (int i = 0; i < NX; ++i) {
      const double f = 1.0 + 0.1 * std::sin(1.7 * i + 2.3 * probe);
      xs[i] = x0[i] != 0 ? x0[i] * f : f * 1e-5 * M::state_scale(i);
    }
    if constexpr (requires { M::kSystole; }) {
      held[M::kSystole] = 1;
      held[M::kBeat] = 0;
      xs[M::phi] = 0.1 + 0.05 * probe;  // inside systole
    }
    for (int j = 0; j < NX; ++j) {
      for (int i = 0; i < NX; ++i) xd[i] = Dual<double>(xs[i], i == j ? 1.0 : 0.0);
      model_.template rhs_held<Dual<double>, double>(t_[0], xd.data(), pd.data(), u, held.data(), dxd.data());
      for (int i = 0; i < NX; ++i) {
        if (dxd[i].d != 0 || !std::isfinite(dxd[i].d)) nz[i][j] = true;
        finite_probe = finite_probe && std::isfinite(dxd[i].d);
      }
    }
  }
  if constexpr (kStaticPattern) {
    // The declared pattern is the one used (its plan is compiled in); a probe that finds an
    // entry outside it means the declaration is wrong. A probe at non-finite parameters says
    // nothing (every entry looks non-zero) and the run fails on its own.
    const Pattern<NX> declared = pattern_of_rows<NX>(M::kJacobianRows);
    for (int i = 0; i < NX && finite_probe; ++i)
      for (int j = 0; j < NX; ++j)
        if (nz[i][j] && !declared[i][j])
          throw LibraryError(std::string("fit kernel: model ") + std::string(M::name) + "'s dx" + std::to_string(i) +
                             "/dx" + std::to_string(j) + " is non-zero but not in its declared Jacobian pattern");
    nz = declared;
  }
  n_colours_ = 0;
  for (auto& row : col_of_) row.fill(-1);
  for (int j = 0; j < NX; ++j) {
    int k = 0;
    for (;; ++k) {
      bool clash = false;
      for (int i = 0; i < NX && !clash; ++i) clash = nz[i][j] && k < n_colours_ && col_of_[k][i] >= 0;
      if (!clash) break;
    }
    colour_of_[j] = k;
    n_colours_ = std::max(n_colours_, k + 1);
    for (int i = 0; i < NX; ++i)
      if (nz[i][j]) col_of_[k][i] = j;
  }
  plan_ = plan_lu<NX>(nz);  // with a declared pattern: kPlan, the plan the unrolled code uses
  const std::array<int, NX>& pos = plan_.pos;
  const Pattern<NX>& f = plan_.filled;
  jac_pos_.clear();
  jac_src_.clear();
  lu_nz_.clear();
  for (int i = 0; i < NX; ++i)
    for (int j = 0; j < NX; ++j)
      if (nz[i][j]) {
        jac_pos_.push_back(pos[i] * NX + pos[j]);
        jac_src_.push_back(colour_of_[j] * NX + i);
      }
  for (int k = 0; k < NX; ++k) {
    below_[k].clear();
    right_[k].clear();
    for (int r = k + 1; r < NX; ++r) {
      if (f[r][k]) below_[k].push_back(r);
      if (f[k][r]) right_[k].push_back(r);
    }
    for (int c = 0; c < NX; ++c)
      if (f[k][c]) lu_nz_.push_back(k * NX + c);
  }
  have_pattern_ = true;
}

template <HeldModeModel M, class Pack>
template <std::size_t... I>
void GroupRodas<M, Pack>::factor_unrolled(std::index_sequence<I...>) {
  auto op = [this]<std::size_t J>(std::integral_constant<std::size_t, J>) {
    constexpr FactorOp o = kPlan.factor[J];
    if constexpr (o.kind == FactorOp::kInverse) w_inv_[o.k] = Pack(1.0) / w_[o.a];
    else if constexpr (o.kind == FactorOp::kScale) w_[o.a] = w_[o.a] * w_inv_[o.k];
    else w_[o.a] = w_[o.a] - w_[o.b] * w_[o.c];
  };
  (op(std::integral_constant<std::size_t, I>{}), ...);
}

template <HeldModeModel M, class Pack>
void GroupRodas<M, Pack>::factor_w() {
  if constexpr (kStaticPattern) {
    factor_unrolled(std::make_index_sequence<kPlan.n_factor>{});
    return;
  }
  for (int k = 0; k < NX; ++k) {
    const Pack inv = Pack(1.0) / w_[k * NX + k];
    w_inv_[k] = inv;
    for (int r : below_[k]) {
      const Pack l = w_[r * NX + k] * inv;
      w_[r * NX + k] = l;
      for (int c : right_[k]) w_[r * NX + c] = w_[r * NX + c] - l * w_[k * NX + c];
    }
  }
}

template <HeldModeModel M, class Pack>
void GroupRodas<M, Pack>::solve_w(Pack* b) const {
  if constexpr (kStaticPattern) {
    solve_unrolled(b, std::make_index_sequence<NX>{}, std::make_index_sequence<kPlan.n_fwd>{},
                   std::make_index_sequence<kPlan.n_back>{});
    return;
  }
  std::array<Pack, NX> v;
  for (int r = 0; r < NX; ++r) v[r] = b[plan_.perm[r]];
  for (int i = 0; i < plan_.n_fwd; ++i) {
    const SubstOp o = plan_.fwd[i];
    v[o.r] = v[o.r] - w_[o.w] * v[o.k];
  }
  for (int i = 0; i < plan_.n_back; ++i) {
    const SubstOp o = plan_.back[i];
    v[o.r] = o.r == o.k ? v[o.k] * w_inv_[o.k] : v[o.r] - w_[o.w] * v[o.k];
  }
  for (int r = 0; r < NX; ++r) b[plan_.perm[r]] = v[r];
}

template <HeldModeModel M, class Pack>
template <std::size_t... R, std::size_t... F, std::size_t... B>
void GroupRodas<M, Pack>::solve_unrolled(Pack* b, std::index_sequence<R...>, std::index_sequence<F...>,
                                         std::index_sequence<B...>) const {
  std::array<Pack, NX> v;
  ((v[R] = b[kPlan.perm[R]]), ...);
  ((v[kPlan.fwd[F].r] = v[kPlan.fwd[F].r] - w_[kPlan.fwd[F].w] * v[kPlan.fwd[F].k]), ...);
  ((v[kPlan.back[B].r] = kPlan.back[B].r == kPlan.back[B].k
                             ? v[kPlan.back[B].k] * w_inv_[kPlan.back[B].k]
                             : v[kPlan.back[B].r] - w_[kPlan.back[B].w] * v[kPlan.back[B].k]),
   ...);
  ((b[kPlan.perm[R]] = v[R]), ...);
}

template <HeldModeModel M, class Pack>
double GroupRodas<M, Pack>::next_knot(double t) const {
  double b = std::numeric_limits<double>::infinity();
  if constexpr (M::NU > 0)
    for (const PiecewiseLinear& ch : inputs_->channels) {
      auto it = std::upper_bound(ch.t.begin(), ch.t.end(), t);
      if (it != ch.t.end()) b = std::min(b, *it);
    }
  return b;
}

template <HeldModeModel M, class Pack>
std::array<double, GroupRodas<M, Pack>::L> GroupRodas<M, Pack>::locate(int c, const std::array<bool, L>& want,
                                                                      const std::array<double, L>& s_max) const {
  auto g_at = [&](const Pack& s) {
    std::array<Pack, NX> x;
    for (int i = 0; i < NX; ++i) {
      const Pack y0 = Pack::load_aligned(y0_[i]), y1 = Pack::load_aligned(y1_[i]);
      const Pack c3 = Pack::load_aligned(c3_[i]), c4 = Pack::load_aligned(c4_[i]);
      x[i] = y0 * (Pack(1.0) - s) + s * (y1 + (Pack(1.0) - s) * (c3 + s * c4));
    }
    const Pack t = tp_ + s * hp_;
    std::array<Pack, NU> u{};
    if constexpr (M::NU > 0)
      for (int k = 0; k < NU; ++k) u[k] = Pack(in_ya_[k]) + Pack(in_slope_[k]) * (t - Pack(in_ta_[k]));
    std::array<Pack, NE> g;
    model_.template events<Pack>(t, x.data(), p_.data(), u.data(), hm_.data(), g.data());
    return g[c];
  };
  alignas(64) double buf[3][L];
  for (int l = 0; l < L; ++l) {
    buf[0][l] = g_[l][c];
    buf[1][l] = s_max[l];
    buf[2][l] = want[l] ? 1.0 : 0.0;
  }
  Pack a(0.0), ga = Pack::load_aligned(buf[0]), b = Pack::load_aligned(buf[1]);
  Pack gb = g_at(b);
  const mask found = (Pack::load_aligned(buf[2]) != Pack(0.0)) & (ga > Pack(0.0)) & (gb < Pack(0.0));
  const Pack stol = Pack(100 * uround) * xsimd::max(xsimd::abs(tp_), xsimd::abs(hp_)) / hp_;
  Pack side(0.0);  // Illinois: b always on the event side; -1 / +1: the side moved last
  mask active = found;
  for (int it = 0; it < 100; ++it) {
    active = active & (b - a > stol);
    if (!xsimd::any(active)) break;
    Pack sm = b - gb * (b - a) / (gb - ga);
    sm = xsimd::min(xsimd::max(sm, a + Pack(0.5) * stol), b - Pack(0.5) * stol);
    const Pack gm = g_at(sm);
    const mask neg = active & (gm < Pack(0.0)), pos = active & !(gm < Pack(0.0));
    const mask halve_a = neg & (side == Pack(-1.0)), halve_b = pos & (side == Pack(1.0));
    b = xsimd::select(neg, sm, b);
    gb = xsimd::select(neg, gm, xsimd::select(halve_b, gb * Pack(0.5), gb));
    a = xsimd::select(pos, sm, a);
    ga = xsimd::select(pos, gm, xsimd::select(halve_a, ga * Pack(0.5), ga));
    side = xsimd::select(neg, Pack(-1.0), xsimd::select(pos, Pack(1.0), side));
  }
  xsimd::select(found, b, Pack(std::numeric_limits<double>::quiet_NaN())).store_aligned(buf[0]);
  std::array<double, L> s;
  for (int l = 0; l < L; ++l) s[l] = buf[0][l];
  return s;
}

// One RODAS4 attempt of every lane from t_[l] over h_lane_[l] with the held modes; fills
// y0_/y1_/c3_/c4_ and err_, bad_, singular_, finite_.
template <HeldModeModel M, class Pack>
void GroupRodas<M, Pack>::attempt() {
  using R = Rodas4;
  ++stats_.attempts;
  for (int l = 0; l < L; ++l) {
    tmp_[0][l] = t_[l];
    tmp_[1][l] = h_lane_[l];
  }
  tp_ = Pack::load_aligned(tmp_[0]);
  hp_ = Pack::load_aligned(tmp_[1]);
  for (int i = 0; i < NX; ++i) x_p_[i] = Pack::load_aligned(x_[i]);
  for (int k = 0; k < NH; ++k) hm_[k] = Pack::load_aligned(hd_soa_[k]);
  // Every lane shares the inputs, and no step crosses an input knot (knots are breakpoints),
  // so each channel is one linear piece over the whole attempt: y_a + slope (t - t_a).
  std::array<double, NU> ya{}, ta{}, slope{};
  if constexpr (M::NU > 0)
    for (int c = 0; c < NU; ++c) {
      const PiecewiseLinear& ch = inputs_->channels[c];
      const double t = t_ref_;
      if (ch.t.empty()) continue;
      if (t <= ch.t.front() || t >= ch.t.back() || ch.t.size() == 1) {
        ya[c] = t <= ch.t.front() ? ch.y.front() : ch.y.back();
        ta[c] = t;
        continue;
      }
      const size_t i = static_cast<size_t>(std::upper_bound(ch.t.begin(), ch.t.end(), t) - ch.t.begin()) - 1;
      ya[c] = ch.y[i];
      ta[c] = ch.t[i];
      slope[c] = (ch.y[i + 1] - ch.y[i]) / (ch.t[i + 1] - ch.t[i]);
    }
  in_ya_ = ya;
  in_ta_ = ta;
  in_slope_ = slope;
  auto inputs_at = [&](int slot, const Pack& t) {
    if constexpr (M::NU > 0)
      for (int c = 0; c < NU; ++c) u_[slot][c] = Pack(ya[c]) + Pack(slope[c]) * (t - Pack(ta[c]));
  };
  const Pack delta = xsimd::sqrt(Pack(uround) * xsimd::max(Pack(1e-5), xsimd::abs(tp_)));
  inputs_at(0, tp_);
  inputs_at(1, tp_ + Pack(R::c2) * hp_);
  inputs_at(2, tp_ + Pack(R::c3) * hp_);
  inputs_at(3, tp_ + Pack(R::c4) * hp_);
  inputs_at(4, tp_ + hp_);
  inputs_at(5, tp_ + delta);
  auto f = [&](const Pack& t, const Pack* x, const Pack* u, Pack* dx) {
    model_.template rhs_held<Pack, Pack>(t, x, p_.data(), u, hm_.data(), dx);
  };

  // Compressed exact Jacobian: one dual evaluation per colour; jd_[k * NX + i] is row i of
  // colour k's directional derivative. An attempt from the same point as the last one (after a
  // rejection, or the redo that ends on an event) has the same Jacobian and time derivative:
  // only W, which holds h, is new.
  if (!jac_current_) {
    bad_ = mask(false);
    for (int k = 0; k < n_colours_; ++k) {
      for (int i = 0; i < NX; ++i) xd_[i] = Dual<Pack>(x_p_[i], Pack(colour_of_[i] == k ? 1.0 : 0.0));
      model_.template rhs_held<Dual<Pack>, Pack>(tp_, xd_.data(), pd_.data(), u_[0].data(), hm_.data(), dxd_.data());
      if (k == 0)
        for (int i = 0; i < NX; ++i) f0_[i] = dxd_[i].v;
      for (int i = 0; i < NX; ++i) {
        jd_[k * NX + i] = dxd_[i].d;
        bad_ = bad_ | !xsimd::isfinite(dxd_[i].d) | !xsimd::isfinite(dxd_[i].v);
      }
    }
    ++stats_.jac_evals;
    f(tp_ + delta, x_p_.data(), u_[5].data(), fs_.data());
    for (int i = 0; i < NX; ++i) ft_[i] = (fs_[i] - f0_[i]) / delta;
    jac_current_ = true;
  }
  // W = I / (gamma h) - J on the filled pattern, factorised without pivoting.
  const Pack fac = Pack(1.0) / (hp_ * Pack(R::gamma));
  for (int e : lu_nz_) w_[e] = Pack(0.0);
  for (size_t e = 0; e < jac_pos_.size(); ++e) w_[jac_pos_[e]] = -jd_[jac_src_[e]];
  for (int r = 0; r < NX; ++r) w_[r * NX + r] = w_[r * NX + r] + fac;
  factor_w();
  singular_ = mask(false);
  for (int k = 0; k < NX; ++k) singular_ = singular_ | !xsimd::isfinite(w_inv_[k]);

  rodas4_stages<Pack, NX>(
      tp_, hp_, x_p_, f0_, ft_, [&](int slot, const Pack& t, const Pack* y, Pack* dy) { f(t, y, u_[slot].data(), dy); },
      [&](Pack* v) { solve_w(v); }, atol_, opt_.rtol, k_, ys_, fs_, ynew_, err_, finite_);
  for (int i = 0; i < NX; ++i) {
    x_p_[i].store_aligned(y0_[i]);
    ynew_[i].store_aligned(y1_[i]);
    ys_[i].store_aligned(c3_[i]);  // dense-output coefficients (rodas4_stages)
    fs_[i].store_aligned(c4_[i]);
  }
}

template <HeldModeModel M, class Pack>
SimOutcome GroupRodas<M, Pack>::run(std::span<const std::vector<double>> lane_params, const InputSignals* inputs,
                                    double t0, double t_end, std::span<const std::vector<Observer*>> observers,
                                    std::span<const std::vector<double>> x0) {
  if (lane_params.empty() || lane_params.size() > static_cast<size_t>(L))
    throw InputError("fit kernel: 1.." + std::to_string(L) + " lanes per group, got " + std::to_string(lane_params.size()));
  for (const auto& p : lane_params)
    if (p.size() != static_cast<size_t>(NP))
      throw InputError("fit kernel: a lane has " + std::to_string(p.size()) + " parameters, model " +
                       std::string(M::name) + " needs " + std::to_string(NP));
  if (M::NU > 0 && (inputs == nullptr || inputs->channels.size() != static_cast<size_t>(M::NU)))
    throw InputError("fit kernel: needs " + std::to_string(M::NU) + " input channels");
  if (!(t_end > t0)) throw InputError("fit kernel: t_end must be > t0");
  if (!x0.empty() && x0.size() != lane_params.size())
    throw InputError("fit kernel: " + std::to_string(x0.size()) + " start states for " + std::to_string(lane_params.size()) +
                     " lanes");
  for (const auto& x : x0)
    if (x.size() != static_cast<size_t>(NX))
      throw InputError("fit kernel: a start state has " + std::to_string(x.size()) + " entries, model " +
                       std::string(M::name) + " has " + std::to_string(NX) + " states");
  inputs_ = inputs;
  n_lanes_ = static_cast<int>(lane_params.size());
  SimOutcome out;
  for (int l = 0; l < L; ++l) {
    params_[l] = lane_params[l < n_lanes_ ? l : 0];
    std::array<double, NX> x{};
    if (x0.empty()) model_.template initial_state<double>(params_[l].data(), x.data());
    else std::copy(x0[l < n_lanes_ ? l : 0].begin(), x0[l < n_lanes_ ? l : 0].end(), x.begin());
    for (int i = 0; i < NX; ++i) x_[i][l] = x[i];
    for (int k = 0; k < NP; ++k) p_soa_[k][l] = params_[l][k];
    t_[l] = t0;
    double u[NU] = {};
    if constexpr (M::NU > 0) inputs_->eval(t0, u);
    model_.held_init(t0, x.data(), params_[l].data(), u, held_[l].data());
    for (int k = 0; k < NH; ++k) hd_soa_[k][l] = held_[l][k];
    lane_events(l, t0, x.data(), g_[l].data());
  }
  auto load_params = [&] {
    for (int k = 0; k < NP; ++k) {
      p_[k] = Pack::load_aligned(p_soa_[k]);
      pd_[k] = Dual<Pack>(p_[k]);
    }
  };
  load_params();
  if (!have_pattern_) find_pattern();
  for (int l = 0; l < L; ++l) live_[l] = l < n_lanes_;
  lane_out_.assign(static_cast<size_t>(n_lanes_), SimOutcome{});

  auto fail = [&](SimStatus st, std::string msg) {
    for (int l = 0; l < n_lanes_; ++l)
      if (live_[l]) {
        lane_out_[l].status = st;
        lane_out_[l].message = msg;
        lane_out_[l].steps = out.steps;
        lane_out_[l].t_reached = t_[l];
      }
    out.status = st;
    out.message = std::move(msg);
    out.t_reached = t_[0];
    return out;
  };
  jac_current_ = false;
  double h = first_step_ > 0 ? std::max(first_step_, opt_.h_min) : opt_.h_init, h_acc = 0, err_acc = 0;
  bool have_history = false, last_rejected = false;
  int n_singular = 0;
  // Event the next attempt ends on: per-lane fractions of that attempt (event_c >= 0).
  int event_c = -1, redos = 0;
  constexpr int kMaxUnaccepted = 2000;
  int unaccepted = 0;  // attempts since the last accepted step
  std::array<double, L> event_t{};
  std::array<bool, L> located{};  // the lane found its own zero of event_c
  double stop = std::min(next_knot(t0), t_end);
  // A lane that has landed on `stop` (an input knot or the end) waits there, its lane computed
  // but discarded, until every lane has: no lane crosses a knot, so the inputs are one linear
  // piece per attempt for every lane (attempt()).
  std::array<bool, L> waiting{}, lands{};
  std::array<double, L> ones;
  ones.fill(1.0);
  auto ref_lane = [&] {
    for (int l = 0; l < L; ++l)
      if (live_[l] && !waiting[l]) return l;
    return 0;
  };
  // Lane l's instance fails alone (isolate_): its outcome is kept, and every lane without a live
  // instance becomes a copy of the first live one, so no lane steps on a failed state. False when
  // no instance is left.
  auto retire = [&](int l, SimStatus st, std::string msg) {
    lane_out_[l].status = st;
    lane_out_[l].message = std::move(msg);
    lane_out_[l].steps = out.steps;
    lane_out_[l].t_reached = t_[l];
    live_[l] = false;
    int d = -1;
    for (int k = 0; k < n_lanes_ && d < 0; ++k)
      if (live_[k]) d = k;
    if (d < 0) return false;
    for (int k = 0; k < L; ++k) {
      if (live_[k]) continue;
      params_[k] = params_[d];
      for (int i = 0; i < NP; ++i) p_soa_[i][k] = p_soa_[i][d];
      for (int i = 0; i < NX; ++i) x_[i][k] = x_[i][d];
      held_[k] = held_[d];
      for (int i = 0; i < NH; ++i) hd_soa_[i][k] = hd_soa_[i][d];
      g_[k] = g_[d];
      t_[k] = t_[d];
      waiting[k] = waiting[d];
    }
    load_params();
    jac_current_ = false;
    event_c = -1;
    redos = 0;
    return true;
  };
  // The live lane with the largest error of the last attempt (non-finite first): the one a
  // collapsing step sequence is blamed on.
  auto worst_lane = [&] {
    int w = -1;
    double e_w = -1;
    for (int l = 0; l < n_lanes_; ++l) {
      if (!live_[l] || waiting[l]) continue;
      const double e = tmp_[6][l] == 0 || !std::isfinite(tmp_[3][l]) ? std::numeric_limits<double>::infinity() : tmp_[3][l];
      if (w < 0 || e > e_w) w = l, e_w = e;
    }
    return w < 0 ? ref_lane() : w;
  };
  for (;;) {
    // Step sizes of this attempt: common h, each lane landing exactly on the breakpoint or on
    // its own zero of the event being located.
    double hp = h;
    if (opt_.h_max > 0) hp = std::min(hp, opt_.h_max);
    bool any_lands = false;
    for (int l = 0; l < L; ++l) {
      lands[l] = false;
      // A lane already on the breakpoint (to rounding: an event step that ended there) waits.
      if (!waiting[l] && event_c < 0 && stop - t_[l] <= 4 * uround * std::max(1.0, std::abs(stop))) {
        t_[l] = stop;
        waiting[l] = true;
      }
      if (waiting[l]) {
        h_lane_[l] = hp;  // computed, discarded
      } else if (event_c >= 0) {
        h_lane_[l] = event_t[l] - t_[l];
      } else if (t_[l] + 1.0001 * hp >= stop) {
        h_lane_[l] = stop - t_[l];
        lands[l] = any_lands = true;
      } else {
        h_lane_[l] = hp;
      }
    }
    const int r0 = ref_lane();
    t_ref_ = t_[r0];
    // Rejections shrink h geometrically down to h_min, and an event is redone at most 4 times
    // per step, so a few hundred attempts without an accepted step means the step sequence is
    // cycling: a failed instance, not an endless run.
    if (++unaccepted > kMaxUnaccepted) {
      std::string why = "no step accepted in " + std::to_string(kMaxUnaccepted) + " attempts at t=" + significant(t_ref_, 9) + " s";
      if (!isolate_ || stats_.attempts == 0 || !retire(worst_lane(), SimStatus::StepCollapse, why))
        return fail(SimStatus::StepCollapse, why);
      unaccepted = 0;
      continue;
    }
    attempt();
    err_.store_aligned(tmp_[3]);
    xsimd::select(bad_, Pack(1.0), Pack(0.0)).store_aligned(tmp_[4]);
    xsimd::select(singular_, Pack(1.0), Pack(0.0)).store_aligned(tmp_[5]);
    xsimd::select(finite_, Pack(1.0), Pack(0.0)).store_aligned(tmp_[6]);
    double err = 0;
    bool bad = false, singular = false, finite = true;
    for (int l = 0; l < n_lanes_; ++l) {
      if (!live_[l] || waiting[l]) continue;
      err = std::max(err, std::isfinite(tmp_[3][l]) ? tmp_[3][l] : std::numeric_limits<double>::infinity());
      bad = bad || tmp_[4][l] != 0;
      singular = singular || tmp_[5][l] != 0;
      finite = finite && tmp_[6][l] != 0;
    }
    if (bad) {
      const std::string why = "right-hand side or Jacobian non-finite at t=" + significant(t_ref_, 9) + " s";
      if (!isolate_) return fail(SimStatus::NonFinite, why);
      for (int l = 0; l < n_lanes_; ++l)
        if (live_[l] && !waiting[l] && tmp_[4][l] != 0 && !retire(l, SimStatus::NonFinite, why))
          return fail(SimStatus::NonFinite, why);
      continue;
    }
    const double h_used = h_lane_[r0];
    if (singular || !finite || !(err <= 1.0)) {
      ++stats_.rejected;
      last_rejected = true;
      if (singular && ++n_singular >= 5) {
        const std::string why = "iteration matrix repeatedly singular at t=" + significant(t_ref_, 9) + " s";
        if (!isolate_) return fail(SimStatus::StepCollapse, why);
        for (int l = 0; l < n_lanes_; ++l)
          if (live_[l] && !waiting[l] && tmp_[5][l] != 0 && !retire(l, SimStatus::StepCollapse, why))
            return fail(SimStatus::StepCollapse, why);
        n_singular = 0;
        continue;
      }
      // An event step can be longer than the attempt that detected the event (a lane's zero
      // extrapolated up to 1.25 h): the new h stays below that attempt's, or the same detection
      // and the same rejected redo would repeat forever.
      const double base = event_c >= 0 ? std::min(hp, std::max(h_used, 1e-3 * h)) : std::min(hp, h_used);
      h = (singular || !finite || !std::isfinite(err)) ? base * fac_min
                                                       : base / std::max(fac_min, std::min(fac_max, std::sqrt(std::sqrt(err)) / safe));
      event_c = -1;  // re-detect from the shorter step
      redos = 0;
      if (h < opt_.h_min || 0.1 * h <= std::abs(t_ref_) * uround) {
        const int w = worst_lane();
        const SimStatus st = tmp_[6][w] == 0 ? SimStatus::NonFinite : SimStatus::StepCollapse;
        const std::string why =
            "step size " + significant(h, 9) + " s fell below h_min=" + significant(opt_.h_min, 9) + " s at t=" + significant(t_ref_, 9) + " s";
        if (!isolate_) return fail(!finite ? SimStatus::NonFinite : SimStatus::StepCollapse, why);
        if (!retire(w, st, why)) return fail(st, why);
        h = h_acc > 0 ? h_acc : opt_.h_init;
        continue;
      }
      continue;
    }
    // Event functions at each lane's step end, all lanes in one pack evaluation (the inputs at
    // t + h are the attempt's slot 4).
    std::array<std::array<double, NE>, L> g1;
    {
      std::array<Pack, NE> gp;
      model_.template events<Pack>(tp_ + hp_, ynew_.data(), p_.data(), u_[4].data(), hm_.data(), gp.data());
      alignas(64) double gl[L];
      for (int c = 0; c < NE; ++c) {
        gp[c].store_aligned(gl);
        for (int l = 0; l < L; ++l) g1[l][c] = gl[l];
      }
    }
    if (event_c < 0) {
      // Earliest event over the lanes that hold an instance (fraction of the step).
      std::array<std::array<double, L>, NE> s_cross;
      int c_best = -1;
      double s_best = 2;
      for (int c = 0; c < NE; ++c) {
        std::array<bool, L> crossed{};
        bool any = false;
        for (int l = 0; l < n_lanes_; ++l) any |= crossed[l] = live_[l] && !waiting[l] && g1[l][c] < 0 && g_[l][c] > 0;
        s_cross[c].fill(std::numeric_limits<double>::quiet_NaN());
        if (!any) continue;
        s_cross[c] = locate(c, crossed, ones);
        for (int l = 0; l < n_lanes_; ++l)
          if (live_[l] && std::isfinite(s_cross[c][l]) && s_cross[c][l] < s_best) s_best = s_cross[c][l], c_best = c;
      }
      const double stol = 100 * uround * std::max(std::abs(t_ref_), std::abs(h_used)) / h_used;
      if (c_best >= 0 && s_best <= stol) {
        // A zero at the step start (to rounding: an event on an input knot, e.g. a beat that
        // starts on a whole second of a 1 s input grid): switch it there and redo the attempt.
        // Accepting the step and switching at its end would start that systole a whole step late.
        for (int l = 0; l < n_lanes_; ++l) {
          if (!(s_cross[c_best][l] <= stol)) continue;
          M::switch_held(c_best, held_[l].data());
          jac_current_ = false;
          for (int k = 0; k < NH; ++k) hd_soa_[k][l] = held_[l][k];
          std::array<double, NX> x;
          for (int i = 0; i < NX; ++i) x[i] = x_[i][l];
          lane_events(l, t_[l], x.data(), g_[l].data());
          if (l == 0) ++out.restarts;
        }
        ++stats_.redone;
        continue;
      }
      if (c_best >= 0 && s_best > stol && s_best < 1 - stol && redos < 4) {
        // Every lane ends the redone step on its own zero of c_best (ghosts, copies of lane 0,
        // on lane 0's). A lane without one nearby (far from the others) ends at the group's
        // fraction and switches only if its own event function says so.
        std::array<bool, L> want{};
        std::array<double, L> s_max{};
        for (int l = 0; l < L; ++l) {
          want[l] = !waiting[l] && g_[l][c_best] > 0;
          s_max[l] = g1[l][c_best] < 0 ? 1.0 : 1.25;
        }
        std::array<double, L> s_own = locate(c_best, want, s_max);
        for (int l = 0; l < L; ++l) {
          double s = s_own[l];
          // A zero found past the lane's breakpoint is not this step's: the lane stops there first.
          if (std::isfinite(s) && t_[l] + s * h_lane_[l] > stop) s = std::numeric_limits<double>::quiet_NaN();
          located[l] = std::isfinite(s);
          if (!std::isfinite(s)) s = std::min(s_best, 1.0);
          if (!waiting[l]) event_t[l] = t_[l] + s * h_lane_[l];
        }
        event_c = c_best;
        ++redos;
        ++stats_.redone;
        continue;
      }
    }
    // Accept.
    ++stats_.accepted;
    unaccepted = 0;
    jac_current_ = false;
    ++out.steps;
    const bool was_event = event_c >= 0;
    double fac = std::max(fac_min, std::min(fac_max, std::sqrt(std::sqrt(err)) / safe));
    if (have_history) {
      const double fg = (h_acc / h_used) * std::sqrt(std::sqrt(err * err / err_acc)) / safe;
      fac = std::max(fac, std::max(fac_min, std::min(fac_max, fg)));
    }
    double h_new = h_used / fac;
    if (last_rejected) h_new = std::min(h_new, h_used);
    if (was_event || any_lands) h_new = std::max(h_new, hp);  // a clipped step says nothing against h
    have_history = !was_event && !any_lands;
    h_acc = h_used;
    err_acc = std::max(1e-2, err);
    last_rejected = false;
    n_singular = 0;
    h = h_new;
    // The plausible band in every lane at once; only a lane outside it is examined alone for
    // the message (per lane, the check cost a tenth of a run).
    std::array<bool, L> in_band;
    in_band.fill(true);
    struct LaneFailure {
      int lane;
      SimStatus status;
      std::string message;
    };
    std::vector<LaneFailure> failed;
    if constexpr (requires { model_.in_plausible_band(ynew_.data(), p_.data(), u_[4].data()); }) {
      alignas(64) double ok[L];
      xsimd::select(model_.in_plausible_band(ynew_.data(), p_.data(), u_[4].data()), Pack(1.0), Pack(0.0))
          .store_aligned(ok);
      for (int l = 0; l < L; ++l) in_band[l] = ok[l] != 0;
    }
    for (int l = 0; l < L; ++l) {
      if (waiting[l]) continue;
      const double t_old = t_[l];
      t_[l] = was_event ? event_t[l] : (lands[l] ? stop : t_[l] + h_lane_[l]);
      if (lands[l]) waiting[l] = true;
      for (int i = 0; i < NX; ++i) x_[i][l] = y1_[i][l];
      // Switch the located event in every lane, and any other event this lane's step ended past
      // or exactly on: a beat can start exactly on an input knot (phi is integrated exactly at
      // a constant HR), and left unswitched there it would start a step late.
      bool switched = false;
      for (int c = 0; c < NE; ++c)
        if ((c == event_c && located[l]) || g1[l][c] <= 0) {
          M::switch_held(c, held_[l].data());
          switched = true;
        }
      if (switched) {
        std::array<double, NX> x;
        for (int i = 0; i < NX; ++i) x[i] = x_[i][l];
        for (int k = 0; k < NH; ++k) hd_soa_[k][l] = held_[l][k];
        lane_events(l, t_[l], x.data(), g1[l].data());
        if (l == 0) ++out.restarts;
      }
      g_[l] = g1[l];
      if constexpr (requires { model_.implausible(x_[0], x_[0], x_[0]); })
        if (live_[l] && !in_band[l]) {
          std::array<double, NX> x;
          for (int i = 0; i < NX; ++i) x[i] = x_[i][l];
          double u[NU] = {};
          if constexpr (M::NU > 0) inputs_->eval(t_[l], u);
          if (const char* what = model_.implausible(x.data(), params_[l].data(), u)) {
            failed.push_back({l, SimStatus::NonFinite,
                              std::string(what) + " left the plausible band [" + significant(M::kPlausibleLow, 9) + ", " +
                                  significant(M::kPlausibleHigh, 9) + "] mmHg at t=" + significant(t_[l], 9) + " s (lane " +
                                  std::to_string(l) + ")"});
            continue;
          }
        }
      if (live_[l] && l < static_cast<int>(observers.size()) && !observers[l].empty()) {
        const LaneView view(*this, l, t_old, h_lane_[l]);
        try {
          for (Observer* o : observers[l]) o->on_step(t_old, t_[l], t_[l], view);
        } catch (const std::exception& e) {
          failed.push_back(
              {l, SimStatus::SolverError, std::string("observer failed at t=") + significant(t_[l], 9) + " s: " + e.what()});
        }
      }
    }
    for (LaneFailure& f : failed)
      if (!isolate_ || !retire(f.lane, f.status, f.message)) return fail(f.status, std::move(f.message));
    if (was_event) ++stats_.events;
    event_c = -1;
    redos = 0;
    bool all_there = true;
    for (int l = 0; l < n_lanes_; ++l) all_there = all_there && (!live_[l] || waiting[l]);
    if (all_there) {
      if (stop >= t_end) break;
      stop = std::min(next_knot(stop), t_end);
      waiting.fill(false);
    }
    if (out.steps >= opt_.max_steps)
      return fail(SimStatus::TooManySteps,
                  "step budget max_steps=" + std::to_string(opt_.max_steps) + " exhausted at t=" + significant(t_ref_, 9) + " s");
  }
  next_step_ = h;
  out.t_reached = t_[0];
  out.x_end.resize(NX);
  for (int i = 0; i < NX; ++i) out.x_end[i] = x_[i][0];
  for (int l = 0; l < n_lanes_; ++l)
    if (live_[l]) {
      SimOutcome& o = lane_out_[l];
      o.steps = out.steps;
      o.restarts = out.restarts;
      o.t_reached = t_[l];
      o.x_end.resize(NX);
      for (int i = 0; i < NX; ++i) o.x_end[i] = x_[i][l];
    }
  return out;
}

}  // namespace cvsid::batch
