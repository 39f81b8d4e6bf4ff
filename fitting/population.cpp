// GCC 12 reports -W(maybe-)uninitialized inside its own AVX-512 intrinsics when Eigen's packet
// code (here the array log of the Laplace objective) is inlined with -march=native: a false
// positive (GCC PR 105593), silenced for Eigen only, as in core/models/controller.cpp. Included
// first: the intrinsics headers must be first seen inside the push/pop.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <Eigen/Dense>
#pragma GCC diagnostic pop

#include "fitting/population.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <nlopt.hpp>

#include "core/error.hpp"
#include "core/format.hpp"
#include "fitting/bytes.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kLn2Pi = 1.8378770664093453;
// ln omega is searched within [ln 1e-4, ln 10]: below 1e-4 a log-normal effect is nil, above 10
// (a factor e^10 between patients) no physiological parameter varies.
constexpr double kLnOmegaLo = -9.210340371976182, kLnOmegaHi = 2.302585092994046;

// A mode is found when the Gauss-Newton step would lower its objective by less than x, a step of
// sqrt(2 x) conditional standard errors. x is at most 5e-4 (the per-patient fit's statistical
// rule, fitting/fit.hpp) and small enough that the remaining error, half the parameter
// tolerance in conditional sds, cannot fake or hide a population change of that size (mode
// errors enter the population step like data).
constexpr double kModeToleranceMax = 5e-4;
double mode_tolerance(const PopulationOptions& opt) {
  return std::min(kModeToleranceMax, opt.param_tolerance * opt.param_tolerance / 8);
}
// Extrapolation of the outer step (fit_population): only when two successive steps point the
// same way (cosine above this), and never more than this many steps ahead.
constexpr double kExtrapolationCosine = 0.95, kMinExtrapolation = 0.2, kMaxExtrapolation = 5;
// The rise of the Laplace -2LL an outer step may cause without being halved (fit_population).
constexpr double kRiseAllowed = 1.0;

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Everything one patient carries between outer iterations.
struct PatientState {
  std::unique_ptr<PatientModel> model;
  Mat X;                       // R x B
  bool used = false;           // false: excluded (failed at the start)
  std::string message;
  FitStatus status = FitStatus::Failed;
  Vec eta, psi;                // current mode (R)
  std::vector<double> r, J;    // residuals and Jacobian (n x (R+F)) at the mode
  long sims = 0;
  std::vector<std::string> kind;       // PatientModel::describe, once
  std::vector<double> time_s, data;
};

// A patient's state without its model, as bytes: what other processes need after a pass (a),
// and the copy step (c) returns to.
std::vector<char> pack(const PatientState& s) {
  ByteWriter w;
  w.pod<std::uint8_t>(s.used);
  w.pod<std::int32_t>(static_cast<std::int32_t>(s.status));
  w.str(s.message);
  w.doubles(s.eta.data(), static_cast<size_t>(s.eta.size()));
  w.doubles(s.psi.data(), static_cast<size_t>(s.psi.size()));
  w.vec(s.r);
  w.vec(s.J);
  w.pod<std::int64_t>(s.sims);
  w.pod<std::uint64_t>(s.kind.size());
  for (const auto& k : s.kind) w.str(k);
  w.vec(s.time_s);
  w.vec(s.data);
  return std::move(w.b);
}

void unpack(const std::vector<char>& b, PatientState& s) {
  ByteReader rd{b.data(), b.size(), "population: patient state"};
  s.used = rd.pod<std::uint8_t>() != 0;
  s.status = static_cast<FitStatus>(rd.pod<std::int32_t>());
  s.message = rd.str();
  const std::vector<double> eta = rd.vec(), psi = rd.vec();
  s.eta = Eigen::Map<const Vec>(eta.data(), static_cast<Eigen::Index>(eta.size()));
  s.psi = Eigen::Map<const Vec>(psi.data(), static_cast<Eigen::Index>(psi.size()));
  s.r = rd.vec();
  s.J = rd.vec();
  s.sims = static_cast<long>(rd.pod<std::int64_t>());
  const auto nk = rd.pod<std::uint64_t>();
  if (nk > rd.left) rd.truncated();
  s.kind.clear();
  for (std::uint64_t k = 0; k < nk; ++k) s.kind.push_back(rd.str());
  s.time_s = rd.vec();
  s.data = rd.vec();
  if (rd.left != 0) throw std::runtime_error("population: patient state: trailing bytes");
}

// Population values of one outer iteration.
struct PopValues {
  Vec beta, phi, omega;  // (B), (F), (R)
  double sigma = 1;
};

std::vector<double> log_params(const Vec& psi, const Vec& phi) {
  std::vector<double> v(psi.data(), psi.data() + psi.size());
  v.insert(v.end(), phi.data(), phi.data() + phi.size());
  return v;
}

