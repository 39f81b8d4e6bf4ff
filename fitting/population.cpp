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

#include "base/error.hpp"
#include "base/format.hpp"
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
// The entries of Omega's Cholesky factor below the diagonal (log units) are searched within
// +-10, the largest sd allowed.
constexpr double kCholOffMax = 10;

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
// Step (e): a rejected step shorter than this (largest change, standard errors) means the fit is
// near the optimum, where halving the alternation's step does not help; the central differences
// of the gradient go this far each way (standard errors: the -2LL changes by about 0.25 there,
// far above the modes' noise, and the cubic terms are still small); the line search halves the
// Newton step at most this many times.
constexpr double kNewtonSE = 1.0, kNewtonH = 0.5;
constexpr int kNewtonBacktracks = 4;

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

// Omega = L L' (header comment): its search coordinates lx = (ln L_jj (R), then L_jk for the
// pairs `off`, j > k in one block of correlated random effects).
struct OmegaShape {
  Eigen::Index R = 0;
  std::vector<std::pair<Eigen::Index, Eigen::Index>> off;
  Eigen::Index size() const { return R + static_cast<Eigen::Index>(off.size()); }
  Mat chol(const Vec& lx) const {
    Mat L = Mat::Zero(R, R);
    for (Eigen::Index j = 0; j < R; ++j) L(j, j) = std::exp(lx(j));
    for (size_t m = 0; m < off.size(); ++m) L(off[m].first, off[m].second) = lx(R + static_cast<Eigen::Index>(m));
    return L;
  }
  Mat cov(const Vec& lx) const {
    const Mat L = chol(lx);
    return L * L.transpose();
  }
  // The sds and correlations of Omega(lx), (R) and (R x R).
  void sd_corr(const Vec& lx, Vec& sd, Mat& corr) const {
    const Mat W = cov(lx);
    sd = W.diagonal().cwiseSqrt();
    corr = sd.cwiseInverse().asDiagonal() * W * sd.cwiseInverse().asDiagonal();
  }
  // lx of Omega = diag(sd) C diag(sd) (C empty: identity), kept to the pattern of the blocks.
  Vec from(const Vec& sd, const std::vector<double>& corr) const {
    Mat C = Mat::Identity(R, R);
    for (const auto& [j, k] : off)
      if (!corr.empty()) C(j, k) = C(k, j) = corr[static_cast<size_t>(j * R + k)];
    const Eigen::LLT<Mat> f(sd.asDiagonal() * C * sd.asDiagonal());
    if (f.info() != Eigen::Success) throw InputError("omega_corr: the correlations are not a valid correlation matrix");
    const Mat L = f.matrixL();
    Vec lx(size());
    for (Eigen::Index j = 0; j < R; ++j) lx(j) = std::log(L(j, j));
    for (size_t m = 0; m < off.size(); ++m) lx(R + static_cast<Eigen::Index>(m)) = L(off[m].first, off[m].second);
    return lx;
  }
};

OmegaShape omega_shape(const PopulationOptions& opt) {
  OmegaShape sh;
  sh.R = static_cast<Eigen::Index>(opt.random_names.size());
  if (!opt.omega_block.empty())
    for (Eigen::Index j = 0; j < sh.R; ++j)
      for (Eigen::Index k = 0; k < j; ++k)
        if (opt.omega_block[static_cast<size_t>(j)] == opt.omega_block[static_cast<size_t>(k)]) sh.off.emplace_back(j, k);
  return sh;
}

// Population values of one outer iteration; Winv and ln_det follow from lx (refresh()).
struct PopValues {
  Vec beta, phi, lx;  // (B), (F), (OmegaShape::size())
  double sigma = 1;
  Mat Winv;           // Omega^-1
  double ln_det = 0;  // ln |Omega|
  void refresh(const OmegaShape& sh) {
    const Mat L = sh.chol(lx);
    const Mat Li = L.triangularView<Eigen::Lower>().solve(Mat::Identity(sh.R, sh.R));
    Winv = Li.transpose() * Li;
    ln_det = 2 * lx.head(sh.R).sum();
  }
};

std::vector<double> log_params(const Vec& psi, const Vec& phi) {
  std::vector<double> v(psi.data(), psi.data() + psi.size());
  v.insert(v.end(), phi.data(), phi.data() + phi.size());
  return v;
}

// Step (a) for one patient: LM on eta for  |r|^2/sigma^2 + eta' Omega^-1 eta  from s.eta.
void conditional_mode(PatientState& s, const PopValues& pv, const PopulationOptions& opt) {
  const Eigen::Index R = pv.Winv.rows(), F = pv.phi.size();
  const double mode_tol = mode_tolerance(opt);
  const Vec mu = s.X * pv.beta;
  const Vec lo = Eigen::Map<const Vec>(opt.psi_lo.data(), R), hi = Eigen::Map<const Vec>(opt.psi_hi.data(), R);
  const Mat& W = pv.Winv;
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
    p.obj = rss / s2 + eta.dot(W * eta);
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
    const Vec g = A.transpose() * r / s2 + W * cur.eta;
    const Mat H = A.transpose() * A / s2 + W;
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

// The linearised population problem of step (b) for fixed modes: per patient w_i,
// M_i = [A_i X_i, B_i] (n_i x (B+F), row-major) and A_i (n_i x R, row-major).
struct LinearisedPatient {
  std::vector<double> w, M, A;
  int n = 0;
};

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
  const Eigen::Index R = pv.Winv.rows(), F = pv.phi.size(), n = static_cast<Eigen::Index>(s.r.size());
  AtMode m;
  m.A = Eigen::Map<const RowMat>(s.J.data(), n, R + F).leftCols(R);
  m.H = m.A.transpose() * m.A / (pv.sigma * pv.sigma) + pv.Winv;
  return m;
}

// The FOCE-I/Laplace -2LL (header) over the patients used, at their current modes.
double laplace_m2ll(const std::vector<PatientState>& st, const PopValues& pv) {
  const double s2 = pv.sigma * pv.sigma;
  double sum = 0;
  for (const auto& s : st) {
    if (!s.used || s.r.empty()) continue;
    const Eigen::Map<const Vec> r(s.r.data(), static_cast<Eigen::Index>(s.r.size()));
    sum += static_cast<double>(r.size()) * (kLn2Pi + std::log(s2)) + r.squaredNorm() / s2 +
           s.eta.dot(pv.Winv * s.eta) + pv.ln_det + std::log(at_mode(s, pv).H.determinant());
  }
  return sum;
}

