// The elimination plan of the fit kernel's iteration matrix W = I / (gamma h) - J: a
// minimum-degree order of the symmetrised pattern, the filled pattern of the LU factors without
// pivoting, and the substitutions of a solve as flat lists of (row, pivot, entry).
//
// Everything here is constexpr, so a model that declares its Jacobian pattern at compile time
// (kJacobianRows, checked against the probed pattern at run time: core/batch/group_rodas.hpp)
// gets its plan as constants and a solve whose indices are all known to the compiler: fully
// unrolled, with the right-hand side held in registers instead of an array walked through
// memory (the run-time lists made each substitution wait on the store of the one before).
#pragma once
#include <array>
#include <cstdint>

namespace cvsid::batch {

template <int NX>
using Pattern = std::array<std::array<bool, NX>, NX>;

// One substitution of a solve, v[r] -= w[w] * v[k] (or, in the backward list with r == k, the
// division by the pivot: v[k] *= 1 / w[k * NX + k]).
struct SubstOp {
  std::uint8_t r, k;
  std::uint16_t w;
};

// One operation of the factorisation in place: the pivot's inverse (kInverse: inv[k] = 1 / w[a]),
// a multiplier (kScale: w[a] *= inv[k]) or an update of a filled entry (kUpdate: w[a] -= w[b] * w[c]).
struct FactorOp {
  enum Kind : std::uint8_t { kInverse, kScale, kUpdate };
  Kind kind;
  std::uint8_t k;
  std::uint16_t a, b, c;
};

template <int NX>
struct LuPlan {
  static_assert(NX < 256 && NX * NX < 65536, "SubstOp indices");
  std::array<int, NX> perm{};  // perm[r]: the state of row/column r
  std::array<int, NX> pos{};   // pos[perm[r]] == r
  Pattern<NX> filled{};        // filled pattern of L + U in the permuted order, [r][c]
  // Forward substitution in pivot order; backward in descending pivot order, each pivot's
  // division (r == k) before the rows above it use v[k].
  std::array<SubstOp, NX * NX> fwd{}, back{};
  int n_fwd = 0, n_back = 0;
  // The factorisation, pivot by pivot: its inverse, then each row below: multiplier, updates.
  std::array<FactorOp, NX * NX * NX / 2> factor{};
  int n_factor = 0;
};

// Pattern from row bit masks (bit j of rows[i]: dx_i depends on x_j).
template <int NX>
constexpr Pattern<NX> pattern_of_rows(const std::array<std::uint32_t, NX>& rows) {
  static_assert(NX <= 32, "one 32-bit mask per row");
  Pattern<NX> nz{};
  for (int i = 0; i < NX; ++i)
    for (int j = 0; j < NX; ++j) nz[i][j] = (rows[i] >> j) & 1u;
  return nz;
}

template <int NX>
constexpr LuPlan<NX> plan_lu(const Pattern<NX>& nz) {
  LuPlan<NX> p;
  // Minimum-degree order on the symmetrised pattern of W (diagonal always present).
  Pattern<NX> g{};
  for (int i = 0; i < NX; ++i)
    for (int j = 0; j < NX; ++j) g[i][j] = i != j && (nz[i][j] || nz[j][i]);
  std::array<bool, NX> done{};
  for (int r = 0; r < NX; ++r) {
    int best = -1, best_deg = NX + 1;
    for (int v = 0; v < NX; ++v) {
      if (done[v]) continue;
      int deg = 0;
      for (int w = 0; w < NX; ++w) deg += !done[w] && g[v][w];
      if (deg < best_deg) best = v, best_deg = deg;
    }
    p.perm[r] = best;
    done[best] = true;
    for (int a = 0; a < NX; ++a)  // eliminating `best` joins its remaining neighbours
      for (int b = 0; b < NX; ++b)
        if (a != b && !done[a] && !done[b] && g[best][a] && g[best][b]) g[a][b] = true;
  }
  for (int r = 0; r < NX; ++r) p.pos[p.perm[r]] = r;
  Pattern<NX>& f = p.filled;
  for (int i = 0; i < NX; ++i) {
    f[p.pos[i]][p.pos[i]] = true;
    for (int j = 0; j < NX; ++j)
      if (nz[i][j]) f[p.pos[i]][p.pos[j]] = true;
  }
  for (int k = 0; k < NX; ++k)  // symbolic elimination: the fill
    for (int r = k + 1; r < NX; ++r)
      if (f[r][k])
        for (int c = k + 1; c < NX; ++c)
          if (f[k][c]) f[r][c] = true;
  for (int k = 0; k < NX; ++k) {
    p.factor[p.n_factor++] = {FactorOp::kInverse, std::uint8_t(k), std::uint16_t(k * NX + k), 0, 0};
    for (int r = k + 1; r < NX; ++r) {
      if (!f[r][k]) continue;
      p.factor[p.n_factor++] = {FactorOp::kScale, std::uint8_t(k), std::uint16_t(r * NX + k), 0, 0};
      for (int c = k + 1; c < NX; ++c)
        if (f[k][c])
          p.factor[p.n_factor++] = {FactorOp::kUpdate, std::uint8_t(k), std::uint16_t(r * NX + c),
                                    std::uint16_t(r * NX + k), std::uint16_t(k * NX + c)};
    }
  }
  for (int k = 0; k < NX; ++k)
    for (int r = k + 1; r < NX; ++r)
      if (f[r][k]) p.fwd[p.n_fwd++] = {std::uint8_t(r), std::uint8_t(k), std::uint16_t(r * NX + k)};
  for (int k = NX - 1; k >= 0; --k) {
    p.back[p.n_back++] = {std::uint8_t(k), std::uint8_t(k), std::uint16_t(k * NX + k)};
    for (int r = 0; r < k; ++r)
      if (f[r][k]) p.back[p.n_back++] = {std::uint8_t(r), std::uint8_t(k), std::uint16_t(r * NX + k)};
  }
  return p;
}

}  // namespace cvsid::batch
