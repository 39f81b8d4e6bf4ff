#include "fitting/eigen.hpp"  // first: see there

#include "fitting/population_diagnostics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <tuple>

#include "base/error.hpp"
#include "base/format.hpp"
#include "fitting/bytes.hpp"
#include "fitting/cohort_runner.hpp"

namespace cvsid::fitting {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPercentiles[3] = {5, 50, 95};
// The 95 % band of each simulated percentile: its 2.5th and 97.5th percentile over replicates.
constexpr double kBandLow = 2.5, kBandHigh = 97.5;
// Stream tags: a VPC draw and a bootstrap draw never share a stream for the same seed.
constexpr std::uint32_t kVpcStream = 0x56504331, kBootstrapStream = 0x424f4f54;

using eigen::Mat, eigen::Vec, eigen::RowMat;

std::mt19937_64 stream(std::uint64_t seed, std::uint32_t tag, std::uint64_t a, std::uint64_t b) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32), tag,
                    static_cast<std::uint32_t>(a), static_cast<std::uint32_t>(a >> 32), static_cast<std::uint32_t>(b),
                    static_cast<std::uint32_t>(b >> 32)};
  return std::mt19937_64(seq);
}

// A square root L of a covariance (L L' = S): Cholesky, or the symmetric root of its
// non-negative eigenvalues when S is only semi-definite (a correlation of +-1, an omega at 0).
Mat covariance_root(const Mat& S) {
  const Eigen::LLT<Mat> llt(S);
  if (llt.info() == Eigen::Success) return llt.matrixL();
  const Eigen::SelfAdjointEigenSolver<Mat> es(S);
  return es.eigenvectors() * es.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal() * es.eigenvectors().transpose();
}

// What one patient contributes, as the process evaluating it found it.
struct PatientRecord {
  std::string message;               // non-empty: no diagnostics for this patient
  std::vector<double> ipred, pred_sim, A;  // (n), (n), (n x R)
  std::vector<double> sims;          // (K x n) simulated readings with residual error
  std::int64_t simulations = 0;
};

std::vector<char> pack(const PatientRecord& p) {
  ByteWriter w;
  w.str(p.message);
  for (const auto* v : {&p.ipred, &p.pred_sim, &p.A, &p.sims}) w.vec(*v);
  w.pod(p.simulations);
  return std::move(w.b);
}

PatientRecord unpack_record(const std::vector<char>& b) {
  ByteReader rd{b.data(), b.size(), "population diagnostics: patient record"};
  PatientRecord p;
  p.message = rd.str();
  for (auto* v : {&p.ipred, &p.pred_sim, &p.A, &p.sims}) *v = rd.vec();
  p.simulations = rd.pod<std::int64_t>();
  return p;
}

std::vector<double> join(const Vec& psi, const std::vector<double>& phi) {
  std::vector<double> v(psi.data(), psi.data() + psi.size());
  v.insert(v.end(), phi.begin(), phi.end());
  return v;
}