// Step (a) for one patient: LM on eta for  |r|^2/sigma^2 + eta' Omega^-1 eta  from s.eta.
void conditional_mode(PatientState& s, const PopValues& pv, const PopulationOptions& opt) {
  const Eigen::Index R = pv.omega.size(), F = pv.phi.size();
  const double mode_tol = mode_tolerance(opt);
  const Vec mu = s.X * pv.beta;
  const Vec lo = Eigen::Map<const Vec>(opt.psi_lo.data(), R), hi = Eigen::Map<const Vec>(opt.psi_hi.data(), R);
  const Vec w2 = pv.omega.array().square().inverse().matrix();  // Omega^-1 diagonal
  const double s2 = pv.sigma * pv.sigma;
  auto clamp_eta = [&](Vec eta) { return ((mu + eta).cwiseMax(lo).cwiseMin(hi) - mu).eval(); };
  struct Point {
    Vec eta;
    std::vector<double> r, J;
    double obj = 0;
  };
  auto evaluate = [&](const Vec& eta, Point& p, std::string& msg) {
    p.eta = eta;
    ++s.sims;
    if (!s.model->eval(log_params(mu + eta, pv.phi), p.r, p.J, msg)) return false;
    double rss = 0;
    for (double v : p.r) rss += v * v;
    p.obj = rss / s2 + eta.dot(w2.asDiagonal() * eta);
    return std::isfinite(p.obj);
  };
  Point cur;
  std::string msg;
  if (!evaluate(clamp_eta(s.eta), cur, msg)) {
    // The warm start failed: fall back to the previous mode's individual values.
    if (!evaluate(clamp_eta(s.psi - mu), cur, msg)) {
      s.status = FitStatus::Failed;
      s.message = "model failed at the conditional mode's start: " + msg;
      return;
    }
  }
  double lambda = 1e-3;
  s.status = FitStatus::NotConverged;
  s.message = "conditional mode: iteration limit";
  for (int it = 0; it < opt.max_inner; ++it) {
    const Eigen::Index n = static_cast<Eigen::Index>(cur.r.size());
    const Eigen::Map<const RowMat> J(cur.J.data(), n, R + F);
    const Eigen::Map<const Vec> r(cur.r.data(), n);
    const Mat A = J.leftCols(R);
    const Vec g = A.transpose() * r / s2 + w2.asDiagonal() * cur.eta;
    const Mat H = A.transpose() * A / s2 + Mat(w2.asDiagonal());
    // Stop when the undamped Gauss-Newton step would lower the objective (chi-square units) by
    // less than mode_tolerance() (see there).
    auto step = [&](double lam) {
      Mat Hl = H;
      Hl.diagonal() += lam * H.diagonal();
      return (clamp_eta(cur.eta - Hl.ldlt().solve(g)) - cur.eta).eval();
    };
    const Vec d0 = step(0.0);
    if (!(-(2 * g.dot(d0) + d0.dot(H * d0)) > mode_tol) || d0.cwiseAbs().maxCoeff() < 1e-7) {
      s.status = FitStatus::Converged;
      s.message.clear();
      break;
    }
    bool accepted = false;
    for (; lambda < 1e10 && !accepted; lambda *= 10) {
      Point trial;
      if (evaluate(cur.eta + step(lambda), trial, msg) && trial.obj < cur.obj) {
        cur = std::move(trial);
        accepted = true;
      }
    }
    if (!accepted) {
      s.message = "conditional mode: no step lowered the objective" + (msg.empty() ? "" : " (" + msg + ")");
      break;
    }
    lambda = std::max(lambda / 100, 1e-7);  // the loop's last *10, then one decade less
  }
  s.eta = cur.eta;
  s.psi = mu + cur.eta;
  s.r = std::move(cur.r);
  s.J = std::move(cur.J);
}

// The linearised problem at the current modes (header: w_i, M_i, A_i).
LinearisedPatient linearise(const PatientState& s, const Vec& phi, Eigen::Index R, Eigen::Index F) {
  LinearisedPatient L;
  const Eigen::Index n = static_cast<Eigen::Index>(s.r.size()), B = s.X.cols();
  L.n = static_cast<int>(n);
  const Eigen::Map<const RowMat> J(s.J.data(), n, R + F);
  const Eigen::Map<const Vec> r(s.r.data(), n);
  const Mat A = J.leftCols(R), Bm = J.rightCols(F);
  const Vec w = -r + A * s.psi + Bm * phi;
  RowMat M(n, B + F);
  M.leftCols(B) = A * s.X;
  M.rightCols(F) = Bm;
  RowMat Ar = A;
  L.w.assign(w.data(), w.data() + n);
  L.M.assign(M.data(), M.data() + M.size());
  L.A.assign(Ar.data(), Ar.data() + Ar.size());
  return L;
}

// A patient at its mode: A, the random parameters' columns of the Jacobian (n x R), and
// H = A'A/sigma^2 + Omega^-1, the Gauss-Newton Hessian (halved) of its conditional objective.
struct AtMode {
  Mat A, H;
};
AtMode at_mode(const PatientState& s, const PopValues& pv) {
  const Eigen::Index R = pv.omega.size(), F = pv.phi.size(), n = static_cast<Eigen::Index>(s.r.size());
  AtMode m;
  m.A = Eigen::Map<const RowMat>(s.J.data(), n, R + F).leftCols(R);
  m.H = m.A.transpose() * m.A / (pv.sigma * pv.sigma);
  m.H.diagonal() += pv.omega.array().square().inverse().matrix();
  return m;
}

// The FOCE-I/Laplace -2LL (header) over the patients used, at their current modes.
double laplace_m2ll(const std::vector<PatientState>& st, const PopValues& pv) {
  const Vec w2 = pv.omega.array().square().inverse().matrix();
  const double s2 = pv.sigma * pv.sigma, ln_det_omega = 2 * pv.omega.array().log().sum();
  double sum = 0;
  for (const auto& s : st) {
    if (!s.used || s.r.empty()) continue;
    const Eigen::Map<const Vec> r(s.r.data(), static_cast<Eigen::Index>(s.r.size()));
    sum += static_cast<double>(r.size()) * (kLn2Pi + std::log(s2)) + r.squaredNorm() / s2 +
           s.eta.dot(w2.asDiagonal() * s.eta) + ln_det_omega + std::log(at_mode(s, pv).H.determinant());
  }
  return sum;
}

