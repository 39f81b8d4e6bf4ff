// Baroreflex building blocks shared by model B (forward baroreflex, core/models/baroreflex.hpp)
// and model D (closed loop, core/models/closed_loop.hpp). docs/model.md "Model B": pure, templated.
//   S-curve        B' = 1 / (1 + exp(-(MAP - P_mid) / k_s))            (MAP, P_mid, k_s in mmHg)
//   baroreceptor   T1 dx1/dt = B' - x1,   B_b = K1 B' - x1
//   sympathetic    T2 dS/dt = G_h G_n B_b - S
//   effector       Emax = L1 D0 - K2 S                                 (mmHg/ml)
#pragma once
#include <cmath>

namespace cvsid::models::baro {

template <class T, class M>
inline T s_curve(const M& map_mmHg, const T& P_mid, const T& k_s) {
  using std::exp;
  return 1.0 / (1.0 + exp(-(map_mmHg - P_mid) / k_s));
}

template <class T>
inline T baroreceptor_out(const T& K1, const T& b_prime, const T& x1) { return K1 * b_prime - x1; }

template <class T>
inline T baroreceptor_dx1(const T& T1, const T& b_prime, const T& x1) { return (b_prime - x1) / T1; }

template <class T>
inline T sympathetic_dS(const T& T2, const T& drive, const T& S) { return (drive - S) / T2; }

template <class T>
inline T emax_of(const T& L1, const T& D0, const T& sigma) { return L1 * D0 - sigma; }

}  // namespace cvsid::models::baro