// Patient i: the model at its mode (IPRED, A), at the typical values (PRED) and, for each VPC
// replicate, at eta drawn from N(0, Omega) with N(0, sigma^2) residual error added.
PatientRecord evaluate_patient(const PopulationPatient& pt, const PopulationPatientResult& pr, std::size_t i,
                               const PopulationResult& r, const Mat& omega_root, const DiagnosticsOptions& opt) {
  PatientRecord rec;
  const Eigen::Index R = static_cast<Eigen::Index>(r.omega.size()), B = static_cast<Eigen::Index>(r.beta.size());
  const std::size_t n = pr.reading_data.size();
  std::unique_ptr<PatientModel> model = pt.make();
  std::vector<double> res, jac;
  std::string msg;
  auto predict = [&](const Vec& psi, std::vector<double>& f) {
    ++rec.simulations;
    if (!model->eval(join(psi, r.phi), res, jac, msg) || res.size() != n) return false;
    f.resize(n);
    for (std::size_t k = 0; k < n; ++k) f[k] = pr.reading_data[k] + res[k];
    return true;
  };
  const Vec psi = Eigen::Map<const Vec>(pr.psi.data(), R);
  if (!predict(psi, rec.ipred)) {
    rec.message = "model failed at the mode: " + msg;
    return rec;
  }
  const std::size_t P = jac.size() / std::max<std::size_t>(n, 1);
  rec.A.resize(n * R);
  for (std::size_t k = 0; k < n; ++k)
    for (Eigen::Index j = 0; j < R; ++j) rec.A[k * R + j] = jac[k * P + j];
  const Eigen::Map<const RowMat> X(pt.design.data(), R, B);
  const Vec mu = X * Eigen::Map<const Vec>(r.beta.data(), B);
  const Vec lo = Eigen::Map<const Vec>(opt.psi_lo.data(), R), hi = Eigen::Map<const Vec>(opt.psi_hi.data(), R);
  if (!predict(mu.cwiseMax(lo).cwiseMin(hi), rec.pred_sim)) rec.pred_sim.assign(n, kNaN);
  rec.sims.assign(static_cast<std::size_t>(opt.vpc_replicates) * n, kNaN);
  std::vector<double> f;
  for (int k = 0; k < opt.vpc_replicates; ++k) {
    std::mt19937_64 rng = stream(opt.seed, kVpcStream, i, static_cast<std::uint64_t>(k));
    std::normal_distribution<double> z(0.0, 1.0);
    Vec u(R);
    for (Eigen::Index j = 0; j < R; ++j) u(j) = z(rng);
    const Vec eta = omega_root * u;
    std::vector<double> eps(n);
    for (double& e : eps) e = r.sigma * z(rng);  // drawn before the run: a failed run shifts no stream
    if (!predict((mu + eta).cwiseMax(lo).cwiseMin(hi), f)) continue;
    for (std::size_t m = 0; m < n; ++m) rec.sims[k * n + m] = f[m] + eps[m];
  }
  return rec;
}

// Every patient's record on every process (patient i evaluated on rank i % size).
std::vector<PatientRecord> evaluate_all(const std::vector<PopulationPatient>& patients, const PopulationResult& r,
                                        const DiagnosticsOptions& opt) {
  const std::size_t N = patients.size(), R = r.omega.size();
  const std::size_t rank = opt.comm ? static_cast<std::size_t>(opt.comm->rank()) : 0;
  const std::size_t ranks = opt.comm ? static_cast<std::size_t>(opt.comm->size()) : 1;
  const std::vector<double> om = omega_matrix(r);
  const Mat root = covariance_root(Eigen::Map<const RowMat>(om.data(), static_cast<Eigen::Index>(R), static_cast<Eigen::Index>(R)));
  std::vector<PatientRecord> recs(N);
  std::vector<std::size_t> pending;
  for (std::size_t i = rank; i < N; i += ranks) pending.push_back(i);
  LocalSource src(pending, [](std::size_t, FitResult&&) {});
  run_cohort(src, opt.threads, [&](std::size_t i) {
    const PopulationPatientResult& pr = r.patients[i];
    if (pr.status == FitStatus::Failed || pr.n == 0) {
      recs[i].message = "excluded from the fit";
    } else if (pr.reading_data.size() != static_cast<std::size_t>(pr.n)) {
      recs[i].message = "the model does not describe its readings";
    } else {
      try {
        recs[i] = evaluate_patient(patients[i], pr, i, r, root, opt);
      } catch (const std::exception& e) {
        recs[i] = PatientRecord{};
        recs[i].message = std::string("model failed: ") + e.what();
      }
    }
    return FitResult{};
  });
  if (!opt.comm) return recs;
  std::vector<std::vector<char>> bytes(N);
  for (std::size_t i : pending) bytes[i] = pack(recs[i]);
  opt.comm->share(bytes);
  for (std::size_t i = 0; i < N; ++i)
    if (i % ranks != rank) recs[i] = unpack_record(bytes[i]);
  return recs;
}