// The start of the next pass (a) at the values pv: the mode of the model linearised at the
// patient's current mode (taken with the shared values phi_lin).
void warm_start(PatientState& s, const Vec& phi_lin, const PopValues& pv) {
  if (!s.used || s.r.empty()) return;
  const Eigen::Index R = pv.omega.size(), F = pv.phi.size(), G = pv.beta.size() + F;
  const LinearisedPatient L = linearise(s, phi_lin, R, F);
  const Eigen::Map<const RowMat> M(L.M.data(), L.n, G);
  Vec gm(G);
  gm << pv.beta, pv.phi;
  const Vec e = Eigen::Map<const Vec>(L.w.data(), L.n) - M * gm;
  const auto [A, H] = at_mode(s, pv);
  s.eta = H.ldlt().solve(A.transpose() * e / (pv.sigma * pv.sigma));
}

// A checkpoint as bytes (PopulationComm::broadcast) and back.
std::vector<char> pack(const PopulationCheckpoint& c) {
  ByteWriter w;
  w.pod<std::int32_t>(c.outer_iterations);
  for (const auto* v : {&c.beta, &c.phi, &c.omega}) w.vec(*v);
  w.pod(c.sigma);
  for (const auto* v : {&c.eta, &c.m2ll_trace, &c.outer_wall_s, &c.step_extrapolation, &c.last_step}) w.vec(*v);
  w.pod<std::uint64_t>(c.step_halvings.size());
  for (int h : c.step_halvings) w.pod<std::int32_t>(h);
  w.pod<std::uint64_t>(c.patient_simulations.size());
  for (long s : c.patient_simulations) w.pod<std::int64_t>(s);
  w.pod<std::uint8_t>(c.finished);
  w.pod<std::uint8_t>(c.converged);
  w.str(c.message);
  return std::move(w.b);
}

PopulationCheckpoint unpack_checkpoint(const std::vector<char>& b) {
  ByteReader rd{b.data(), b.size(), "population: checkpoint"};
  PopulationCheckpoint c;
  c.outer_iterations = rd.pod<std::int32_t>();
  for (auto* v : {&c.beta, &c.phi, &c.omega}) *v = rd.vec();
  c.sigma = rd.pod<double>();
  for (auto* v : {&c.eta, &c.m2ll_trace, &c.outer_wall_s, &c.step_extrapolation, &c.last_step}) *v = rd.vec();
  const auto nh = rd.pod<std::uint64_t>();
  if (nh > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < nh; ++k) c.step_halvings.push_back(rd.pod<std::int32_t>());
  const auto ns = rd.pod<std::uint64_t>();
  if (ns > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < ns; ++k) c.patient_simulations.push_back(static_cast<long>(rd.pod<std::int64_t>()));
  c.finished = rd.pod<std::uint8_t>() != 0;
  c.converged = rd.pod<std::uint8_t>() != 0;
  c.message = rd.str();
  return c;
}

// Halfway from a to b: beta and phi linearly, the sds on the log scale (as they are searched).
PopValues halfway(const PopValues& a, const PopValues& b) {
  PopValues h;
  h.beta = (a.beta + b.beta) / 2;
  h.phi = (a.phi + b.phi) / 2;
  h.omega = (a.omega.array() * b.omega.array()).sqrt().matrix();
  h.sigma = std::sqrt(a.sigma * b.sigma);
  return h;
}

}  // namespace

void PopulationOptions::validate() const {
  const size_t R = random_names.size(), F = shared_names.size(), B = beta_names.size();
  if (R == 0) throw InputError("random: at least one random-effect parameter is needed");
  if (beta0.size() != B) throw InputError("beta0: one start value per population parameter (" + std::to_string(B) + ")");
  if (phi0.size() != F) throw InputError("phi0: one start value per shared parameter (" + std::to_string(F) + ")");
  if (omega0.size() != R) throw InputError("omega0: one start value per random-effect parameter");
  for (double w : omega0)
    if (!(w > 0 && w < 10)) throw InputError("omega0=" + significant(w, 4) + ": must be within (0, 10) (log units)");
  if (psi_lo.size() != R || psi_hi.size() != R) throw InputError("psi_lo/psi_hi: one bound per random-effect parameter");
  for (size_t j = 0; j < R; ++j)
    if (!(psi_lo[j] < psi_hi[j])) throw InputError(random_names[j] + ": lower bound must be below the upper one");
  if (!(sigma >= 0 && std::isfinite(sigma))) throw InputError("sigma=" + significant(sigma, 4) + ": must be >= 0 mmHg (0 = estimated)");
  if (!(sigma0 > 0 && std::isfinite(sigma0))) throw InputError("sigma0=" + significant(sigma0, 4) + ": must be > 0 mmHg");
  if (max_outer < 1) throw InputError("max_outer=" + std::to_string(max_outer) + ": must be >= 1");
  if (max_inner < 1) throw InputError("max_inner=" + std::to_string(max_inner) + ": must be >= 1");
  if (max_halvings < 0) throw InputError("max_halvings=" + std::to_string(max_halvings) + ": must be >= 0");
  if (!(ll_tolerance > 0)) throw InputError("ll_tolerance=" + significant(ll_tolerance, 4) + ": must be > 0");
  if (!(param_tolerance > 0)) throw InputError("param_tolerance=" + significant(param_tolerance, 4) + ": must be > 0");
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
}