// The start of the next pass (a) at the values pv: the mode of the model linearised at the
// patient's current mode (taken with the shared values phi_lin).
void warm_start(PatientState& s, const Vec& phi_lin, const PopValues& pv) {
  if (!s.used || s.r.empty()) return;
  const Eigen::Index R = pv.Winv.rows(), F = pv.phi.size(), G = pv.beta.size() + F;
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
  for (const auto* v : {&c.beta, &c.phi, &c.omega, &c.omega_corr}) w.vec(*v);
  w.pod(c.sigma);
  for (const auto* v : {&c.eta, &c.m2ll_trace, &c.outer_wall_s, &c.step_extrapolation, &c.last_step}) w.vec(*v);
  for (const auto* v : {&c.step_halvings, &c.step_newton}) {
    w.pod<std::uint64_t>(v->size());
    for (int h : *v) w.pod<std::int32_t>(h);
  }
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
  for (auto* v : {&c.beta, &c.phi, &c.omega, &c.omega_corr}) *v = rd.vec();
  c.sigma = rd.pod<double>();
  for (auto* v : {&c.eta, &c.m2ll_trace, &c.outer_wall_s, &c.step_extrapolation, &c.last_step}) *v = rd.vec();
  for (auto* v : {&c.step_halvings, &c.step_newton}) {
    const auto nh = rd.pod<std::uint64_t>();
    if (nh > rd.left) rd.truncated();
    for (std::uint64_t k = 0; k < nh; ++k) v->push_back(rd.pod<std::int32_t>());
  }
  const auto ns = rd.pod<std::uint64_t>();
  if (ns > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < ns; ++k) c.patient_simulations.push_back(static_cast<long>(rd.pod<std::int64_t>()));
  c.finished = rd.pod<std::uint8_t>() != 0;
  c.converged = rd.pod<std::uint8_t>() != 0;
  c.message = rd.str();
  return c;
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
  if (!omega_block.empty() && omega_block.size() != R)
    throw InputError("omega_block: " + std::to_string(omega_block.size()) + " block numbers for " + std::to_string(R) +
                     " random-effect parameters (one each, or none for a diagonal Omega)");
  if (psi_lo.size() != R || psi_hi.size() != R) throw InputError("psi_lo/psi_hi: one bound per random-effect parameter");
  for (size_t j = 0; j < R; ++j)
    if (!(psi_lo[j] < psi_hi[j])) throw InputError(random_names[j] + ": lower bound must be below the upper one");
  if (!(sigma >= 0 && std::isfinite(sigma))) throw InputError("sigma=" + significant(sigma, 4) + ": must be >= 0 mmHg (0 = estimated)");
  if (!(sigma0 > 0 && std::isfinite(sigma0))) throw InputError("sigma0=" + significant(sigma0, 4) + ": must be > 0 mmHg");
  if (max_outer < 1) throw InputError("max_outer=" + std::to_string(max_outer) + ": must be >= 1");
  if (max_inner < 1) throw InputError("max_inner=" + std::to_string(max_inner) + ": must be >= 1");
  if (max_halvings < 0) throw InputError("max_halvings=" + std::to_string(max_halvings) + ": must be >= 0");
  if (max_newton < 0) throw InputError("max_newton=" + std::to_string(max_newton) + ": must be >= 0");
  if (!(ll_tolerance > 0)) throw InputError("ll_tolerance=" + significant(ll_tolerance, 4) + ": must be > 0");
  if (!(param_tolerance > 0)) throw InputError("param_tolerance=" + significant(param_tolerance, 4) + ": must be > 0");
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
  if (stop && comm) throw InputError("stop: one process only (with MPI ranks every rank would have to stop at once)");
}