// CWRES of one patient (Hooker et al. 2007, FOCE): V^-1/2 (y - E), E = IPRED - A eta_hat the
// linearised prediction at eta = 0, V = A Omega A' + sigma^2 I; the symmetric root of V, so a
// residual stays with its reading whatever the readings' order.
void patient_cwres(const PatientRecord& rec, const PopulationPatientResult& pr, const Mat& omega, double sigma,
                   std::vector<double>& out) {
  const Eigen::Index n = pr.n, R = omega.rows();
  const Eigen::Map<const RowMat> A(rec.A.data(), n, R);
  const Vec eta = Eigen::Map<const Vec>(pr.eta.data(), R);
  const Vec e = Eigen::Map<const Vec>(pr.reading_data.data(), n) - (Eigen::Map<const Vec>(rec.ipred.data(), n) - A * eta);
  Mat V = A * omega * A.transpose();
  V.diagonal().array() += sigma * sigma;
  const Eigen::SelfAdjointEigenSolver<Mat> es(V);
  const Vec c = es.eigenvectors() * es.eigenvalues().cwiseInverse().cwiseSqrt().asDiagonal() *
                (es.eigenvectors().transpose() * e);
  out.insert(out.end(), c.data(), c.data() + n);
}

using BinKey = std::tuple<std::string, std::string, int>;  // stratum, kind, stage

// The stage of each reading of patient pr (VpcBinning::reading: rank of its time among the
// patient's distinct times of that kind; time: the pooled time bin).
std::vector<int> stages(const PopulationPatientResult& pr, const DiagnosticsOptions& opt, const std::vector<double>& edges) {
  std::vector<int> st(pr.reading_time_s.size());
  for (std::size_t k = 0; k < st.size(); ++k) {
    const double t = pr.reading_time_s[k];
    if (opt.binning == VpcBinning::time) {
      st[k] = static_cast<int>(std::upper_bound(edges.begin(), edges.end(), t) - edges.begin());
      continue;
    }
    std::vector<double> ts;
    for (std::size_t m = 0; m < st.size(); ++m)
      if (pr.reading_kind[m] == pr.reading_kind[k]) ts.push_back(pr.reading_time_s[m]);
    std::sort(ts.begin(), ts.end());
    ts.erase(std::unique(ts.begin(), ts.end()), ts.end());
    st[k] = static_cast<int>(std::lower_bound(ts.begin(), ts.end(), t) - ts.begin());
  }
  return st;
}

// Interior edges of opt.time_bins equal-count bins of the pooled reading times.
std::vector<double> time_edges(const PopulationResult& r, const std::vector<PatientRecord>& recs, const DiagnosticsOptions& opt) {
  std::vector<double> ts;
  for (std::size_t i = 0; i < recs.size(); ++i)
    if (recs[i].message.empty()) ts.insert(ts.end(), r.patients[i].reading_time_s.begin(), r.patients[i].reading_time_s.end());
  std::vector<double> edges;
  for (int b = 1; b < opt.time_bins; ++b) edges.push_back(percentile(ts, 100.0 * b / opt.time_bins));
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  return edges;
}