double linearised_m2ll(const std::vector<LinearisedPatient>& pts, const std::vector<double>& omega, double sigma,
                       int n_gamma, std::vector<double>* gamma, std::vector<double>* cov, const std::vector<double>* hold) {
  const Eigen::Index R = static_cast<Eigen::Index>(omega.size()), G = n_gamma;
  const Vec om2 = Eigen::Map<const Vec>(omega.data(), R).array().square().matrix();
  const double s2 = sigma * sigma;
  // Pass 1: GLS normal equations; pass 2 would refactorise V_i, so keep the factors.
  Mat XtVX = Mat::Zero(G, G);
  Vec XtVw = Vec::Zero(G);
  double logdet = 0, nobs = 0;
  std::vector<Eigen::LLT<Mat>> fac(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const Eigen::Map<const RowMat> A(p.A.data(), p.n, R), M(p.M.data(), p.n, G);
    Mat V = A * om2.asDiagonal() * A.transpose();
    V.diagonal().array() += s2;
    fac[i].compute(V);
    if (fac[i].info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Mat L = fac[i].matrixL();
    logdet += 2 * L.diagonal().array().log().sum();
    const Mat ViM = fac[i].solve(Mat(M));
    XtVX += M.transpose() * ViM;
    XtVw += ViM.transpose() * Eigen::Map<const Vec>(p.w.data(), p.n);
    nobs += p.n;
  }
  // A coefficient the readings carry no information on (its column of every M_i ~ 0, e.g. an
  // exercise parameter fitted on readings at rest) is held at `hold` (or 0) and gets no
  // standard error, instead of an arbitrary value from a singular system.
  const double scale = G > 0 ? std::max(XtVX.diagonal().cwiseAbs().maxCoeff(), 1e-300) : 1.0;
  std::vector<bool> none(G, false);
  for (Eigen::Index k = 0; k < G; ++k) {
    if (XtVX(k, k) > 1e-12 * scale) continue;
    none[k] = true;
    const double h = hold ? (*hold)[k] : 0.0;
    XtVw -= XtVX.col(k) * h;
    XtVX.row(k).setZero();
    XtVX.col(k).setZero();
    XtVX(k, k) = 1;
    XtVw(k) = h;
  }
  const Eigen::LDLT<Mat> nf(XtVX);
  const Vec g = G > 0 ? Vec(nf.solve(XtVw)) : Vec();
  double quad = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const Eigen::Map<const RowMat> M(p.M.data(), p.n, G);
    const Vec e = Eigen::Map<const Vec>(p.w.data(), p.n) - (G > 0 ? Vec(M * g) : Vec::Zero(p.n));
    quad += e.dot(fac[i].solve(e));
  }
  if (gamma) gamma->assign(g.data(), g.data() + g.size());
  if (cov) {
    Mat C = nf.solve(Mat::Identity(G, G));
    for (Eigen::Index k = 0; k < G; ++k)
      if (none[k]) C.row(k).setConstant(kNaN), C.col(k).setConstant(kNaN);
    cov->assign(C.data(), C.data() + C.size());  // symmetric: row- and column-major agree
  }
  return nobs * kLn2Pi + logdet + quad;
}

