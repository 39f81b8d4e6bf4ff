// The engine's words as types, each enum with its one table of names (base/names.hpp: the
// table machinery, parse/to_string). Strings from the command line and the config files are
// parsed into these once, at the edge (cli/, the TOML readers); below that, code switches on the
// enum, and result files and resolved configs write to_string(value). Adding a value here adds
// it to every parser, message and help text.
#pragma once
#include <array>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <string_view>
#include <utility>

#include "base/names.hpp"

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