namespace {
// at_gamma: evaluate there instead of at the GLS solution (the FOCE-I identity at given values).
double linearised_m2ll_mat(const std::vector<LinearisedPatient>& pts, const Mat& Omega, double sigma, int n_gamma,
                           std::vector<double>* gamma, std::vector<double>* cov, const std::vector<double>* hold,
                           const Vec* at_gamma = nullptr) {
  const Eigen::Index R = Omega.rows(), G = n_gamma;
  const double s2 = sigma * sigma;
  // Pass 1: GLS normal equations; pass 2 would refactorise V_i, so keep the factors.
  Mat XtVX = Mat::Zero(G, G);
  Vec XtVw = Vec::Zero(G);
  double logdet = 0, nobs = 0;
  std::vector<Eigen::LLT<Mat>> fac(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const Eigen::Map<const RowMat> A(p.A.data(), p.n, R), M(p.M.data(), p.n, G);
    Mat V = A * Omega * A.transpose();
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
  const Vec g = at_gamma ? *at_gamma : G > 0 ? Vec(nf.solve(XtVw)) : Vec();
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

// One population fit (fit_population): the patients' states, the population values and the
// steps (a)-(e) of the header comment. Population values are moved as theta = (beta, phi, lx,
// ln sigma if estimated); x = (lx, ln sigma) are the variance parameters step (b) searches.
class PopulationFit {
 public:
  PopulationFit(const std::vector<PopulationPatient>& patients, const PopulationOptions& opt);
  PopulationResult run();

 private:
  // Step (e)'s outcome: moved (a lower Laplace -2LL found, L), or not, and then whether the
  // values count as converged; backtracks of the line search.
  struct NewtonOutcome {
    bool moved = false, converged = false;
    double L = 0;
    int backtracks = 0;
    std::string note;
  };
  PopValues values(Vec beta, Vec phi, Vec lx, double sigma) const;
  void start_state();
  void modes(bool first);
  void snapshot();
  void restore();
  void relinearise();
  double m2ll_at(const std::vector<double>& x, std::vector<double>* gamma, std::vector<double>* cov);
  std::vector<double> x_of(const PopValues& v) const;
  double standard_errors(const std::vector<double>& x);
  Vec theta_of(const PopValues& v) const;
  PopValues from_theta(const Vec& th) const;
  Vec theta_se() const;
  Vec scaled_step(const PopValues& a, const PopValues& b) const;
  PopValues ahead(const PopValues& a, const PopValues& b, double w) const;
  double change(const PopValues& a, const PopValues& b) const;
  double evaluate(const PopValues& v);
  bool population_step(PopValues& next);
  NewtonOutcome newton_step(double L0, double slack, double rise_allowed);
  // beta, phi, the sds and the correlations (R x R, row-major) of v.
  void as_vectors(const PopValues& v, std::vector<double>& beta, std::vector<double>& phi, std::vector<double>& sd,
                  std::vector<double>& corr) const;
  void checkpoint(bool finished);
  void outputs();

  const std::vector<PopulationPatient>& patients_;
  const PopulationOptions& opt_;
  const std::chrono::steady_clock::time_point t_start_ = std::chrono::steady_clock::now();
  OmegaShape sh_;
  Eigen::Index R_ = 0, F_ = 0, B_ = 0, G_ = 0, X_ = 0;  // X_: variance parameters (lx, ln sigma)
  size_t N_ = 0, rank_ = 0;
  bool sigma_known_ = false;
  const PopulationCheckpoint* ck_ = nullptr;
  PopulationCheckpoint received_;
  PopValues pv_, acc_pv_;  // current and last accepted values
  std::vector<PatientState> st_;
  std::vector<std::vector<char>> accepted_;  // the accepted values' states
  PopulationResult res_;
  Vec last_step_;  // the last plain population step in standard errors (step (d)'s reference)
  std::vector<LinearisedPatient> lin_;
  std::vector<double> hold_;  // (beta, phi) of the linearisation: where uninformed coefficients stay
  std::vector<double> se_gamma_, se_x_, gamma_, cov_;
  Mat Hx_, cov_x_;  // Hessian of the profiled linearised -2LL over x and half its inverse
};

PopulationFit::PopulationFit(const std::vector<PopulationPatient>& patients, const PopulationOptions& opt)
    : patients_(patients), opt_(opt) {
  opt.validate();
  sh_ = omega_shape(opt);
  R_ = sh_.R;
  F_ = static_cast<Eigen::Index>(opt.shared_names.size());
  B_ = static_cast<Eigen::Index>(opt.beta_names.size());
  G_ = B_ + F_;
  N_ = patients.size();
  sigma_known_ = opt.sigma > 0;
  X_ = sh_.size() + (sigma_known_ ? 0 : 1);
  rank_ = opt.comm ? static_cast<size_t>(opt.comm->rank()) : 0;
  for (size_t i = 0; i < N_; ++i)
    if (patients[i].design.size() != static_cast<size_t>(R_ * B_))
      throw InputError("patient " + std::to_string(i) + ": design must be " + std::to_string(R_) + " x " +
                       std::to_string(B_));
  // The checkpoint to continue from: rank 0's, on every rank.
  ck_ = opt.resume;
  if (opt.comm) {
    std::vector<char> bytes = (rank_ == 0 && ck_) ? pack(*ck_) : std::vector<char>{};
    opt.comm->broadcast(bytes);
    ck_ = bytes.empty() ? nullptr : &(received_ = unpack_checkpoint(bytes));
  }
  if (ck_ && (ck_->beta.size() != static_cast<size_t>(B_) || ck_->phi.size() != static_cast<size_t>(F_) ||
              ck_->omega.size() != static_cast<size_t>(R_) || ck_->eta.size() != N_ * static_cast<size_t>(R_) ||
              !(ck_->omega_corr.empty() || ck_->omega_corr.size() == static_cast<size_t>(R_ * R_))))
    throw InputError("resume: the checkpoint holds " + std::to_string(ck_->beta.size()) + " coefficients, " +
                     std::to_string(ck_->phi.size()) + " shared and " + std::to_string(ck_->omega.size()) +
                     " random parameters for " + std::to_string(ck_->eta.size() / std::max<size_t>(ck_->omega.size(), 1)) +
                     " patients; the fit has " + std::to_string(B_) + ", " + std::to_string(F_) + ", " +
                     std::to_string(R_) + " and " + std::to_string(N_));
  se_gamma_.assign(static_cast<size_t>(G_), kNaN);
  se_x_.assign(static_cast<size_t>(X_), kNaN);
  start_state();
}

PopValues PopulationFit::values(Vec beta, Vec phi, Vec lx, double sigma) const {
  PopValues v;
  v.beta = std::move(beta), v.phi = std::move(phi), v.lx = std::move(lx), v.sigma = sigma;
  v.refresh(sh_);
  return v;
}

void PopulationFit::start_state() {
  const Vec sd = Eigen::Map<const Vec>(ck_ ? ck_->omega.data() : opt_.omega0.data(), R_);
  pv_ = values(Eigen::Map<const Vec>(ck_ ? ck_->beta.data() : opt_.beta0.data(), B_),
               Eigen::Map<const Vec>(ck_ ? ck_->phi.data() : opt_.phi0.data(), F_),
               sh_.from(sd, ck_ ? ck_->omega_corr : std::vector<double>{}),
               sigma_known_ ? opt_.sigma : ck_ ? ck_->sigma : opt_.sigma0);
  st_.resize(N_);
  accepted_.resize(N_);
  for (size_t i = 0; i < N_; ++i) {
    st_[i].X = Eigen::Map<const RowMat>(patients_[i].design.data(), R_, B_);
    st_[i].eta = Vec::Zero(R_);
    if (ck_)
      for (Eigen::Index j = 0; j < R_; ++j)
        if (std::isfinite(ck_->eta[i * R_ + j])) st_[i].eta(j) = ck_->eta[i * R_ + j];
    st_[i].psi = st_[i].X * pv_.beta + st_[i].eta;
    if (ck_ && ck_->patient_simulations.size() == N_) st_[i].sims = ck_->patient_simulations[i];  // the whole run's count
  }
  if (ck_) {
    last_step_ = Eigen::Map<const Vec>(ck_->last_step.data(), static_cast<Eigen::Index>(ck_->last_step.size()));
    res_.outer_iterations = ck_->outer_iterations;
    res_.m2ll_trace = ck_->m2ll_trace;
    res_.outer_wall_s = ck_->outer_wall_s;
    res_.step_halvings = ck_->step_halvings;
    res_.step_extrapolation = ck_->step_extrapolation;
    res_.step_newton = ck_->step_newton;
    res_.step_newton.resize(res_.step_halvings.size(), 0);
    res_.converged = ck_->converged;
    if (ck_->finished) res_.message = ck_->message;
  }
}

// The state to continue from after an accepted iteration (res_.message: the loop's notes).
void PopulationFit::as_vectors(const PopValues& v, std::vector<double>& beta, std::vector<double>& phi,
                               std::vector<double>& sd, std::vector<double>& corr) const {
  beta.assign(v.beta.data(), v.beta.data() + B_);
  phi.assign(v.phi.data(), v.phi.data() + F_);
  Vec s;
  Mat c;
  sh_.sd_corr(v.lx, s, c);
  sd.assign(s.data(), s.data() + R_);
  const RowMat cr = c;
  corr.assign(cr.data(), cr.data() + cr.size());
}

void PopulationFit::checkpoint(bool finished) {
  if (!opt_.on_checkpoint) return;
  PopulationCheckpoint c;
  c.outer_iterations = res_.outer_iterations;
  as_vectors(pv_, c.beta, c.phi, c.omega, c.omega_corr);
  if (sh_.off.empty()) c.omega_corr.clear();
  c.sigma = pv_.sigma;
  c.eta.assign(N_ * static_cast<size_t>(R_), kNaN);
  for (size_t i = 0; i < N_; ++i)
    if (st_[i].used)
      for (Eigen::Index j = 0; j < R_; ++j) c.eta[i * R_ + j] = st_[i].eta(j);
  c.m2ll_trace = res_.m2ll_trace;
  c.outer_wall_s = res_.outer_wall_s;
  c.step_halvings = res_.step_halvings;
  c.step_extrapolation = res_.step_extrapolation;
  c.step_newton = res_.step_newton;
  c.last_step.assign(last_step_.data(), last_step_.data() + last_step_.size());
  for (const PatientState& s : st_) c.patient_simulations.push_back(s.sims);
  c.finished = finished;
  c.converged = res_.converged;
  c.message = res_.message;
  opt_.on_checkpoint(c);
}

// Step (a) on the cohort runner's threads, the patients handed out on demand (over the
// processes too: PopulationComm::work), then every patient's state to every process. A
// process builds a patient's model the first time it gets the patient; the first pass decides
// which patients are used.
void PopulationFit::modes(bool first) {
  std::vector<size_t> pending;
  for (size_t i = 0; i < N_; ++i)
    if (first || st_[i].used) pending.push_back(i);
  std::vector<char> mine(N_, 0);  // evaluated here (each element written by one worker)
  std::unique_ptr<WorkSource> src =
      opt_.comm ? opt_.comm->work(pending) : std::make_unique<LocalSource>(pending, [](size_t, FitResult&&) {});
  run_cohort(*src, opt_.threads, [&](size_t i) {
    PatientState& s = st_[i];
    mine[i] = 1;
    try {
      if (!s.model) s.model = patients_[i].make();
      if (first) {
        s.model->describe(s.kind, s.time_s, s.data);
        s.used = true;
      }
      conditional_mode(s, pv_, opt_);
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
  if (!opt_.comm) return;
  std::vector<std::vector<char>> rec(N_);
  for (size_t i = 0; i < N_; ++i)
    if (mine[i]) rec[i] = pack(st_[i]);
  opt_.comm->share(rec);
  for (size_t i = 0; i < N_; ++i)
    if (!mine[i] && !rec[i].empty()) unpack(rec[i], st_[i]);  // every process held the same state before
}

// The accepted values' states (step (c) returns to them); simulation counts keep running.
void PopulationFit::snapshot() {
  for (size_t i = 0; i < N_; ++i) accepted_[i] = pack(st_[i]);
}
void PopulationFit::restore() {
  for (size_t i = 0; i < N_; ++i) {
    const long sims = st_[i].sims;
    unpack(accepted_[i], st_[i]);
    st_[i].sims = sims;
  }
}

void PopulationFit::relinearise() {
  hold_.assign(pv_.beta.data(), pv_.beta.data() + B_);
  hold_.insert(hold_.end(), pv_.phi.data(), pv_.phi.data() + F_);
  lin_.clear();
  for (auto& s : st_)
    if (s.used && !s.r.empty()) lin_.push_back(linearise(s, pv_.phi, R_, F_));
}

// Profiled linearised -2LL over x = (lx, ln sigma if estimated).
double PopulationFit::m2ll_at(const std::vector<double>& x, std::vector<double>* gamma, std::vector<double>* cov) {
  const Vec lx = Eigen::Map<const Vec>(x.data(), sh_.size());
  const double sg = sigma_known_ ? opt_.sigma : std::exp(x[static_cast<size_t>(sh_.size())]);
  return linearised_m2ll_mat(lin_, sh_.cov(lx), sg, static_cast<int>(G_), gamma, cov, &hold_);
}

std::vector<double> PopulationFit::x_of(const PopValues& v) const {
  std::vector<double> x(v.lx.data(), v.lx.data() + v.lx.size());
  if (!sigma_known_) x.push_back(std::log(v.sigma));
  return x;
}

// Standard errors at x on the current linearisation: GLS for gamma, half the numerical
// Hessian of the profiled -2LL for x. Returns the linearised -2LL at x.
double PopulationFit::standard_errors(const std::vector<double>& x) {
  const double m2ll = m2ll_at(x, &gamma_, &cov_);
  for (Eigen::Index k = 0; k < G_; ++k) se_gamma_[k] = std::sqrt(cov_[k * G_ + k]);
  const size_t K = x.size();
  const double h = 1e-3;
  Hx_.resize(K, K);
  auto fx = [&](const std::vector<double>& y) { return m2ll_at(y, nullptr, nullptr); };
  for (size_t a = 0; a < K; ++a)
    for (size_t b = a; b < K; ++b) {
      std::vector<double> pp = x, pm = x, mp = x, mm = x;
      pp[a] += h, pp[b] += h, pm[a] += h, pm[b] -= h, mp[a] -= h, mp[b] += h, mm[a] -= h, mm[b] -= h;
      Hx_(a, b) = Hx_(b, a) = (fx(pp) - fx(pm) - fx(mp) + fx(mm)) / (4 * h * h);
    }
  const Eigen::LDLT<Mat> hf(Hx_ / 2);
  cov_x_ = hf.solve(Mat::Identity(K, K));
  for (size_t k = 0; k < K; ++k)
    se_x_[k] = (hf.info() == Eigen::Success && cov_x_(k, k) > 0) ? std::sqrt(cov_x_(k, k)) : kNaN;
  return m2ll;
}

Vec PopulationFit::theta_of(const PopValues& v) const {
  Vec th(G_ + X_);
  th.head(B_) = v.beta;
  th.segment(B_, F_) = v.phi;
  th.segment(G_, sh_.size()) = v.lx;
  if (!sigma_known_) th(G_ + X_ - 1) = std::log(v.sigma);
  return th;
}

// The values at theta, the variance parameters within their search box.
PopValues PopulationFit::from_theta(const Vec& th) const {
  Vec lx = th.segment(G_, sh_.size());
  lx.head(R_) = lx.head(R_).cwiseMax(kLnOmegaLo).cwiseMin(kLnOmegaHi);
  lx.tail(lx.size() - R_) = lx.tail(lx.size() - R_).cwiseMax(-kCholOffMax).cwiseMin(kCholOffMax);
  const double sigma = sigma_known_ ? opt_.sigma : std::clamp(std::exp(th(G_ + X_ - 1)), 1e-3, 1e3);
  return values(th.head(B_), th.segment(B_, F_), lx, sigma);
}

// Standard errors of theta's coordinates (NaN: none).
Vec PopulationFit::theta_se() const {
  Vec s(G_ + X_);
  for (Eigen::Index k = 0; k < G_; ++k) s(k) = se_gamma_[k];
  for (Eigen::Index k = 0; k < X_; ++k) s(G_ + k) = se_x_[k];
  return s;
}

// The step from a to b in standard errors: the coordinates of the extrapolation's direction
// and ratio. Coefficients without a standard error count 0.
Vec PopulationFit::scaled_step(const PopValues& a, const PopValues& b) const {
  const Vec d = theta_of(b) - theta_of(a), s = theta_se();
  Vec z = Vec::Zero(d.size());
  for (Eigen::Index k = 0; k < d.size(); ++k)
    if (std::isfinite(s(k)) && s(k) > 0) z(k) = d(k) / s(k);
  return z;
}

// a + w (b - a) in theta (the sds on the log scale), within the search box.
PopValues PopulationFit::ahead(const PopValues& a, const PopValues& b, double w) const {
  const Vec ta = theta_of(a);
  return from_theta(ta + w * (theta_of(b) - ta));
}

// The largest parameter change from a to b in standard errors (the coefficients' changes count
// even without a finite se: infinite then).
double PopulationFit::change(const PopValues& a, const PopValues& b) const {
  const Vec d = theta_of(b) - theta_of(a), s = theta_se();
  double rel = 0;
  for (Eigen::Index k = 0; k < G_; ++k) rel = std::max(rel, std::abs(d(k)) / s(k));
  for (Eigen::Index k = G_; k < d.size(); ++k)
    if (std::isfinite(s(k)) && s(k) > 0) rel = std::max(rel, std::abs(d(k)) / s(k));
  return std::isfinite(rel) ? rel : std::numeric_limits<double>::infinity();
}

// (a) at v, every patient warm-started from its accepted mode at the linearised model's mode
// there; the Laplace -2LL.
double PopulationFit::evaluate(const PopValues& v) {
  restore();
  for (auto& s : st_) warm_start(s, acc_pv_.phi, v);
  pv_ = v;
  modes(false);
  return laplace_m2ll(st_, pv_);
}

// Step (b): the variances by BOBYQA on the profiled -2LL, gamma from its GLS solution; false
// when the readings are too few for the parameters (res_.message says so).
bool PopulationFit::population_step(PopValues& next) {
  relinearise();
  size_t nobs = 0;
  for (const auto& l : lin_) nobs += l.n;
  std::vector<double> x = x_of(pv_);
  if (nobs <= static_cast<size_t>(G_) + x.size()) {
    res_.message = "too few readings (" + std::to_string(nobs) + ") for the population parameters";
    return false;
  }
  nlopt::opt nl(nlopt::LN_BOBYQA, static_cast<unsigned>(x.size()));
  std::vector<double> lb(x.size(), -kCholOffMax), ub(x.size(), kCholOffMax);
  for (Eigen::Index j = 0; j < R_; ++j) lb[j] = kLnOmegaLo, ub[j] = kLnOmegaHi;
  if (!sigma_known_) lb.back() = std::log(1e-3), ub.back() = std::log(1e3);  // mmHg
  for (size_t k = 0; k < x.size(); ++k) x[k] = std::clamp(x[k], lb[k], ub[k]);
  nl.set_lower_bounds(lb);
  nl.set_upper_bounds(ub);
  nl.set_xtol_abs(1e-7);
  nl.set_maxeval(4000);
  nl.set_initial_step(0.1);
  auto f = [](const std::vector<double>& xx, std::vector<double>&, void* data) -> double {
    const double v = static_cast<PopulationFit*>(data)->m2ll_at(xx, nullptr, nullptr);
    return std::isfinite(v) ? v : 1e300;
  };
  nl.set_min_objective(f, this);
  double fmin = 0;
  try {
    nl.optimize(x, fmin);
  } catch (const std::exception&) {  // roundoff-limited: x is the best point found
  }
  standard_errors(x);
  Vec th(G_ + X_);
  th.head(G_) = Eigen::Map<const Vec>(gamma_.data(), G_);
  th.tail(X_) = Eigen::Map<const Vec>(x.data(), X_);
  next = from_theta(th);
  return true;
}

// Step (e) from the accepted values (pv_, their states): the gradient of the Laplace -2LL by
// central differences in standard-error units, the Newton step on the linearised Hessian, a
// backtracking line search. On return pv_ and the states are those of the point taken (moved)
// or the accepted ones.
PopulationFit::NewtonOutcome PopulationFit::newton_step(double L0, double slack, double rise_allowed) {
  NewtonOutcome out;
  relinearise();
  standard_errors(x_of(acc_pv_));
  const Vec th0 = theta_of(acc_pv_), se = theta_se();
  const Eigen::Index P = th0.size();
  std::vector<Eigen::Index> act;  // coordinates with a standard error (not at a limit)
  for (Eigen::Index k = 0; k < P; ++k)
    if (std::isfinite(se(k)) && se(k) > 0 && !(k >= G_ && k < G_ + R_ && th0(k) < kLnOmegaLo + 1e-3)) act.push_back(k);
  const Eigen::Index A = static_cast<Eigen::Index>(act.size());
  if (A == 0) {
    out.converged = true;
    return out;
  }
  // The linearised model's Hessian of -2LL in standard errors: 2 Cov(gamma)^-1 for (beta, phi),
  // the profiled Hessian for the variance parameters (asymptotically uncorrelated with gamma).
  const Mat Cg = Eigen::Map<const Mat>(cov_.data(), G_, G_);
  Mat Hfull = Mat::Zero(P, P);
  std::vector<Eigen::Index> ag;
  for (Eigen::Index k : act)
    if (k < G_) ag.push_back(k);
  Mat Cga(ag.size(), ag.size());
  for (size_t a = 0; a < ag.size(); ++a)
    for (size_t b = 0; b < ag.size(); ++b) Cga(a, b) = Cg(ag[a], ag[b]);
  const Mat Hga = 2 * Cga.ldlt().solve(Mat::Identity(Cga.rows(), Cga.cols()));
  for (size_t a = 0; a < ag.size(); ++a)
    for (size_t b = 0; b < ag.size(); ++b) Hfull(ag[a], ag[b]) = Hga(a, b);
  Hfull.bottomRightCorner(X_, X_) = Hx_;
  Mat H(A, A);
  Vec g(A);
  for (Eigen::Index a = 0; a < A; ++a)
    for (Eigen::Index b = 0; b < A; ++b) H(a, b) = Hfull(act[a], act[b]) * se(act[a]) * se(act[b]);
  for (Eigen::Index a = 0; a < A; ++a) {
    Vec tp = th0, tm = th0;
    tp(act[a]) += kNewtonH * se(act[a]);
    tm(act[a]) -= kNewtonH * se(act[a]);
    const double Lp = evaluate(from_theta(tp)), Lm = evaluate(from_theta(tm));
    g(a) = (Lp - Lm) / (2 * kNewtonH);
  }
  // A Hessian that is not positive definite (far from the optimum) is shifted until it is.
  Eigen::LLT<Mat> hf(H);
  for (double mu = 1e-6; hf.info() != Eigen::Success && mu < 1e6; mu *= 10) hf.compute(H + mu * Mat::Identity(A, A));
  const Vec dz = -hf.solve(g);
  const double slope = g.dot(dz), predicted = -slope / 2;
  Vec dth = Vec::Zero(P);
  for (Eigen::Index a = 0; a < A; ++a) dth(act[a]) = dz(a) * se(act[a]);
  const double step_se = dz.cwiseAbs().maxCoeff();
  if (step_se < opt_.param_tolerance && predicted < slack) {
    out.converged = true;
    restore();
    pv_ = acc_pv_;
    return out;
  }
  for (double t = 1; out.backtracks <= kNewtonBacktracks; t /= 2, ++out.backtracks) {
    const double L = evaluate(from_theta(th0 + t * dth));
    if (L <= L0 + 1e-4 * t * slope) {
      out.moved = true;
      out.L = L;
      out.converged = t * step_se < opt_.param_tolerance && std::abs(L - L0) < slack;
      return out;
    }
  }
  // No point along the Newton step is lower: the optimum is found to the objective's resolution
  // when the decrease the step promised is below it.
  out.converged = predicted < rise_allowed;
  out.note = "the Newton step on the Laplace -2LL (predicted decrease " + significant(predicted, 3) +
             ", largest change " + significant(step_se, 3) + " SE) found no lower point";
  restore();
  pv_ = acc_pv_;
  return out;
}

PopulationResult PopulationFit::run() {
  modes(true);
  size_t used = 0;
  for (const auto& s : st_) used += s.used && !s.r.empty();
  double L_acc = laplace_m2ll(st_, pv_);
  acc_pv_ = pv_;
  snapshot();
  // A rise of the Laplace -2LL within the modes' own precision (each mode's objective is
  // within mode_tolerance() of its minimum) is noise, not a failed step.
  const double slack = opt_.ll_tolerance + mode_tolerance(opt_) * static_cast<double>(used);
  // What step (c) lets pass: the alternation's fixed point is not exactly the minimum of the
  // Laplace objective, so close to it a step may raise -2LL slightly (by tenths on the strongly
  // nonlinear test models); a rise of more than one unit (a quarter of the 5 % likelihood-ratio
  // threshold) is an overshoot. Measured from the lowest -2LL accepted so far, so that small
  // rises cannot add up.
  const double rise_allowed = slack + kRiseAllowed;
  double L_best = L_acc;
  double last_rel = std::numeric_limits<double>::infinity();  // the last accepted step, in standard errors
  if (used == 0) res_.message = "no patient could be evaluated";
  const bool finished_before = ck_ && ck_->finished;
  // Step (e) once entered stays (a resumed fit continues in it).
  bool newton = !res_.step_newton.empty() && res_.step_newton.back() == 1;
  for (int outer = res_.outer_iterations + 1; outer <= opt_.max_outer && used > 0 && !finished_before; ++outer) {
    const auto t_iter = std::chrono::steady_clock::now();
    double L = 0, factor = 1;
    int halvings = 0;
    bool settled = false;
    if (!newton) {
      PopValues next;
      if (!population_step(next)) break;
      // Extrapolation (d): once the alternation converges linearly along one line (successive
      // steps parallel or antiparallel, the new one lambda times the last), its limit lies
      // 1/(1 - lambda) steps ahead (Aitken's rule, as SQUAREM uses it for EM). Step (c) checks
      // it like any step and falls back to the plain step if it raises -2LL.
      const Vec d = scaled_step(acc_pv_, next);
      if (opt_.extrapolate && last_step_.size() == d.size() && d.norm() > 0 && last_step_.norm() > 0) {
        const double cosine = d.dot(last_step_) / (d.norm() * last_step_.norm());
        const double lambda = cosine * d.norm() / last_step_.norm();
        if (std::abs(cosine) > kExtrapolationCosine && lambda < 1)
          factor = std::clamp(1 / (1 - lambda), kMinExtrapolation, kMaxExtrapolation);
      }
      last_step_ = d;
      L = evaluate(factor != 1 ? ahead(acc_pv_, next, factor) : next);
      if (factor != 1 && !(L <= L_best + rise_allowed)) {
        factor = 1;
        L = evaluate(next);
      }
      // (c), or (e) at once where the rejected step is short: near the optimum halving it only
      // repeats the alternation's bias.
      const bool near = change(acc_pv_, next) < kNewtonSE && opt_.max_newton > 0;
      for (; !(L <= L_best + rise_allowed) && !near && halvings < opt_.max_halvings; ++halvings)
        L = evaluate(ahead(acc_pv_, pv_, 0.5));
      if (!(L <= L_best + rise_allowed) && opt_.max_halvings > 0) {
        if (opt_.max_newton > 0) {
          newton = true;
          factor = 1;
        } else {
          // Where the last accepted step already moved every parameter by less than the
          // tolerance, the values have settled and the rise is the -2LL's own roughness there.
          res_.converged = last_rel < opt_.param_tolerance;
          res_.message = std::string(res_.converged ? "parameters settled; " : "not converged: ") +
                         "the next population step raised the Laplace -2LL (to " + significant(L, 8) +
                         ", lowest so far " + significant(L_best, 8) + ") even when halved " + std::to_string(halvings) +
                         " times; the last accepted values are reported";
          pv_ = acc_pv_;
          restore();
          break;
        }
      } else {
        settled = std::abs(L - L_acc) < slack && change(acc_pv_, pv_) < opt_.param_tolerance;
      }
    }
    if (newton) {
      pv_ = acc_pv_;  // (e) starts from the accepted values and their states
      restore();
      if (static_cast<int>(std::count(res_.step_newton.begin(), res_.step_newton.end(), 1)) >= opt_.max_newton) {
        res_.message = "not converged: Newton step limit (" + std::to_string(opt_.max_newton) + ")";
        pv_ = acc_pv_;
        restore();
        break;
      }
      const NewtonOutcome o = newton_step(L_acc, slack, rise_allowed);
      if (!o.moved) {
        res_.converged = o.converged;
        if (!o.note.empty()) res_.message = std::string(o.converged ? "" : "not converged: ") + o.note;
        break;
      }
      L = o.L;
      halvings = o.backtracks;
      settled = o.converged;
      res_.converged = false;  // until a Newton step settles
    }
    const double rel = change(acc_pv_, pv_);
    last_rel = rel;
    res_.m2ll_trace.push_back(L);
    res_.step_halvings.push_back(halvings);
    res_.step_extrapolation.push_back(factor);
    res_.step_newton.push_back(newton ? 1 : 0);
    res_.outer_wall_s.push_back(seconds_since(t_iter));
    res_.outer_iterations = outer;
    if (opt_.on_iteration) opt_.on_iteration(outer, L, rel, factor, halvings, res_.outer_wall_s.back());
    L_acc = L;
    L_best = std::min(L_best, L);
    acc_pv_ = pv_;
    snapshot();
    if (settled && !newton && opt_.max_newton > 0 && opt_.newton_check) {
      // The alternation has settled at its fixed point; (e) checks the gradient of the Laplace
      // -2LL there and moves on to its minimum if that lies elsewhere. Converged already if the
      // outer iteration limit leaves no room for the check.
      res_.converged = true;
      newton = true;
      settled = false;
    }
    if (settled) {
      res_.converged = true;
      break;
    }
    checkpoint(false);
    if (opt_.stop && opt_.stop->load(std::memory_order_relaxed)) {  // resumable from that checkpoint
      res_.interrupted = true;
      res_.message = "interrupted after outer iteration " + std::to_string(outer);
      return res_;
    }
  }
  checkpoint(true);  // the loop's end: a resume only recomputes the outputs
  outputs();
  return res_;
}

// The result at the reported values and modes: standard errors from the model linearised
// there, the sds and correlations of Omega by the delta method, per-patient outputs.
void PopulationFit::outputs() {
  relinearise();
  if (!lin_.empty()) {
    standard_errors(x_of(pv_));
    const Vec th = theta_of(pv_);
    const Vec gm = th.head(G_);
    res_.m2ll_linearised = linearised_m2ll_mat(lin_, sh_.cov(pv_.lx), pv_.sigma, static_cast<int>(G_), nullptr, nullptr,
                                               &hold_, &gm);
  }
  PopulationResult& res = res_;
  as_vectors(pv_, res.beta, res.phi, res.omega, res.omega_corr);
  const Vec sd = Eigen::Map<const Vec>(res.omega.data(), R_);
  const RowMat W = sh_.cov(pv_.lx);
  res.omega_cov.assign(W.data(), W.data() + W.size());
  res.omega_corr_se.assign(static_cast<size_t>(R_ * R_), kNaN);
  // Delta method: derivatives of (sd_j, corr_jk) in lx by central differences of the closed form.
  const Eigen::Index S = sh_.size(), Q = R_ + static_cast<Eigen::Index>(sh_.off.size());
  auto derived = [&](const Vec& lx) {
    Vec s;
    Mat c;
    sh_.sd_corr(lx, s, c);
    Vec q(Q);
    q.head(R_) = s;
    for (size_t m = 0; m < sh_.off.size(); ++m) q(R_ + static_cast<Eigen::Index>(m)) = c(sh_.off[m].first, sh_.off[m].second);
    return q;
  };
  Mat D(Q, S);
  for (Eigen::Index k = 0; k < S; ++k) {
    Vec up = pv_.lx, dn = pv_.lx;
    up(k) += 1e-6, dn(k) -= 1e-6;
    D.col(k) = (derived(up) - derived(dn)) / 2e-6;
  }
  // No patient evaluated: no standard errors of the variance parameters (cov_x_ was never formed).
  const Mat Cq = cov_x_.rows() >= S && cov_x_.cols() >= S ? Mat(D * cov_x_.topLeftCorner(S, S) * D.transpose())
                                                          : Mat(Mat::Constant(Q, Q, kNaN));
  res.omega_se.resize(R_);
  for (Eigen::Index j = 0; j < R_; ++j) {
    res.omega_se[j] = Cq(j, j) > 0 ? std::sqrt(Cq(j, j)) : kNaN;
    if (pv_.lx(j) < kLnOmegaLo + 1e-3) {  // on the boundary: no curvature to read a SE from
      res.omega_se[j] = kNaN;
      res.message += (res.message.empty() ? "" : "; ") + opt_.random_names[j] +
                     ": random-effect sd at its lower limit 1e-4 (no between-patient variation found)";
    }
  }
  // A random effect the readings carry no information on (its column of every A_i ~ 0, e.g. an
  // exercise parameter on readings at rest): its sd does not move the objective, so the value
  // reported is where the search left it, not an estimate.
  for (Eigen::Index j = 0; j < R_ && !lin_.empty(); ++j) {
    double info = 0;  // sum_i |A_i e_j|^2 / sigma^2: the readings' information on eta_j
    for (const auto& l : lin_)
      for (int k = 0; k < l.n; ++k) info += l.A[static_cast<size_t>(k * R_ + j)] * l.A[static_cast<size_t>(k * R_ + j)];
    if (info / (pv_.sigma * pv_.sigma) * sd(j) * sd(j) >= 1e-10) continue;
    res.omega_se[j] = kNaN;
    res.message += (res.message.empty() ? "" : "; ") + opt_.random_names[j] +
                   ": random effect without information in the readings (they do not depend on it): its sd " +
                   significant(sd(j), 3) + " is not an estimate (no standard error)";
  }
  for (size_t m = 0; m < sh_.off.size(); ++m) {
    const Eigen::Index q = R_ + static_cast<Eigen::Index>(m), j = sh_.off[m].first, k = sh_.off[m].second;
    res.omega_corr_se[j * R_ + k] = res.omega_corr_se[k * R_ + j] = Cq(q, q) > 0 ? std::sqrt(Cq(q, q)) : kNaN;
  }
  for (Eigen::Index k = 0; k < G_; ++k)
    if (!lin_.empty() && std::isnan(se_gamma_[k]))
      res.message += (res.message.empty() ? "" : "; ") + (k < B_ ? opt_.beta_names[k] : opt_.shared_names[k - B_]) +
                     ": no information in the readings (held at its start, no standard error)";
  res.sigma = pv_.sigma;
  if (se_gamma_.size() < static_cast<size_t>(G_)) se_gamma_.assign(G_, kNaN);  // no patient evaluated
  if (se_x_.empty()) se_x_.assign(std::max<Eigen::Index>(X_, 1), kNaN);
  res.beta_se.assign(se_gamma_.begin(), se_gamma_.begin() + B_);
  res.phi_se.assign(se_gamma_.begin() + B_, se_gamma_.end());
  res.sigma_se = sigma_known_ ? 0.0 : pv_.sigma * se_x_.back();
  res.gamma_cov = cov_;
  Mat etas(0, R_);
  res.patients.resize(N_);
  for (size_t i = 0; i < N_; ++i) {
    PatientState& s = st_[i];
    PopulationPatientResult& out = res.patients[i];
    out.status = s.used ? s.status : FitStatus::Failed;
    out.message = s.message;
    out.simulations = s.sims;
    res.simulations += s.sims;
    out.eta.assign(R_, kNaN);
    out.psi = out.eta_se = out.eta;
    if (!s.used || s.r.empty()) continue;
    const Eigen::Index n = static_cast<Eigen::Index>(s.r.size());
    const Eigen::Map<const Vec> r(s.r.data(), n);
    const auto [A, H] = at_mode(s, pv_);
    const Mat Hi = H.ldlt().solve(Mat::Identity(R_, R_));
    for (Eigen::Index j = 0; j < R_; ++j) {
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
    etas.conservativeResize(etas.rows() + 1, R_);
    etas.row(etas.rows() - 1) = s.eta.transpose();
  }
  res.shrinkage.assign(R_, kNaN);
  if (etas.rows() > 1)
    for (Eigen::Index j = 0; j < R_; ++j) {
      const Vec c = etas.col(j).array() - etas.col(j).mean();
      res.shrinkage[j] = 1 - std::sqrt(c.squaredNorm() / (etas.rows() - 1)) / sd(j);
    }
  res.n_params = static_cast<int>(G_ + X_);
  res.m2ll = res.n_patients_used > 0 ? laplace_m2ll(st_, pv_) : kNaN;
  const double k = res.n_params, n = res.n_obs;
  res.aic = res.m2ll + 2 * k;
  res.aicc = n - k - 1 > 0 ? res.aic + 2 * k * (k + 1) / (n - k - 1) : kNaN;
  res.bic = res.m2ll + k * std::log(n);
  const std::string notes = res.message;
  if (res.n_patients_used > 0) {
    if (res.converged)
      res.message = "converged after " + std::to_string(res.outer_iterations) + " outer iterations";
    else if (notes.rfind("not converged", 0) != 0 && notes.rfind("too few", 0) != 0)
      res.message = "not converged: outer iteration limit (" + std::to_string(opt_.max_outer) + ")";
    else
      res.message.clear();
    if (!notes.empty()) res.message += (res.message.empty() ? "" : "; ") + notes;
  }
  const size_t excluded = N_ - static_cast<size_t>(res.n_patients_used);
  if (excluded > 0) res.message += "; " + std::to_string(excluded) + " patient(s) excluded";
  res.wall_s = seconds_since(t_start_);
}

}  // namespace

PopulationResult fit_population(const std::vector<PopulationPatient>& patients, const PopulationOptions& opt) {
  PopulationFit fit(patients, opt);
  return fit.run();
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