PopulationResult fit_population(const std::vector<PopulationPatient>& patients, const PopulationOptions& opt) {
  const auto t_start = std::chrono::steady_clock::now();
  opt.validate();
  const Eigen::Index R = static_cast<Eigen::Index>(opt.random_names.size());
  const Eigen::Index F = static_cast<Eigen::Index>(opt.shared_names.size());
  const Eigen::Index B = static_cast<Eigen::Index>(opt.beta_names.size()), G = B + F;
  const size_t N = patients.size();
  const bool sigma_known = opt.sigma > 0;
  const size_t rank = opt.comm ? static_cast<size_t>(opt.comm->rank()) : 0;
  const size_t ranks = opt.comm ? static_cast<size_t>(opt.comm->size()) : 1;
  for (size_t i = 0; i < N; ++i)
    if (patients[i].design.size() != static_cast<size_t>(R * B))
      throw InputError("patient " + std::to_string(i) + ": design must be " + std::to_string(R) + " x " +
                       std::to_string(B));

  // The checkpoint to continue from: rank 0's, on every rank.
  const PopulationCheckpoint* ck = opt.resume;
  PopulationCheckpoint received;
  if (opt.comm) {
    std::vector<char> bytes = (rank == 0 && ck) ? pack(*ck) : std::vector<char>{};
    opt.comm->broadcast(bytes);
    ck = bytes.empty() ? nullptr : &(received = unpack_checkpoint(bytes));
  }
  if (ck && (ck->beta.size() != static_cast<size_t>(B) || ck->phi.size() != static_cast<size_t>(F) ||
             ck->omega.size() != static_cast<size_t>(R) || ck->eta.size() != N * static_cast<size_t>(R)))
    throw InputError("resume: the checkpoint holds " + std::to_string(ck->beta.size()) + " coefficients, " +
                     std::to_string(ck->phi.size()) + " shared and " + std::to_string(ck->omega.size()) +
                     " random parameters for " + std::to_string(ck->eta.size() / std::max<size_t>(ck->omega.size(), 1)) +
                     " patients; the fit has " + std::to_string(B) + ", " + std::to_string(F) + ", " + std::to_string(R) +
                     " and " + std::to_string(N));

  PopValues pv;
  pv.beta = Eigen::Map<const Vec>(ck ? ck->beta.data() : opt.beta0.data(), B);
  pv.phi = Eigen::Map<const Vec>(ck ? ck->phi.data() : opt.phi0.data(), F);
  pv.omega = Eigen::Map<const Vec>(ck ? ck->omega.data() : opt.omega0.data(), R);
  pv.sigma = sigma_known ? opt.sigma : ck ? ck->sigma : opt.sigma0;

  std::vector<PatientState> st(N);
  for (size_t i = 0; i < N; ++i) {
    st[i].X = Eigen::Map<const RowMat>(patients[i].design.data(), R, B);
    st[i].eta = Vec::Zero(R);
    if (ck)
      for (Eigen::Index j = 0; j < R; ++j)
        if (std::isfinite(ck->eta[i * R + j])) st[i].eta(j) = ck->eta[i * R + j];
    st[i].psi = st[i].X * pv.beta + st[i].eta;
    if (ck && ck->patient_simulations.size() == N) st[i].sims = ck->patient_simulations[i];  // the whole run's count
  }

  PopulationResult res;
  // The last plain population step in standard errors (step (d)'s reference).
  Vec last_step = ck ? Vec(Eigen::Map<const Vec>(ck->last_step.data(), static_cast<Eigen::Index>(ck->last_step.size())))
                     : Vec();
  if (ck) {
    res.outer_iterations = ck->outer_iterations;
    res.m2ll_trace = ck->m2ll_trace;
    res.outer_wall_s = ck->outer_wall_s;
    res.step_halvings = ck->step_halvings;
    res.step_extrapolation = ck->step_extrapolation;
    res.converged = ck->converged;
    if (ck->finished) res.message = ck->message;
  }
  // The state to continue from after an accepted iteration (res.message: the loop's notes).
  auto checkpoint = [&](bool finished) {
    if (!opt.on_checkpoint) return;
    PopulationCheckpoint c;
    c.outer_iterations = res.outer_iterations;
    c.beta.assign(pv.beta.data(), pv.beta.data() + B);
    c.phi.assign(pv.phi.data(), pv.phi.data() + F);
    c.omega.assign(pv.omega.data(), pv.omega.data() + R);
    c.sigma = pv.sigma;
    c.eta.assign(N * static_cast<size_t>(R), kNaN);
    for (size_t i = 0; i < N; ++i)
      if (st[i].used)
        for (Eigen::Index j = 0; j < R; ++j) c.eta[i * R + j] = st[i].eta(j);
    c.m2ll_trace = res.m2ll_trace;
    c.outer_wall_s = res.outer_wall_s;
    c.step_halvings = res.step_halvings;
    c.step_extrapolation = res.step_extrapolation;
    c.last_step.assign(last_step.data(), last_step.data() + last_step.size());
    for (const PatientState& s : st) c.patient_simulations.push_back(s.sims);
    c.finished = finished;
    c.converged = res.converged;
    c.message = res.message;
    opt.on_checkpoint(c);
  };
  // Step (a) for this process's patients on the cohort runner's threads, then every patient's
  // state to every process; the first pass builds the models.
  auto modes = [&](bool first) {
    std::vector<size_t> todo;
    for (size_t i = rank; i < N; i += ranks)
      if (first || st[i].used) todo.push_back(i);
    LocalSource src(todo, [](size_t, FitResult&&) {});
    run_cohort(src, opt.threads, [&](size_t i) {
      PatientState& s = st[i];
      try {
        if (first) {
          s.model = patients[i].make();
          s.model->describe(s.kind, s.time_s, s.data);
          s.used = true;
        }
        conditional_mode(s, pv, opt);
      } catch (const std::exception& e) {
        s.status = FitStatus::Failed;
        s.message = e.what();
      }
      if (first && s.status == FitStatus::Failed) {
        s.used = false;
        s.message = "excluded: " + s.message;
      }
      return FitResult{};
    });
    if (!opt.comm) return;
    std::vector<std::vector<char>> rec(N);
    for (size_t i = rank; i < N; i += ranks) rec[i] = pack(st[i]);
    opt.comm->share(rec);
    for (size_t i = 0; i < N; ++i)
      if (i % ranks != rank) unpack(rec[i], st[i]);
  };
  // The accepted values' states (step (c) returns to them); simulation counts keep running.
  std::vector<std::vector<char>> accepted(N);
  auto snapshot = [&] {
    for (size_t i = 0; i < N; ++i) accepted[i] = pack(st[i]);
  };
  auto restore = [&] {
    for (size_t i = 0; i < N; ++i) {
      const long sims = st[i].sims;
      unpack(accepted[i], st[i]);
      st[i].sims = sims;
    }
  };

  // Profiled linearised -2LL over x = (ln omega (R), ln sigma if estimated).
  std::vector<LinearisedPatient> lin;
  std::vector<double> hold;  // (beta, phi) of the linearisation: where uninformed coefficients stay
  auto relinearise = [&] {
    hold.assign(pv.beta.data(), pv.beta.data() + B);
    hold.insert(hold.end(), pv.phi.data(), pv.phi.data() + F);
    lin.clear();
    for (auto& s : st)
      if (s.used && !s.r.empty()) lin.push_back(linearise(s, pv.phi, R, F));
  };
  auto m2ll_at = [&](const std::vector<double>& x, std::vector<double>* gamma, std::vector<double>* cov) {
    std::vector<double> om(x.begin(), x.begin() + R);
    for (double& v : om) v = std::exp(v);
    const double sg = sigma_known ? opt.sigma : std::exp(x[R]);
    return linearised_m2ll(lin, om, sg, static_cast<int>(G), gamma, cov, &hold);
  };
  auto x_of = [&](const PopValues& v) {
    std::vector<double> x(R + (sigma_known ? 0 : 1));
    for (Eigen::Index j = 0; j < R; ++j) x[j] = std::log(v.omega(j));
    if (!sigma_known) x[R] = std::log(v.sigma);
    return x;
  };
  std::vector<double> se_gamma(G, kNaN), se_x(x_of(pv).size(), kNaN), gamma, cov;
  // Standard errors at x on the current linearisation: GLS for gamma, half the numerical
  // Hessian of the profiled -2LL for x. Returns the linearised -2LL at x.
  auto standard_errors = [&](const std::vector<double>& x) {
    const double m2ll = m2ll_at(x, &gamma, &cov);
    for (Eigen::Index k = 0; k < G; ++k) se_gamma[k] = std::sqrt(cov[k * G + k]);
    const size_t K = x.size();
    const double h = 1e-3;
    Mat H(K, K);
    auto fx = [&](std::vector<double> y) { return m2ll_at(y, nullptr, nullptr); };
    for (size_t a = 0; a < K; ++a)
      for (size_t b = a; b < K; ++b) {
        std::vector<double> pp = x, pm = x, mp = x, mm = x;
        pp[a] += h, pp[b] += h, pm[a] += h, pm[b] -= h, mp[a] -= h, mp[b] += h, mm[a] -= h, mm[b] -= h;
        H(a, b) = H(b, a) = (fx(pp) - fx(pm) - fx(mp) + fx(mm)) / (4 * h * h);
      }
    const Eigen::LDLT<Mat> hf(H / 2);
    const Mat C = hf.solve(Mat::Identity(K, K));
    for (size_t k = 0; k < K; ++k) se_x[k] = (hf.info() == Eigen::Success && C(k, k) > 0) ? std::sqrt(C(k, k)) : kNaN;
    return m2ll;
  };
  // The step from a to b in standard errors (beta, phi; ln omega, ln sigma): the coordinates of
  // the extrapolation's direction and ratio. Coefficients without a standard error count 0.
  auto scaled_step = [&](const PopValues& a, const PopValues& b) {
    Vec d = Vec::Zero(G + static_cast<Eigen::Index>(se_x.size()));
    auto put = [](double delta, double se) { return std::isfinite(se) && se > 0 ? delta / se : 0.0; };
    for (Eigen::Index k = 0; k < B; ++k) d(k) = put(b.beta(k) - a.beta(k), se_gamma[k]);
    for (Eigen::Index k = 0; k < F; ++k) d(B + k) = put(b.phi(k) - a.phi(k), se_gamma[B + k]);
    for (Eigen::Index j = 0; j < R; ++j) d(G + j) = put(std::log(b.omega(j) / a.omega(j)), se_x[j]);
    if (!sigma_known) d(G + R) = put(std::log(b.sigma / a.sigma), se_x[R]);
    return d;
  };
  // a + w (b - a), the sds on the log scale and within their search box.
  auto ahead = [&](const PopValues& a, const PopValues& b, double w) {
    PopValues v;
    v.beta = a.beta + w * (b.beta - a.beta);
    v.phi = a.phi + w * (b.phi - a.phi);
    v.omega = (a.omega.array().log() + w * (b.omega.array() / a.omega.array()).log())
                  .cwiseMax(kLnOmegaLo)
                  .cwiseMin(kLnOmegaHi)
                  .exp()
                  .matrix();
    v.sigma = sigma_known ? opt.sigma : std::clamp(a.sigma * std::pow(b.sigma / a.sigma, w), 1e-3, 1e3);
    return v;
  };

  // The largest parameter change from a to b in standard errors.
  auto change = [&](const PopValues& a, const PopValues& b) {
    double rel = 0;
    for (Eigen::Index k = 0; k < B; ++k) rel = std::max(rel, std::abs(b.beta(k) - a.beta(k)) / se_gamma[k]);
    for (Eigen::Index k = 0; k < F; ++k) rel = std::max(rel, std::abs(b.phi(k) - a.phi(k)) / se_gamma[B + k]);
    for (Eigen::Index j = 0; j < R; ++j)
      if (std::isfinite(se_x[j]) && se_x[j] > 0) rel = std::max(rel, std::abs(std::log(b.omega(j) / a.omega(j))) / se_x[j]);
    if (!sigma_known && std::isfinite(se_x[R]) && se_x[R] > 0)
      rel = std::max(rel, std::abs(std::log(b.sigma / a.sigma)) / se_x[R]);
    return std::isfinite(rel) ? rel : std::numeric_limits<double>::infinity();
  };

  modes(true);
  size_t used = 0;
  for (const auto& s : st) used += s.used && !s.r.empty();
  double L_acc = laplace_m2ll(st, pv);
  PopValues acc_pv = pv;
  snapshot();
  // A rise of the Laplace -2LL within the modes' own precision (each mode's objective is
  // within mode_tolerance() of its minimum) is noise, not a failed step.
  const double slack = opt.ll_tolerance + mode_tolerance(opt) * static_cast<double>(used);
  // What step (c) lets pass: the alternation's fixed point is not exactly the minimum of the
  // Laplace objective (the linearised step leaves out how the modes' Hessians move with the
  // population values), so close to it a step may raise -2LL slightly (by tenths on the strongly
  // nonlinear test models); a rise of more than one unit (a quarter of the 5 % likelihood-ratio
  // threshold) is an overshoot.
  // Measured from the lowest -2LL accepted so far, so that small rises cannot add up.
  const double rise_allowed = slack + kRiseAllowed;
  double L_best = L_acc;
  double last_rel = std::numeric_limits<double>::infinity();  // the last accepted step, in standard errors
  if (used == 0) res.message = "no patient could be evaluated";
  const bool finished_before = ck && ck->finished;
  for (int outer = res.outer_iterations + 1; outer <= opt.max_outer && used > 0 && !finished_before; ++outer) {
    const auto t_iter = std::chrono::steady_clock::now();
    relinearise();
    size_t nobs = 0;
    for (const auto& l : lin) nobs += l.n;
    std::vector<double> x = x_of(pv);
    if (nobs <= static_cast<size_t>(G) + x.size()) {
      res.message = "too few readings (" + std::to_string(nobs) + ") for the population parameters";
      break;
    }
    // Step (b): the variances by BOBYQA on the profiled -2LL; gamma from its GLS solution.
    nlopt::opt nl(nlopt::LN_BOBYQA, static_cast<unsigned>(x.size()));
    std::vector<double> lb(x.size(), kLnOmegaLo), ub(x.size(), kLnOmegaHi);
    if (!sigma_known) lb[R] = std::log(1e-3), ub[R] = std::log(1e3);  // mmHg
    for (size_t k = 0; k < x.size(); ++k) x[k] = std::clamp(x[k], lb[k], ub[k]);
    nl.set_lower_bounds(lb);
    nl.set_upper_bounds(ub);
    nl.set_xtol_abs(1e-7);
    nl.set_maxeval(4000);
    nl.set_initial_step(0.1);
    auto f = [](const std::vector<double>& xx, std::vector<double>&, void* data) -> double {
      const double v = (*static_cast<decltype(m2ll_at)*>(data))(xx, nullptr, nullptr);
      return std::isfinite(v) ? v : 1e300;
    };
    nl.set_min_objective(f, &m2ll_at);
    double fmin = 0;
    try {
      nl.optimize(x, fmin);
    } catch (const std::exception&) {  // roundoff-limited: x is the best point found
    }
    standard_errors(x);
    PopValues next;
    next.beta = Eigen::Map<const Vec>(gamma.data(), B);
    next.phi = Eigen::Map<const Vec>(gamma.data() + B, F);
    next.omega = Eigen::Map<const Vec>(x.data(), R).array().exp().matrix();
    next.sigma = sigma_known ? opt.sigma : std::exp(x[R]);
    // Extrapolation: once the alternation converges linearly along one line (successive steps
    // parallel or antiparallel, the new one lambda times the last), its limit lies 1/(1 - lambda)
    // steps ahead (Aitken's rule, as SQUAREM uses it for EM): a jump when it creeps (lambda near
    // 1), a damped step when it oscillates (lambda near -1). Step (c) checks it like any step and
    // falls back to the plain step if it raises -2LL.
    const Vec d = scaled_step(acc_pv, next);
    double factor = 1;
    if (opt.extrapolate && last_step.size() == d.size() && d.norm() > 0 && last_step.norm() > 0) {
      const double cosine = d.dot(last_step) / (d.norm() * last_step.norm());
      const double lambda = cosine * d.norm() / last_step.norm();
      if (std::abs(cosine) > kExtrapolationCosine && lambda < 1)
        factor = std::clamp(1 / (1 - lambda), kMinExtrapolation, kMaxExtrapolation);
    }
    last_step = d;
    // (a) at the new values, warm-started at the linearised model's modes there; then (c).
    auto evaluate = [&](const PopValues& v) {
      restore();
      for (auto& s : st) warm_start(s, acc_pv.phi, v);
      pv = v;
      modes(false);
      return laplace_m2ll(st, pv);
    };
    double L = evaluate(factor != 1 ? ahead(acc_pv, next, factor) : next);
    if (factor != 1 && !(L <= L_best + rise_allowed)) {
      factor = 1;
      L = evaluate(next);
    }
    int halvings = 0;
    for (; !(L <= L_best + rise_allowed) && halvings < opt.max_halvings; ++halvings) L = evaluate(halfway(acc_pv, pv));
    if (!(L <= L_best + rise_allowed) && opt.max_halvings > 0) {
      // Where the last accepted step already moved every parameter by less than the tolerance,
      // the values have settled and the rise is the -2LL's own roughness at that scale.
      res.converged = last_rel < opt.param_tolerance;
      res.message = std::string(res.converged ? "parameters settled; " : "not converged: ") +
                    "the next population step raised the Laplace -2LL (to " + significant(L, 8) + ", lowest so far " +
                    significant(L_best, 8) + ") even when halved " + std::to_string(halvings) +
                    " times; the last accepted values are reported";
      pv = acc_pv;
      restore();
      break;
    }
    const double rel = change(acc_pv, pv);
    last_rel = rel;
    res.m2ll_trace.push_back(L);
    res.step_halvings.push_back(halvings);
    res.step_extrapolation.push_back(factor);
    res.outer_wall_s.push_back(seconds_since(t_iter));
    res.outer_iterations = outer;
    if (opt.on_iteration) opt.on_iteration(outer, L, rel, factor, halvings, res.outer_wall_s.back());
    // Changes of -2LL below the slack are below the resolution of the modes (see above).
    const bool settled = std::abs(L - L_acc) < slack && rel < opt.param_tolerance;
    L_acc = L;
    L_best = std::min(L_best, L);
    acc_pv = pv;
    snapshot();
    if (settled) {
      res.converged = true;
      break;
    }
    checkpoint(false);
  }
  checkpoint(true);  // the loop's end: a resume only recomputes the outputs
  // Standard errors at the reported values and modes.
  relinearise();
  if (!lin.empty()) res.m2ll_linearised = standard_errors(x_of(pv));
  res.beta.assign(pv.beta.data(), pv.beta.data() + B);
  res.phi.assign(pv.phi.data(), pv.phi.data() + F);
  res.omega.assign(pv.omega.data(), pv.omega.data() + R);
  res.sigma = pv.sigma;
  res.beta_se.assign(se_gamma.begin(), se_gamma.begin() + B);
  res.phi_se.assign(se_gamma.begin() + B, se_gamma.end());
  res.omega_se.resize(R);
  for (Eigen::Index j = 0; j < R; ++j) {
    res.omega_se[j] = pv.omega(j) * se_x[j];
    if (std::log(pv.omega(j)) < kLnOmegaLo + 1e-3) {  // on the boundary: no curvature to read a SE from
      res.omega_se[j] = kNaN;
      res.message += (res.message.empty() ? "" : "; ") + opt.random_names[j] +
                     ": random-effect sd at its lower limit 1e-4 (no between-patient variation found)";
    }
  }
  for (Eigen::Index k = 0; k < G; ++k)
    if (!lin.empty() && std::isnan(se_gamma[k]))
      res.message += (res.message.empty() ? "" : "; ") + (k < B ? opt.beta_names[k] : opt.shared_names[k - B]) +
                     ": no information in the readings (held at its start, no standard error)";
  res.sigma_se = sigma_known ? 0.0 : pv.sigma * se_x[R];
  res.gamma_cov = cov;
  Mat etas(0, R);
  res.patients.resize(N);
  for (size_t i = 0; i < N; ++i) {
    PatientState& s = st[i];
    PopulationPatientResult& out = res.patients[i];
    out.status = s.used ? s.status : FitStatus::Failed;
    out.message = s.message;
    out.simulations = s.sims;
    res.simulations += s.sims;
    out.eta.assign(R, kNaN);
    out.psi = out.eta_se = out.eta;
    if (!s.used || s.r.empty()) continue;
    const Eigen::Index n = static_cast<Eigen::Index>(s.r.size());
    const Eigen::Map<const Vec> r(s.r.data(), n);
    const auto [A, H] = at_mode(s, pv);
    const Mat Hi = H.ldlt().solve(Mat::Identity(R, R));
    for (Eigen::Index j = 0; j < R; ++j) {
      out.eta[j] = s.eta(j);
      out.psi[j] = s.psi(j);
      out.eta_se[j] = std::sqrt(Hi(j, j));
    }
    out.residual = s.r;
    out.reading_kind = s.kind, out.reading_time_s = s.time_s, out.reading_data = s.data;
    const Vec rp = r - A * s.eta;  // population prediction (eta = 0) on the linearised model
    out.residual_pop.assign(rp.data(), rp.data() + n);
    out.rss = r.squaredNorm();
    out.n = static_cast<int>(n);
    out.rmse_mmHg = std::sqrt(out.rss / n);
    res.n_obs += out.n;
    ++res.n_patients_used;
    etas.conservativeResize(etas.rows() + 1, R);
    etas.row(etas.rows() - 1) = s.eta.transpose();
  }
  res.shrinkage.assign(R, kNaN);
  if (etas.rows() > 1)
    for (Eigen::Index j = 0; j < R; ++j) {
      const Vec c = etas.col(j).array() - etas.col(j).mean();
      res.shrinkage[j] = 1 - std::sqrt(c.squaredNorm() / (etas.rows() - 1)) / pv.omega(j);
    }
  res.n_params = static_cast<int>(G + R + (sigma_known ? 0 : 1));
  res.m2ll = res.n_patients_used > 0 ? laplace_m2ll(st, pv) : kNaN;
  const double k = res.n_params, n = res.n_obs;
  res.aic = res.m2ll + 2 * k;
  res.aicc = n - k - 1 > 0 ? res.aic + 2 * k * (k + 1) / (n - k - 1) : kNaN;
  res.bic = res.m2ll + k * std::log(n);
  const std::string notes = res.message;
  if (res.n_patients_used > 0) {
    if (res.converged)
      res.message = "converged after " + std::to_string(res.outer_iterations) + " outer iterations";
    else if (notes.rfind("not converged", 0) != 0 && notes.rfind("too few", 0) != 0)
      res.message = "not converged: outer iteration limit (" + std::to_string(opt.max_outer) + ")";
    else
      res.message.clear();
    if (!notes.empty()) res.message += (res.message.empty() ? "" : "; ") + notes;
  }
  const size_t excluded = N - static_cast<size_t>(res.n_patients_used);
  if (excluded > 0) res.message += "; " + std::to_string(excluded) + " patient(s) excluded";
  res.wall_s = seconds_since(t_start);
  return res;
}

