// What `cvsid simulate [--batch]` (cli/cmd_simulate*.cpp), cvsid.simulate[_batch]
// (python/src/simulate.cpp), the fits and the integrator dispatch (core/batch/run_batch.hpp)
// share about one simulation's settings: which integrator applies to which model (one rule, one
// message), the default integrator, and the resolved configurations /simulation and /batch
// record (the root attribute `config`), so both front ends write them byte for byte alike. No I/O.
#pragma once
#include <cstddef>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "base/error.hpp"
#include "core/params.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"

namespace cvsid {

// The fit kernel (Integrator::lanes, and the envelope following on it) integrates model D's
// held-mode form (core/batch/group_solo.hpp) and no other model's: "" or why `integrator` does
// not apply to `model`.
inline std::string lanes_violation(Integrator integrator, std::string_view model) {
  const bool kernel = integrator == Integrator::lanes || integrator == Integrator::envelope;
  if (!kernel || model == to_string(ModelKind::ClosedLoop)) return "";
  return std::string(to_string(integrator)) +
         ": applies to model closed-loop only (the fit kernel integrates its held-mode form; model " + std::string(model) +
         " has none)";
}
// InputError "<setting> lanes: ..." (setting: "--integrator", "integrator", ...) where lanes_violation says so.
inline void check_lanes_applies(Integrator integrator, std::string_view model, const std::string& setting) {
  if (const std::string why = lanes_violation(integrator, model); !why.empty()) throw InputError(setting + " " + why);
}
inline void check_lanes_applies(Integrator integrator, ModelKind model, const std::string& setting) {
  check_lanes_applies(integrator, to_string(model), setting);
}

// The integrator of a simulation: the one given (checked against the model), else lanes for
// model D, batch for many instances (`many`) of another model, cvodes for one.
inline Integrator simulation_integrator(std::optional<Integrator> given, ModelKind model, bool many,
                                        const std::string& setting) {
  if (given) {
    check_lanes_applies(*given, model, setting);
    return *given;
  }
  return model == ModelKind::ClosedLoop ? Integrator::lanes : many ? Integrator::batch : Integrator::cvodes;
}

// /simulation's resolved configuration: the model, valve mode, integrator, tolerances, sampling
// interval of the run and every parameter value (17 digits) with its unit.
inline std::string simulation_config(ModelKind model, models::ValveMode valves, Integrator integrator, const Tolerances& tol,
                                     double sample_every, const std::vector<double>& p, std::span<const ParamInfo> table) {
  std::ostringstream os;
  os.precision(17);
  os << "model = \"" << to_string(model) << "\"\nvalves = \"" << to_string(valves) << "\"\nintegrator = \""
     << to_string(integrator) << "\"\nrtol = " << tol.rtol << "\natol = " << tol.atol << "\nsample_every = " << sample_every
     << "\n[params]\n";  // every value, a parameter set's included
  for (size_t i = 0; i < table.size(); ++i) os << table[i].name << " = " << p[i] << "  # " << table[i].unit << "\n";
  return os.str();
}

// /batch's resolved configuration (many instances from one table of parameter rows).
struct BatchConfig {
  ModelKind model = ModelKind::OpenLoop;
  models::ValveMode valves = models::ValveMode::Timed;
  std::string batch;          // the rows' source: the CSV path, or "(in memory)"
  std::size_t instances = 0;
  double until_steady = 0;    // tolerance; 0: none
  int max_beats = 2000;
  Integrator integrator = Integrator::batch;
  Tolerances tol;
  double t_end_s = 0, reading_every_s = 0;
  std::string inputs, protocol;  // model D's inputs: a path or "(in memory)", or a protocol name
};
inline std::string batch_config(const BatchConfig& c, const std::vector<double>& base, std::span<const ParamInfo> table) {
  std::ostringstream os;
  os.precision(17);
  os << "model = \"" << to_string(c.model) << "\"\nvalves = \"" << to_string(c.valves) << "\"\nbatch = \"" << c.batch
     << "\"\ninstances = " << c.instances << "\nuntil_steady = " << c.until_steady << "\nmax_beats = " << c.max_beats
     << "\nintegrator = \"" << to_string(c.integrator) << "\"\nrtol = " << c.tol.rtol << "\natol = " << c.tol.atol
     << "\nt_end_s = " << c.t_end_s << "\nreading_every_s = " << c.reading_every_s << "\ninputs = \"" << c.inputs
     << "\"\nprotocol = \"" << c.protocol << "\"\n[base_params]  # every row starts from these (--parameter-set and --set applied)\n";
  for (size_t i = 0; i < table.size(); ++i) os << table[i].name << " = " << base[i] << "  # " << table[i].unit << "\n";
  return os.str();
}

}  // namespace cvsid
