#include "studies/sensitivity.hpp"

#include <cmath>
#include <stdexcept>

#include <boost/math/distributions/normal.hpp>

#include "studies/design.hpp"

namespace cvsid::studies {

namespace {

// S1 and ST of every factor for output q over the base samples idx (block index list).
void sobol_estimates(std::span<const double> Y, std::size_t P, std::size_t Q, std::size_t q,
                     std::span<const std::size_t> idx, double* S1, double* ST) {
  const std::size_t rows = P + 2, n = idx.size();
  auto y = [&](std::size_t i, std::size_t row) { return Y[(i * rows + row) * Q + q]; };
  double mean = 0;
  for (std::size_t i : idx) mean += y(i, 0) + y(i, P + 1);
  mean /= 2.0 * n;
  double var = 0;
  for (std::size_t i : idx) {
    const double a = y(i, 0) - mean, b = y(i, P + 1) - mean;
    var += a * a + b * b;
  }
  var /= 2.0 * n;
  for (std::size_t j = 0; j < P; ++j) {
    double s1 = 0, st = 0;
    for (std::size_t i : idx) {
      const double fa = y(i, 0), fb = y(i, P + 1), fab = y(i, 1 + j);
      s1 += (fb - mean) * (fab - fa);  // centred: same expectation, far less variance
      st += (fa - fab) * (fa - fab);
    }
    S1[j] = var > 0 ? s1 / n / var : NAN;
    ST[j] = var > 0 ? 0.5 * st / n / var : NAN;
  }
}

double sample_sd(const std::vector<double>& v) {
  if (v.size() < 2) return NAN;
  double m = 0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

}  // namespace

SobolIndices sobol_indices(std::span<const double> Y, std::size_t N, std::size_t P, std::size_t Q, int bootstrap,
                           double confidence, std::uint64_t seed) {
  // The study config has checked N and confidence (study_config.cpp): these are the caller's bugs.
  if (Y.size() != N * (P + 2) * Q) throw std::invalid_argument("sobol_indices: Y must have N (P + 2) rows of Q outputs");
  if (!(confidence > 0 && confidence < 1)) throw std::invalid_argument("sobol_indices: confidence must be within (0, 1)");
  SobolIndices r;
  r.S1.assign(P * Q, NAN);
  r.ST = r.S1_conf = r.ST_conf = r.S1;
  const double z = boost::math::quantile(boost::math::normal(), 0.5 + confidence / 2);
  const std::size_t rows = P + 2;
  std::vector<double> s1(P), st(P);
  for (std::size_t q = 0; q < Q; ++q) {
    std::vector<std::size_t> ok;  // base samples whose whole block is finite for output q
    for (std::size_t i = 0; i < N; ++i) {
      bool fin = true;
      for (std::size_t k = 0; k < rows && fin; ++k) fin = std::isfinite(Y[(i * rows + k) * Q + q]);
      if (fin) ok.push_back(i);
    }
    if (ok.size() < 2) continue;
    sobol_estimates(Y, P, Q, q, ok, s1.data(), st.data());
    for (std::size_t j = 0; j < P; ++j) r.S1[j * Q + q] = s1[j], r.ST[j * Q + q] = st[j];
    if (bootstrap < 2) continue;
    std::vector<std::vector<double>> b1(P), bt(P);
    std::vector<std::size_t> pick(ok.size());
    for (int b = 0; b < bootstrap; ++b) {
      Stream s(seed, kBootstrap, static_cast<std::uint64_t>(b));
      for (auto& p : pick) p = ok[s.below(ok.size())];
      sobol_estimates(Y, P, Q, q, pick, s1.data(), st.data());
      for (std::size_t j = 0; j < P; ++j) b1[j].push_back(s1[j]), bt[j].push_back(st[j]);
    }
    for (std::size_t j = 0; j < P; ++j) {
      r.S1_conf[j * Q + q] = z * sample_sd(b1[j]);
      r.ST_conf[j * Q + q] = z * sample_sd(bt[j]);
    }
  }
  return r;
}

MorrisIndices morris_indices(std::span<const double> unit, std::span<const double> X, std::span<const double> Y,
                             std::size_t r, std::size_t P, std::size_t Q) {
  const std::size_t rows = P + 1;
  if (unit.size() != r * rows * P || X.size() != unit.size() || Y.size() != r * rows * Q)
    throw std::invalid_argument("morris_indices: unit and X need r (P + 1) rows of P factors, Y of Q outputs");
  std::vector<std::vector<double>> ee(P * Q);
  for (std::size_t t = 0; t < r; ++t)
    for (std::size_t k = 0; k + 1 < rows; ++k) {
      const std::size_t i0 = t * rows + k, i1 = i0 + 1;
      std::size_t moved = P;
      for (std::size_t j = 0; j < P; ++j)
        if (unit[i1 * P + j] != unit[i0 * P + j]) {
          if (moved != P) throw std::invalid_argument("morris_indices: a trajectory step moves more than one factor");
          moved = j;
        }
      if (moved == P) throw std::invalid_argument("morris_indices: a trajectory step moves no factor");
      const double dx = X[i1 * P + moved] - X[i0 * P + moved];
      for (std::size_t q = 0; q < Q; ++q) {
        const double e = (Y[i1 * Q + q] - Y[i0 * Q + q]) / dx;
        if (std::isfinite(e)) ee[moved * Q + q].push_back(e);
      }
    }
  MorrisIndices m;
  m.mu_star.assign(P * Q, NAN);
  m.mu = m.sigma = m.mu_star;
  for (std::size_t c = 0; c < P * Q; ++c) {
    const auto& v = ee[c];
    if (v.empty()) continue;
    double s = 0, sa = 0;
    for (double e : v) s += e, sa += std::abs(e);
    m.mu[c] = s / static_cast<double>(v.size());
    m.mu_star[c] = sa / static_cast<double>(v.size());
    m.sigma[c] = sample_sd(v);
  }
  return m;
}

}  // namespace cvsid::studies
