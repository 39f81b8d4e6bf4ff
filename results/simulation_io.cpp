#include "results/simulation_io.hpp"

namespace cvsid::results {

void write_simulation(File& f, const SimulationResult& r, const std::string& model_name) {
  const std::string g = "/simulation";
  f.create_group(g);
  f.write_attr_string(g, "model", model_name);
  f.write_attr_int(g, "status", static_cast<int>(r.outcome.status));
  f.write_attr_string(g, "message", r.outcome.message);
  f.write_attr_int(g, "steady", r.steady ? 1 : 0);
  f.write_attr_double(g, "steady_change", r.steady_change);
  f.write_attr_int(g, "beats", r.beats);
  f.write_attr_int(g, "steps", r.outcome.steps);
  const size_t T = r.time.size(), n = r.state_names.size(), q = r.obs_names.size();
  f.write_doubles(g + "/time_s", r.time);
  f.write_strings(g + "/state_names", r.state_names);
  f.write_doubles(g + "/states", r.states, {T, n});
  for (size_t j = 0; j < q; ++j) {
    std::vector<double> col(T);
    for (size_t i = 0; i < T; ++i) col[i] = r.obs[i * q + j];
    f.write_doubles(g + "/observables/" + r.obs_names[j], col);
  }
  f.write_doubles(g + "/reading_time_s", r.reading_time);
  for (const auto& s : r.readings) {
    f.write_doubles(g + "/observables/sbp_" + s.site, s.sbp);
    f.write_doubles(g + "/observables/dbp_" + s.site, s.dbp);
    f.write_doubles(g + "/observables/map_" + s.site, s.map);
  }
  if (!r.flows.sv.empty()) {  // model D's beat-wise flows (docs/schema.md)
    f.write_doubles(g + "/observables/sv", r.flows.sv);
    f.write_doubles(g + "/observables/co", r.flows.co);
    f.write_doubles(g + "/observables/svr", r.flows.svr);
  }
}

}  // namespace cvsid::results