// The VPC bins from every patient's records; d.vpc_bin (one per reading) is filled on the way.
void build_vpc(const PopulationResult& r, const std::vector<PatientRecord>& recs, const DiagnosticsOptions& opt,
               PopulationDiagnostics& d) {
  const int K = opt.vpc_replicates;
  const std::vector<double> edges = opt.binning == VpcBinning::time ? time_edges(r, recs, opt) : std::vector<double>{};
  struct Members {
    std::vector<double> obs, time;
    std::vector<std::pair<std::size_t, std::size_t>> at;  // (patient, reading)
  };
  std::map<BinKey, Members> bins;
  std::vector<std::pair<BinKey, std::size_t>> reading_bin;  // per diagnosed reading, in output order
  for (std::size_t i = 0; i < recs.size(); ++i) {
    const auto& pr = r.patients[i];
    if (!recs[i].message.empty()) continue;
    const std::vector<int> st = stages(pr, opt, edges);
    const std::string stratum = opt.strata.empty() ? "all" : opt.strata[i];
    for (std::size_t k = 0; k < st.size(); ++k) {
      Members& m = bins[{stratum, pr.reading_kind[k], st[k]}];
      m.obs.push_back(pr.reading_data[k]);
      m.time.push_back(pr.reading_time_s[k]);
      m.at.emplace_back(i, k);
    }
  }
  std::map<BinKey, std::int64_t> index;
  std::size_t inside = 0, total = 0;
  for (auto& [key, m] : bins) {
    VpcBin b;
    std::tie(b.stratum, b.kind, b.stage) = key;
    b.n_obs = static_cast<int>(m.obs.size());
    b.time_lo = *std::min_element(m.time.begin(), m.time.end());
    b.time_hi = *std::max_element(m.time.begin(), m.time.end());
    b.time_median = percentile(m.time, 50);
    for (int q = 0; q < 3; ++q) b.observed[q] = percentile(m.obs, kPercentiles[q]);
    b.replicate.assign(static_cast<std::size_t>(K) * 3, kNaN);
    std::vector<double> sim(m.at.size());
    for (int k = 0; k < K; ++k) {
      for (std::size_t a = 0; a < m.at.size(); ++a) {
        const auto [i, j] = m.at[a];
        sim[a] = recs[i].sims[static_cast<std::size_t>(k) * r.patients[i].reading_data.size() + j];
      }
      for (int q = 0; q < 3; ++q) b.replicate[k * 3 + q] = percentile(sim, kPercentiles[q]);
    }
    for (int q = 0; q < 3; ++q) {
      std::vector<double> col(K);
      for (int k = 0; k < K; ++k) col[k] = b.replicate[k * 3 + q];
      b.sim_low[q] = percentile(col, kBandLow);
      b.sim_median[q] = percentile(col, 50);
      b.sim_high[q] = percentile(col, kBandHigh);
    }
    const auto in = std::count_if(m.obs.begin(), m.obs.end(), [&](double y) { return y >= b.sim_median[0] && y <= b.sim_median[2]; });
    b.inside90 = static_cast<double>(in) / static_cast<double>(m.obs.size());
    inside += static_cast<std::size_t>(in), total += m.obs.size();
    index[key] = static_cast<std::int64_t>(d.vpc.size());
    d.vpc.push_back(std::move(b));
  }
  d.vpc_coverage90 = total > 0 ? static_cast<double>(inside) / static_cast<double>(total) : kNaN;
  // reading -> bin, in the output's reading order
  std::size_t pos = 0;
  for (std::size_t i = 0; i < recs.size(); ++i) {
    const auto& pr = r.patients[i];
    if (recs[i].message.empty()) {
      const std::vector<int> st = stages(pr, opt, edges);
      const std::string stratum = opt.strata.empty() ? "all" : opt.strata[i];
      for (std::size_t k = 0; k < st.size(); ++k) d.vpc_bin[pos + k] = index[{stratum, pr.reading_kind[k], st[k]}];
    }
    pos += static_cast<std::size_t>(pr.n);
  }
}

}  // namespace

std::vector<double> omega_matrix(const PopulationResult& r) {
  const std::size_t R = r.omega.size();
  if (r.omega_cov.size() == R * R) return r.omega_cov;  // the fitted Omega, correlations included
  std::vector<double> m(R * R, 0.0);
  for (std::size_t j = 0; j < R; ++j) m[j * R + j] = r.omega[j] * r.omega[j];
  return m;
}

namespace {
// Sample sd (n - 1) of the finite entries of v; NaN for fewer than 2.
double sample_sd(const std::vector<double>& v) {
  double n = 0, mean = 0, ss = 0;
  for (double x : v)
    if (std::isfinite(x)) ++n, mean += x;
  if (n < 2) return kNaN;
  mean /= n;
  for (double x : v)
    if (std::isfinite(x)) ss += (x - mean) * (x - mean);
  return std::sqrt(ss / (n - 1));
}
}  // namespace

double eta_shrinkage(const std::vector<double>& etas, std::size_t R, std::size_t j, double omega) {
  std::vector<double> col;
  for (std::size_t i = 0; i * R + j < etas.size(); ++i) col.push_back(etas[i * R + j]);
  return 1 - sample_sd(col) / omega;
}

double epsilon_shrinkage(const std::vector<double>& iwres) { return 1 - sample_sd(iwres); }

