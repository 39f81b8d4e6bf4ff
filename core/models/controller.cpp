// GCC 12 reports -W(maybe-)uninitialized inside its own AVX-512 intrinsics when Eigen's packet
// code is inlined with -march=native (a false positive, GCC PR 105593); silenced for Eigen only.
// Included first: the intrinsics headers must be first seen inside the push/pop.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <unsupported/Eigen/Polynomials>
#pragma GCC diagnostic pop

#include "core/models/controller.hpp"
#include "core/model_traits.hpp"

#include <algorithm>
#include <cmath>

#include "base/error.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"

namespace cvsid::models {

static_assert(Model<Controller>, "the model contract: core/model_traits.hpp");

namespace {
// The plant's defaults are model A's numbers (docs/model.md Model C), taken from its table by name so
// the two models cannot drift apart.
double open_loop_default(const char* name) {
  const int i = find_param(OpenLoop::params(), name);
  if (i < 0) throw LibraryError(std::string("model A has no parameter ") + name);
  return OpenLoop::params()[i].value;
}

const std::array<ParamInfo, Controller::NP>& table() {
  static const std::array<ParamInfo, Controller::NP> t{{
      {"alpha", "-", 8.5, Rule::Positive, "controller amplifier gain (Table 4.2)"},
      {"R_c", "Ns/m^5", 1e7, Rule::Positive, "controller resistance (Table 4.2)"},
      {"K_c", "N/m^5", 1e10, Rule::Positive, "controller stiffness (Table 4.2)"},
      {"I_c", "Ns^2/m^5", 1e4, Rule::Positive, "controller inertance (Table 4.2)"},
      {"I_p", "Ns^2/m^5", open_loop_default("I_Sao"), Rule::Positive, "plant inertance (= I_Sao)"},
      {"R_p", "Ns/m^5", open_loop_default("R_Sao"), Rule::Positive, "plant resistance (= R_Sao)"},
      {"K_p", "N/m^5", open_loop_default("K_Svn"), Rule::Positive, "plant elastance (= K_Svn)"},
      {"K_r", "N/m^5", open_loop_default("K_Sar"), Rule::Positive, "arterial elastance (= K_Sar)"},
  }};
  return t;
}

constexpr const char* kStates[Controller::NX] = {"f", "q", "g", "q_c"};
constexpr const char* kObs[] = {"p_sa", "u", "p_ref", "f", "q", "g", "q_c"};
}  // namespace

std::span<const ParamInfo> Controller::params() { return table(); }
std::span<const char* const> Controller::state_names() { return kStates; }
std::span<const char* const> Controller::observable_names() { return kObs; }

std::complex<double> Controller::T1(const double* p, std::complex<double> s) {
  return (p[I_p] * s * s + p[R_p] * s + p[K_p] + p[K_r]) * (p[I_c] * s * s + p[R_c] * s + p[K_c]);
}

std::complex<double> Controller::transfer(const double* p, std::complex<double> s) {
  const double aT2 = p[alpha] * p[K_r] * p[K_c];
  return aT2 / (T1(p, s) + aT2);
}

std::array<double, 5> Controller::characteristic(const double* p) {
  // Product of the two quadratics (a2 s^2 + a1 s + a0)(b2 s^2 + b1 s + b0), plus alpha T2.
  const double a0 = p[K_p] + p[K_r], a1 = p[R_p], a2 = p[I_p];
  const double b0 = p[K_c], b1 = p[R_c], b2 = p[I_c];
  return {a0 * b0 + p[alpha] * p[K_r] * p[K_c], a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0, a1 * b2 + a2 * b1,
          a2 * b2};
}

std::array<std::complex<double>, 4> Controller::poles(const double* p) {
  // The coefficients span ~9 decades (1e9 s^4 ... 1e18): Eigen's solver balances the companion
  // matrix, which keeps the roots accurate to rounding relative to their size.
  const auto c = characteristic(p);
  Eigen::Matrix<double, 5, 1> coeff;
  for (int i = 0; i < 5; ++i) coeff[i] = c[i] / c[4];
  Eigen::PolynomialSolver<double, 4> solver(coeff);
  std::array<std::complex<double>, 4> r;
  for (int i = 0; i < 4; ++i) r[i] = solver.roots()[i];
  std::sort(r.begin(), r.end(), [](auto a, auto b) { return a.real() != b.real() ? a.real() > b.real() : a.imag() > b.imag(); });
  return r;
}

double Controller::max_pole_real(const double* p) { return poles(p)[0].real(); }

double Controller::alpha_critical(const double* p) {
  const auto c = characteristic(p);
  const double c0_crit = (c[3] * c[2] * c[1] - c[4] * c[1] * c[1]) / (c[3] * c[3]);
  return (c0_crit - (p[K_p] + p[K_r]) * p[K_c]) / (p[K_r] * p[K_c]);
}

}  // namespace cvsid::models