double chi2_survival(double x, int df) {
  if (df < 1) throw InputError("df=" + std::to_string(df) + ": must be >= 1");
  if (!(x > 0)) return 1.0;
  const double h = x / 2;
  double sum = 0, term = 0;
  if (df % 2 == 0) {  // e^-h sum_{k < df/2} h^k / k!
    term = 1;
    for (int k = 0; k < df / 2; ++k) sum += term, term *= h / (k + 1);
    return std::exp(-h) * sum;
  }
  // erfc(sqrt h) + e^-h sum_{k=1}^{(df-1)/2} h^(k-1/2) / Gamma(k+1/2)
  for (int k = 1; k <= (df - 1) / 2; ++k) sum += std::exp((k - 0.5) * std::log(h) - std::lgamma(k + 0.5));
  return std::erfc(std::sqrt(h)) + std::exp(-h) * sum;
}

namespace {
class ProblemModel final : public PatientModel {
 public:
  ProblemModel(std::unique_ptr<Problem> pb, std::vector<double> p, std::vector<int> idx)
      : pb_(std::move(pb)), p_(std::move(p)), idx_(std::move(idx)) {}
  bool eval(const std::vector<double>& log_p, std::vector<double>& r, std::vector<double>& jac,
            std::string& msg) const override {
    std::vector<double> q = p_;
    for (size_t k = 0; k < idx_.size(); ++k) q[idx_[k]] = std::exp(log_p[k]);
    if (!residuals(*pb_, q, idx_, 1.0, r, &jac, &msg)) return false;
    const size_t P = idx_.size();
    for (size_t i = 0; i < r.size(); ++i)
      for (size_t k = 0; k < P; ++k) jac[i * P + k] *= q[idx_[k]];  // d/dln p = p d/dp
    return true;
  }
  void describe(std::vector<std::string>& kind, std::vector<double>& time_s, std::vector<double>& data) const override {
    kind.clear();
    time_s.clear();
    data.clear();
    const Readings& d = pb_->data();
    for (size_t k = 0; k < d.time_s.size(); ++k) {  // the order of residuals() (fitting/fit.cpp)
      if (std::isfinite(d.sbp[k])) kind.push_back("SBP"), time_s.push_back(d.time_s[k]), data.push_back(d.sbp[k]);
      if (std::isfinite(d.dbp[k])) kind.push_back("DBP"), time_s.push_back(d.time_s[k]), data.push_back(d.dbp[k]);
    }
  }

 private:
  std::unique_ptr<Problem> pb_;
  std::vector<double> p_;
  std::vector<int> idx_;
};
}  // namespace

std::unique_ptr<PatientModel> make_problem_model(std::unique_ptr<Problem> problem, std::vector<double> p,
                                                 std::vector<int> params) {
  return std::make_unique<ProblemModel>(std::move(problem), std::move(p), std::move(params));
}

}  // namespace cvsid::fitting
