// The words of the interface as types: each enum's one table of names. Strings from the command
// line and the config files are parsed into these once, at the edge (cli/, the TOML readers);
// below that, code switches on the enum, and result files and resolved configs write
// to_string(value). Adding a value here adds it to every parser, message and help text.
#pragma once
#include <array>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "core/error.hpp"

namespace cvsid {

// docs/model.md's models; the name is the `--model` value and the results' `model` attribute.
enum class ModelKind { OpenLoop, Baroreflex, Controller, ClosedLoop };

// cvodes: SUNDIALS CVODES (BDF), one instance at a time; batch: RODAS4 on SIMD lanes
// (core/batch); lanes: the fit kernel (RODAS4 with forward sensitivities on SIMD lanes);
// envelope: the fit kernel following model D's beats along their envelope (core/batch/envelope.hpp).
enum class Integrator { cvodes, batch, lanes, envelope };

namespace models {
// Model A's valves: timed (Table 3.2 timings) or pressure (diodes). core/models/open_loop.hpp.
enum class ValveMode { Timed, Pressure };
}  // namespace models

// Outcome of a fit, like Ceres' TerminationType. The integers are /fit/status in results files.
enum class FitStatus : std::int32_t { Converged = 0, NotConverged = 1, Failed = 2 };

template <class E>
struct Names;  // Names<E>::all: every value of E with its name, in the order help texts list them

template <>
struct Names<ModelKind> {
  static constexpr std::array<std::pair<ModelKind, std::string_view>, 4> all{{{ModelKind::OpenLoop, "open-loop"},
                                                                              {ModelKind::Baroreflex, "baroreflex"},
                                                                              {ModelKind::Controller, "controller"},
                                                                              {ModelKind::ClosedLoop, "closed-loop"}}};
};
template <>
struct Names<Integrator> {
  static constexpr std::array<std::pair<Integrator, std::string_view>, 4> all{{{Integrator::cvodes, "cvodes"},
                                                                               {Integrator::batch, "batch"},
                                                                               {Integrator::lanes, "lanes"},
                                                                               {Integrator::envelope, "envelope"}}};
};
template <>
struct Names<models::ValveMode> {
  static constexpr std::array<std::pair<models::ValveMode, std::string_view>, 2> all{
      {{models::ValveMode::Timed, "timed"}, {models::ValveMode::Pressure, "pressure"}}};
};
template <>
struct Names<FitStatus> {
  static constexpr std::array<std::pair<FitStatus, std::string_view>, 3> all{
      {{FitStatus::Converged, "converged"}, {FitStatus::NotConverged, "not-converged"}, {FitStatus::Failed, "failed"}}};
};

template <class E>
concept Named = requires { Names<E>::all; };

template <Named E>
constexpr std::string_view to_string(E e) {
  for (const auto& [v, n] : Names<E>::all)
    if (v == e) return n;
  return "?";  // unreachable for a value of E's table
}

// The value named s, if it is one of `allowed` (empty: any value of E).
template <Named E>
constexpr std::optional<E> from_string(std::string_view s, std::initializer_list<E> allowed = {}) {
  for (const auto& [v, n] : Names<E>::all)
    if (n == s) {
      if (allowed.size() == 0) return v;
      for (E a : allowed)
        if (a == v) return v;
    }
  return std::nullopt;
}

// "cvodes, batch" — the names of `allowed` (empty: all of E) for messages and help.
template <Named E>
std::string names_list(std::initializer_list<E> allowed = {}, std::string_view sep = ", ") {
  std::string s;
  for (const auto& [v, n] : Names<E>::all) {
    bool ok = allowed.size() == 0;
    for (E a : allowed) ok = ok || a == v;
    if (ok) s += (s.empty() ? "" : std::string(sep)) + std::string(n);
  }
  return s;
}

// The value named s; InputError "<field>: "<s>" must be one of <names>" otherwise.
template <Named E>
E parse(std::string_view s, const std::string& field, std::initializer_list<E> allowed = {}) {
  if (auto v = from_string<E>(s, allowed)) return *v;
  throw InputError(field + ": \"" + std::string(s) + "\" must be one of " + names_list<E>(allowed));
}

inline ModelKind parse_model_kind(std::string_view s, const std::string& field, std::initializer_list<ModelKind> allowed = {}) {
  return parse<ModelKind>(s, field, allowed);
}
inline Integrator parse_integrator(std::string_view s, const std::string& field, std::initializer_list<Integrator> allowed = {}) {
  return parse<Integrator>(s, field, allowed);
}
inline models::ValveMode parse_valve_mode(std::string_view s, const std::string& field) {
  return parse<models::ValveMode>(s, field);
}

}  // namespace cvsid
