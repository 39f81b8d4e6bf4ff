#include "studies/design.hpp"

#include "base/error.hpp"
#include "base/limits.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <boost/math/distributions/normal.hpp>
#include <boost/random/sobol.hpp>

namespace cvsid::studies {

namespace {
std::uint64_t mix(std::uint64_t z) {  // SplitMix64's finaliser
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
constexpr std::size_t kMaxRows = 100000000;  // 1e8 rows: far beyond any study this engine runs

// Before any allocation: the row cap, and the design's unit and scaled copies (m x P doubles
// each) against the memory budget (base/limits.hpp). The broken rule, or "" when m rows fit.
std::string rows_rule(double m, const char* what, std::size_t P) {
  if (m > static_cast<double>(kMaxRows)) return std::string(what) + " would have more than 1e8 samples";
  const double need = 2.0 * m * static_cast<double>(std::max<std::size_t>(P, 1)) * sizeof(double);
  if (need > limits::memory_budget_bytes())
    return std::string(what) + " needs about " + limits::gb_text(need) + " (" +
           std::to_string(static_cast<long long>(m)) + " samples x " + std::to_string(P) +
           " factors, twice), above half the physical memory (" + limits::gb_text(limits::memory_budget_bytes()) + ")";
  return {};
}
// The building blocks are called with sizes make_design has checked (check_spec below), so a
// size they refuse is the caller's bug: std::invalid_argument, not a user's InputError.
void check_rows(double m, const char* what, std::size_t P) {
  if (std::string rule = rows_rule(m, what, P); !rule.empty()) throw std::invalid_argument(rule);
}
constexpr int kMaxSobolDim = static_cast<int>(boost::random::detail::qrng_tables::sobol::max_dimension);
}  // namespace

// Keys are mixed one after the other so (seed, purpose, index) tuples that differ anywhere give
// unrelated streams.
Stream::Stream(std::uint64_t seed, std::uint64_t purpose, std::uint64_t index)
    : s_(mix(mix(mix(seed) ^ purpose) + index)) {}

std::uint64_t Stream::next() {
  s_ += 0x9e3779b97f4a7c15ULL;
  return mix(s_);
}

double Stream::uniform() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }

std::uint64_t Stream::below(std::uint64_t n) {
  const std::uint64_t limit = UINT64_MAX - UINT64_MAX % n;  // reject the biased tail
  for (;;) {
    const std::uint64_t v = next();
    if (v < limit) return v % n;
  }
}

double Factor::value(double u) const {
  switch (dist) {
    case Dist::Uniform:
      return std::lerp(a, b, u);  // exact at both ends
    case Dist::LogUniform:
      if (u <= 0) return a;
      if (u >= 1) return b;
      return std::exp(std::lerp(std::log(a), std::log(b), u));
    case Dist::Normal:
      return a + b * boost::math::quantile(boost::math::normal(), u);
    case Dist::LogNormal:
      return a * std::exp(b * boost::math::quantile(boost::math::normal(), u));
    case Dist::Categorical: {
      const std::size_t n = values.size();
      const auto k = static_cast<std::size_t>(std::floor(u * static_cast<double>(n)));
      return values[std::min(k, n - 1)];
    }
  }
  return NAN;
}

std::vector<double> sobol_points(std::size_t n, std::size_t dim) {
  if (dim < 1 || dim > static_cast<std::size_t>(kMaxSobolDim))
    throw std::invalid_argument("Sobol sequence: dimension " + std::to_string(dim) + " must be within 1-3667");
  if (n >= (std::size_t{1} << 32)) throw std::invalid_argument("Sobol sequence: at most 2^32 - 1 points");
  // 32-bit engine: every coordinate is k / 2^32, exact in a double and < 1. Boost starts at
  // point 1 (it skips the origin) and uses Gray-code order, as Joe & Kuo's reference code does.
  boost::random::sobol_engine<std::uint32_t, 32> eng(dim);
  std::vector<double> x(n * dim);
  for (double& v : x) v = static_cast<double>(eng()) * 0x1.0p-32;
  return x;
}

std::vector<double> lhs_unit(std::size_t M, std::size_t P, std::uint64_t seed) {
  std::vector<double> u(M * P);
  std::vector<std::size_t> perm(M);
  for (std::size_t j = 0; j < P; ++j) {
    std::iota(perm.begin(), perm.end(), std::size_t{0});
    Stream s(seed, kLhsPermutation, j);  // Fisher-Yates with column j's own stream
    for (std::size_t i = M; i > 1; --i) std::swap(perm[i - 1], perm[s.below(i)]);
    for (std::size_t i = 0; i < M; ++i) u[i * P + j] = static_cast<double>(perm[i]);
  }
  for (std::size_t i = 0; i < M; ++i) {
    Stream s(seed, kLhsJitter, i);  // row i's jitter: independent of M's split across processes
    for (std::size_t j = 0; j < P; ++j) u[i * P + j] = (u[i * P + j] + s.uniform()) / static_cast<double>(M);
  }
  return u;
}

std::vector<double> saltelli_unit(std::size_t N, std::size_t P) {
  check_rows(static_cast<double>(N) * static_cast<double>(P + 2), "the Saltelli design", P);
  const std::vector<double> ab = sobol_points(N, 2 * P);
  const std::size_t rows = P + 2;
  std::vector<double> u(N * rows * P);
  for (std::size_t i = 0; i < N; ++i) {
    const double* a = &ab[i * 2 * P];
    const double* b = a + P;
    double* blk = &u[i * rows * P];
    std::copy(a, a + P, blk);                       // A_i
    for (std::size_t j = 0; j < P; ++j) {           // AB_i^(j): A_i with column j from B_i
      std::copy(a, a + P, blk + (1 + j) * P);
      blk[(1 + j) * P + j] = b[j];
    }
    std::copy(b, b + P, blk + (P + 1) * P);         // B_i
  }
  return u;
}

std::vector<double> morris_unit(std::size_t r, std::size_t P, int levels, std::uint64_t seed) {
  if (levels < 2 || levels % 2 != 0)
    throw std::invalid_argument("Morris design: levels=" + std::to_string(levels) + " must be even and >= 2");
  check_rows(static_cast<double>(r) * static_cast<double>(P + 1), "the Morris design", P);
  const double step = 1.0 / (levels - 1);
  const double delta = levels / (2.0 * (levels - 1));
  std::vector<double> u(r * (P + 1) * P);
  std::vector<std::size_t> order(P);
  std::vector<double> x(P);
  std::vector<int> dir(P);
  for (std::size_t t = 0; t < r; ++t) {
    Stream s(seed, kMorrisTrajectory, t);
    // Base point x* on {0, ..., 1 - Delta}; a factor moving down starts at x* + Delta. This is
    // Morris' B* = J x* + (Delta/2) [(2B - J) D* + J] P* written as a walk.
    for (std::size_t j = 0; j < P; ++j) {
      x[j] = static_cast<double>(s.below(static_cast<std::uint64_t>(levels / 2))) * step;
      dir[j] = (s.next() >> 63) ? -1 : 1;
      if (dir[j] < 0) x[j] += delta;
    }
    std::iota(order.begin(), order.end(), std::size_t{0});
    for (std::size_t i = P; i > 1; --i) std::swap(order[i - 1], order[s.below(i)]);
    double* traj = &u[t * (P + 1) * P];
    std::copy(x.begin(), x.end(), traj);
    for (std::size_t k = 0; k < P; ++k) {
      const std::size_t j = order[k];
      x[j] = std::clamp(x[j] + dir[j] * delta, 0.0, 1.0);  // clamp: rounding only
      std::copy(x.begin(), x.end(), traj + (k + 1) * P);
    }
  }
  return u;
}

std::vector<double> grid_unit(std::span<const int> levels, std::span<const char> categorical) {
  const std::size_t P = levels.size();
  double m = 1;
  for (int l : levels) {
    if (l < 1) throw std::invalid_argument("grid design: every factor needs >= 1 level");
    m *= l;
  }
  check_rows(m, "the grid design", P);
  const auto M = static_cast<std::size_t>(m);
  std::vector<double> u(M * P);
  std::vector<int> k(P, 0);
  for (std::size_t i = 0; i < M; ++i) {
    for (std::size_t j = 0; j < P; ++j) {
      const int L = levels[j];
      u[i * P + j] = categorical[j] ? (k[j] + 0.5) / L : (L == 1 ? 0.5 : static_cast<double>(k[j]) / (L - 1));
    }
    for (std::size_t j = P; j-- > 0;) {  // odometer: the last factor runs fastest
      if (++k[j] < levels[j]) break;
      k[j] = 0;
    }
  }
  return u;
}

double design_rows(const DesignSpec& spec, std::span<const Factor> factors) {
  const double P = static_cast<double>(factors.size());
  switch (spec.kind) {
    case DesignKind::Grid: {
      double m = 1;
      for (const Factor& f : factors)
        m *= f.dist == Dist::Categorical ? static_cast<double>(f.values.size()) : (f.levels > 0 ? f.levels : spec.levels);
      return m;
    }
    case DesignKind::Lhs: return static_cast<double>(spec.n);
    case DesignKind::Saltelli: return static_cast<double>(spec.n) * (P + 2);
    case DesignKind::Morris: return static_cast<double>(spec.r) * (P + 1);
  }
  return 0;
}

namespace {
// The user's spec against every rule the building blocks assume, before any allocation, in the
// order the rules apply; InputError "<where>: <rule>".
void check_spec(const DesignSpec& spec, std::span<const Factor> factors, std::string_view where) {
  auto fail = [&](const std::string& rule) { throw InputError(std::string(where) + ": " + rule); };
  const std::size_t P = factors.size();
  if (P == 0) fail("a design needs at least one factor");
  const char* what = "the grid design";
  switch (spec.kind) {
    case DesignKind::Grid:
      for (const Factor& f : factors) {
        const double l = f.dist == Dist::Categorical ? static_cast<double>(f.values.size())
                                                     : (f.levels > 0 ? f.levels : spec.levels);
        if (l < 1) fail("grid design: every factor needs >= 1 level");
      }
      break;
    case DesignKind::Lhs:
      if (spec.n < 1) fail("LHS design: N must be >= 1");
      what = "the LHS design";
      break;
    case DesignKind::Saltelli:
      if (spec.n < 2) fail("Sobol design: N must be >= 2");
      what = "the Saltelli design";
      break;
    case DesignKind::Morris:
      if (spec.r < 2) fail("Morris design: r must be >= 2");
      if (spec.levels < 2 || spec.levels % 2 != 0)
        fail("Morris design: levels=" + std::to_string(spec.levels) + " must be even and >= 2");
      what = "the Morris design";
      break;
  }
  if (std::string rule = rows_rule(design_rows(spec, factors), what, P); !rule.empty()) fail(rule);
  if (spec.kind == DesignKind::Saltelli && 2 * P > static_cast<std::size_t>(kMaxSobolDim))
    fail("Sobol sequence: dimension " + std::to_string(2 * P) + " must be within 1-3667");
}
}  // namespace

Design make_design(const DesignSpec& spec, std::span<const Factor> factors, std::string_view where) {
  check_spec(spec, factors, where);
  Design d;
  d.kind = spec.kind;
  d.P = factors.size();
  switch (spec.kind) {
    case DesignKind::Grid: {
      std::vector<int> lv;
      std::vector<char> cat;
      for (const Factor& f : factors) {
        const bool c = f.dist == Dist::Categorical;
        lv.push_back(c ? static_cast<int>(f.values.size()) : (f.levels > 0 ? f.levels : spec.levels));
        cat.push_back(c);
      }
      d.unit = grid_unit(lv, cat);
      break;
    }
    case DesignKind::Lhs:
      check_rows(static_cast<double>(spec.n), "the LHS design", d.P);
      d.unit = lhs_unit(static_cast<std::size_t>(spec.n), d.P, spec.seed);
      break;
    case DesignKind::Saltelli:
      d.N = spec.n;
      d.unit = saltelli_unit(static_cast<std::size_t>(spec.n), d.P);
      break;
    case DesignKind::Morris:
      d.r = spec.r;
      d.levels = spec.levels;
      d.unit = morris_unit(static_cast<std::size_t>(spec.r), d.P, spec.levels, spec.seed);
      break;
  }
  d.M = d.unit.size() / d.P;
  d.values.resize(d.unit.size());
  for (std::size_t i = 0; i < d.M; ++i)
    for (std::size_t j = 0; j < d.P; ++j) d.values[i * d.P + j] = factors[j].value(d.unit[i * d.P + j]);
  return d;
}

}  // namespace cvsid::studies