double percentile(std::vector<double> v, double q) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return std::isnan(x); }), v.end());
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const double h = (static_cast<double>(v.size()) - 1) * q / 100;
  const auto lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (h - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

double correlation_condition_number(const std::vector<double>& cov, std::size_t n) {
  std::vector<std::size_t> keep;
  for (std::size_t k = 0; k < n; ++k)
    if (std::isfinite(cov[k * n + k]) && cov[k * n + k] > 0) keep.push_back(k);
  if (keep.empty()) return kNaN;
  const Eigen::Index m = static_cast<Eigen::Index>(keep.size());
  Mat C(m, m);
  for (Eigen::Index a = 0; a < m; ++a)
    for (Eigen::Index b = 0; b < m; ++b)
      C(a, b) = cov[keep[a] * n + keep[b]] / std::sqrt(cov[keep[a] * n + keep[a]] * cov[keep[b] * n + keep[b]]);
  const Vec ev = Eigen::SelfAdjointEigenSolver<Mat>(C, Eigen::EigenvaluesOnly).eigenvalues();
  return ev.minCoeff() > 0 ? ev.maxCoeff() / ev.minCoeff() : std::numeric_limits<double>::infinity();
}

void DiagnosticsOptions::validate(std::size_t N, std::size_t R) const {
  if (vpc_replicates < 0) throw InputError("vpc=" + std::to_string(vpc_replicates) + ": must be >= 0 replicates");
  if (vpc_replicates == 1)
    throw InputError("vpc=1: a VPC needs at least 2 replicates (the band is a spread over replicates)");
  if (binning == VpcBinning::time && time_bins < 1)
    throw InputError("vpc_bins=time:" + std::to_string(time_bins) + ": must be >= 1 bin");
  if (!strata.empty() && strata.size() != N)
    throw InputError("vpc_strata: one label per patient (" + std::to_string(N) + "), got " + std::to_string(strata.size()));
  if (psi_lo.size() != R || psi_hi.size() != R) throw InputError("psi_lo/psi_hi: one bound per random-effect parameter");
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
}

PopulationDiagnostics diagnose_population(const std::vector<PopulationPatient>& patients, const PopulationResult& r,
                                          const DiagnosticsOptions& opt) {
  const std::size_t N = patients.size(), R = r.omega.size(), T = r.beta.size() + r.phi.size();
  opt.validate(N, R);
  if (r.patients.size() != N)
    throw InputError("diagnostics: the result holds " + std::to_string(r.patients.size()) + " patients, the input " +
                     std::to_string(N));
  PopulationDiagnostics d;
  d.vpc_replicates = opt.vpc_replicates;
  const std::vector<PatientRecord> recs = evaluate_all(patients, r, opt);
  const std::vector<double> om = omega_matrix(r);
  const Mat omega = Eigen::Map<const RowMat>(om.data(), static_cast<Eigen::Index>(R), static_cast<Eigen::Index>(R));
  std::vector<double> etas;
  for (std::size_t i = 0; i < N; ++i) {
    const auto& pr = r.patients[i];
    const PatientRecord& rec = recs[i];
    d.message.push_back(rec.message);
    d.simulations += rec.simulations;
    if (pr.n == 0) continue;
    if (!rec.message.empty()) {
      for (auto* v : {&d.pred_sim, &d.cwres, &d.iwres}) v->insert(v->end(), static_cast<std::size_t>(pr.n), kNaN);
      continue;
    }
    d.pred_sim.insert(d.pred_sim.end(), rec.pred_sim.begin(), rec.pred_sim.end());
    for (int k = 0; k < pr.n; ++k) d.iwres.push_back((pr.reading_data[k] - rec.ipred[k]) / r.sigma);
    patient_cwres(rec, pr, omega, r.sigma, d.cwres);
    etas.insert(etas.end(), pr.eta.begin(), pr.eta.end());
  }
  d.vpc_bin.assign(d.cwres.size(), -1);
  for (std::size_t j = 0; j < R; ++j) {
    d.eta_shrinkage_sd.push_back(eta_shrinkage(etas, R, j, r.omega[j]));
    d.eta_shrinkage_var.push_back(1 - std::pow(1 - d.eta_shrinkage_sd.back(), 2));
    d.omega_rse.push_back(r.omega_se[j] / r.omega[j]);
  }
  d.eps_shrinkage = epsilon_shrinkage(d.iwres);
  for (std::size_t k = 0; k < r.beta.size(); ++k) d.theta_rse.push_back(r.beta_se[k] / std::abs(r.beta[k]));
  for (std::size_t k = 0; k < r.phi.size(); ++k) d.theta_rse.push_back(r.phi_se[k] / std::abs(r.phi[k]));
  d.sigma_rse = r.sigma_se / r.sigma;
  d.condition_number = r.gamma_cov.size() == T * T ? correlation_condition_number(r.gamma_cov, T) : kNaN;
  if (opt.vpc_replicates > 0) build_vpc(r, recs, opt, d);
  return d;
}

// ---------------------------------------------------------------- bootstrap

namespace {
std::vector<char> pack(const BootstrapReplicate& b) {
  ByteWriter w;
  w.pod<std::int32_t>(b.index);
  w.pod<std::uint64_t>(b.sample.size());
  for (auto s : b.sample) w.pod<std::int64_t>(s);
  w.pod<std::uint8_t>(b.converged);
  w.str(b.message);
  w.vec(b.estimate);
  w.pod(b.m2ll);
  return std::move(w.b);
}

BootstrapReplicate unpack_replicate(const std::vector<char>& bytes) {
  ByteReader rd{bytes.data(), bytes.size(), "bootstrap replicate"};
  BootstrapReplicate b;
  b.index = rd.pod<std::int32_t>();
  const auto n = rd.pod<std::uint64_t>();
  if (n > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < n; ++k) b.sample.push_back(rd.pod<std::int64_t>());
  b.converged = rd.pod<std::uint8_t>() != 0;
  b.message = rd.str();
  b.estimate = rd.vec();
  b.m2ll = rd.pod<double>();
  return b;
}

BootstrapReplicate run_replicate(int index, const std::vector<PopulationPatient>& patients, const std::vector<std::size_t>& used,
                                 const PopulationOptions& fit, const PopulationResult& r, const BootstrapOptions& opt) {
  BootstrapReplicate b;
  b.index = index;
  std::mt19937_64 rng = stream(opt.seed, kBootstrapStream, static_cast<std::uint64_t>(index), 0);
  std::uniform_int_distribution<std::size_t> pick(0, used.size() - 1);
  std::vector<PopulationPatient> sample;
  for (std::size_t k = 0; k < used.size(); ++k) {
    const std::size_t i = used[pick(rng)];
    b.sample.push_back(static_cast<std::int64_t>(i));
    sample.push_back(patients[i]);
  }
  PopulationOptions o = fit;
  o.beta0 = r.beta, o.phi0 = r.phi, o.omega0 = r.omega;
  for (double& w : o.omega0) w = std::clamp(w, 1e-4, 9.0);  // validate()'s open range (0, 10)
  if (fit.sigma == 0) o.sigma0 = r.sigma;
  o.threads = opt.threads;
  o.comm = nullptr, o.resume = nullptr, o.on_checkpoint = nullptr, o.on_iteration = nullptr;
  try {
    const PopulationResult br = fit_population(sample, o);
    b.converged = br.converged && br.n_patients_used > 0;
    b.message = br.message;
    b.estimate = estimate_vector(br, fit.sigma > 0);
    b.m2ll = br.m2ll;
  } catch (const std::exception& e) {
    b.message = std::string("failed: ") + e.what();
    b.estimate.assign(estimate_vector(r, fit.sigma > 0).size(), kNaN);
    b.m2ll = kNaN;
  }
  return b;
}
}  // namespace

void BootstrapOptions::validate() const {
  if (replicates < 0) throw InputError("bootstrap=" + std::to_string(replicates) + ": must be >= 0 replicates");
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
}

std::vector<std::string> bootstrap_param_names(const PopulationOptions& fit) {
  std::vector<std::string> v = fit.beta_names;
  v.insert(v.end(), fit.shared_names.begin(), fit.shared_names.end());
  for (const auto& n : fit.random_names) v.push_back("omega:" + n);
  if (fit.sigma == 0) v.push_back("sigma");
  return v;
}

std::vector<double> estimate_vector(const PopulationResult& r, bool sigma_known) {
  std::vector<double> v = r.beta;
  v.insert(v.end(), r.phi.begin(), r.phi.end());
  v.insert(v.end(), r.omega.begin(), r.omega.end());
  if (!sigma_known) v.push_back(r.sigma);
  return v;
}

std::vector<BootstrapReplicate> bootstrap_population(const std::vector<PopulationPatient>& patients,
                                                     const PopulationOptions& fit, const PopulationResult& r,
                                                     const BootstrapOptions& opt) {
  opt.validate();
  std::vector<std::size_t> used;
  for (std::size_t i = 0; i < r.patients.size(); ++i)
    if (r.patients[i].status != FitStatus::Failed && r.patients[i].n > 0) used.push_back(i);
  // One patient resampled is always the fit's own data: intervals of width 0, not uncertainty.
  if (opt.replicates > 0 && used.size() < 2)
    throw InputError("bootstrap=" + std::to_string(opt.replicates) + ": cannot start, the fit used " +
                     (used.empty() ? std::string("no patient") : "1 patient") +
                     " (case resampling needs at least 2: every replicate would be the fit's own data)");
  const std::size_t rank = opt.comm ? static_cast<std::size_t>(opt.comm->rank()) : 0;
  const std::size_t ranks = opt.comm ? static_cast<std::size_t>(opt.comm->size()) : 1;
  std::map<int, BootstrapReplicate> have;
  {  // rank 0's finished replicates on every process
    ByteWriter w;
    w.pod<std::uint64_t>(opt.done.size());
    for (const auto& b : opt.done) {
      const std::vector<char> one = pack(b);
      w.str(std::string(one.begin(), one.end()));
    }
    std::vector<char> bytes = std::move(w.b);
    if (opt.comm) opt.comm->broadcast(bytes);
    ByteReader rd{bytes.data(), bytes.size(), "bootstrap: finished replicates"};
    const auto n = rd.pod<std::uint64_t>();
    for (std::uint64_t k = 0; k < n; ++k) {
      const std::string s = rd.str();
      BootstrapReplicate b = unpack_replicate(std::vector<char>(s.begin(), s.end()));
      if (b.index >= 0 && b.index < opt.replicates) have[b.index] = std::move(b);
    }
  }
  std::vector<int> pending;
  for (int b = 0; b < opt.replicates; ++b)
    if (!have.count(b)) pending.push_back(b);
  // Rounds of one replicate per process; after each, every process gets every new replicate.
  for (std::size_t start = 0; start < pending.size(); start += ranks) {
    std::vector<std::vector<char>> rec(ranks);
    if (start + rank < pending.size()) rec[rank] = pack(run_replicate(pending[start + rank], patients, used, fit, r, opt));
    if (opt.comm) opt.comm->share(rec);
    for (std::size_t p = 0; p < ranks && start + p < pending.size(); ++p) {
      BootstrapReplicate b = unpack_replicate(rec[p]);
      if (rank == 0 && opt.on_replicate) opt.on_replicate(b);
      have[b.index] = std::move(b);
    }
  }
  std::vector<BootstrapReplicate> out;
  for (auto& [k, b] : have) out.push_back(std::move(b));
  return out;
}

BootstrapSummary summarise_bootstrap(const std::vector<BootstrapReplicate>& reps, std::size_t n_params) {
  BootstrapSummary s;
  std::vector<std::vector<double>> cols(n_params);
  for (const auto& b : reps) {
    if (!b.converged || b.estimate.size() != n_params) continue;
    ++s.n_used;
    for (std::size_t p = 0; p < n_params; ++p) cols[p].push_back(b.estimate[p]);
  }
  for (const auto& c : cols) {
    s.low.push_back(percentile(c, kBandLow));
    s.median.push_back(percentile(c, 50));
    s.high.push_back(percentile(c, kBandHigh));
  }
  return s;
}

}  // namespace cvsid::fitting
