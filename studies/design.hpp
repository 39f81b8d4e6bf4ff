// Sampling designs of parameter studies (`cvsid study`): the unit-hypercube designs and the
// mapping of design coordinates onto factor values through each factor's distribution.
//
// A design is an (M, P) row-major matrix of coordinates u in [0, 1] (`unit`), one column per
// factor, mapped column by column to factor values (`values`) by Factor::value (inverse CDF):
//   grid      full factorial, first factor slowest (C order). A continuous factor with L levels
//             takes u = k/(L-1) (u = 0.5 when L = 1); a categorical one with n categories takes
//             u = (k + 0.5)/n, i.e. every category once.  M = product of the levels.
//   lhs       Latin hypercube (McKay, Beckman & Conover 1979): u_ij = (pi_j(i) + U_ij) / M with an
//             independent random permutation pi_j per column and U_ij uniform in (0, 1); every
//             column has exactly one point in each of the M strata [k/M, (k+1)/M).
//   saltelli  Sobol/Saltelli scheme (Saltelli et al. 2010, Comput. Phys. Commun. 181, 259): the
//             first N points (origin excluded) of the 2P-dimensional Sobol sequence with Joe & Kuo's
//             direction numbers (new-joe-kuo-6.21201, as shipped in Boost.Random's sobol engine;
//             S. Joe, F. Y. Kuo, SIAM J. Sci. Comput. 30, 2635, 2008) split into A (columns 0..P-1)
//             and B (P..2P-1). Base sample i contributes the block of P + 2 consecutive rows
//             A_i, AB_i^(1), ..., AB_i^(P), B_i, where AB^(j) is A with column j taken from B.
//             M = N (P + 2). Deterministic (the seed is not used).
//   morris    r trajectories of P + 1 points on a p-level grid (Morris 1991, Technometrics 33,
//             161): p even, step Delta = p / (2 (p - 1)); a random base point on the levels
//             {0, 1/(p-1), ..., 1 - Delta}, a random factor order and random directions; each
//             step moves one factor by +-Delta. M = r (P + 1).
// Unbounded distributions (normal, lognormal) need coordinates in (0, 1): grid and Morris
// designs (which use 0 and 1) are rejected for them by the study config; LHS and Sobol points
// are strictly inside.
//
// Random streams: every random number is drawn from a Stream keyed by (seed, purpose, index) —
// the LHS permutation of column j, the jitter of row i, Morris trajectory t — so a design is the
// same whatever order or process computes it. Thread-safety: pure functions; Stream is a value.
#pragma once
#include <cstdint>
#include <span>
#include <string_view>
#include <string>
#include <vector>

#include "base/names.hpp"

namespace cvsid::studies {

// SplitMix64 (Steele, Lea & Flood, OOPSLA 2014) seeded by mixing (seed, purpose, index).
class Stream {
 public:
  Stream(std::uint64_t seed, std::uint64_t purpose, std::uint64_t index);
  std::uint64_t next();
  double uniform();                      // in (0, 1): (k + 0.5) / 2^53
  std::uint64_t below(std::uint64_t n);  // uniform integer in [0, n), n > 0 (rejection: unbiased)

 private:
  std::uint64_t s_;
};
// Purposes of the streams (part of the key, so streams of different uses never coincide).
enum StreamPurpose : std::uint64_t { kLhsPermutation = 1, kLhsJitter = 2, kMorrisTrajectory = 3, kBootstrap = 4 };

enum class Dist { Uniform, LogUniform, Normal, LogNormal, Categorical };
}  // namespace cvsid::studies
template <>  // a study's [parameters] dist names; categorical factors are [covariates] (no dist key)
struct cvsid::Names<cvsid::studies::Dist> {
  static constexpr std::array<std::pair<studies::Dist, std::string_view>, 4> all{{{studies::Dist::Uniform, "uniform"},
                                                                                  {studies::Dist::LogUniform, "log-uniform"},
                                                                                  {studies::Dist::Normal, "normal"},
                                                                                  {studies::Dist::LogNormal, "lognormal"}}};
};
namespace cvsid::studies {

struct Factor {
  std::string name;             // model parameter (docs/model.md name), "age" or "sex"
  std::string unit;             // unit of the values (for messages and the resolved config)
  Dist dist = Dist::Uniform;
  // uniform / log-uniform: a = min, b = max (log-uniform: 0 < a); normal: a = mean, b = sd > 0;
  // lognormal: a = median > 0, b = sigma of ln(value) > 0.
  double a = 0, b = 1;
  std::vector<double> values;   // categorical: value of category k (u in [k/n, (k+1)/n))
  std::vector<std::string> labels;  // categorical: name of category k (e.g. "M", "F")
  int levels = 0;               // grid levels (0: the design's default); categorical: ignored
  bool bounded() const { return dist != Dist::Normal && dist != Dist::LogNormal; }
  // Inverse CDF at u (u in [0, 1] when bounded, in (0, 1) otherwise). Uniform and log-uniform
  // give exactly a at u = 0 and b at u = 1.
  double value(double u) const;
};

enum class DesignKind { Grid, Lhs, Saltelli, Morris };
}  // namespace cvsid::studies
template <>  // a study's [design] type and the /study design attribute
struct cvsid::Names<cvsid::studies::DesignKind> {
  static constexpr std::array<std::pair<studies::DesignKind, std::string_view>, 4> all{
      {{studies::DesignKind::Grid, "grid"}, {studies::DesignKind::Lhs, "lhs"}, {studies::DesignKind::Saltelli, "sobol"},
       {studies::DesignKind::Morris, "morris"}}};
};
namespace cvsid::studies {

struct DesignSpec {
  DesignKind kind = DesignKind::Lhs;
  long n = 0;          // lhs: samples M; saltelli: base samples N
  long r = 0;          // morris: trajectories
  int levels = 4;      // morris: grid levels p (even); grid: default levels per factor
  std::uint64_t seed = 0;
};

struct Design {
  DesignKind kind = DesignKind::Lhs;
  std::size_t M = 0, P = 0;
  long N = 0, r = 0;           // saltelli base samples / morris trajectories (else 0)
  int levels = 0;              // morris p
  std::vector<double> unit;    // (M, P) coordinates in [0, 1]
  std::vector<double> values;  // (M, P) factor values
};

// The design of `spec` over `factors` (columns in the order given). cvsid::InputError
// "<where>: <rule>" when the spec does not fit (e.g. odd Morris levels, more than 1e8 rows).
Design make_design(const DesignSpec& spec, std::span<const Factor> factors, std::string_view where = "design");
// The number of samples M make_design would produce, without building anything (as a double:
// a grid's product of levels may exceed any integer type), for limits checked before work.
double design_rows(const DesignSpec& spec, std::span<const Factor> factors);

// Building blocks (unit hypercube, row-major).
std::vector<double> sobol_points(std::size_t n, std::size_t dim);  // points 1..n (origin excluded)
std::vector<double> lhs_unit(std::size_t M, std::size_t P, std::uint64_t seed);
std::vector<double> saltelli_unit(std::size_t N, std::size_t P);
std::vector<double> morris_unit(std::size_t r, std::size_t P, int levels, std::uint64_t seed);
// levels[j] > 0 per column; categorical[j] != 0 for categorical columns.
std::vector<double> grid_unit(std::span<const int> levels, std::span<const char> categorical);

}  // namespace cvsid::studies
