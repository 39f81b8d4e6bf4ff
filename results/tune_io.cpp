#include "results/tune_io.hpp"

#include "core/models/controller.hpp"
#include "results/schema.hpp"

namespace cvsid::results {

void write_tune(File& f, const TuneTable& r) {
  const std::string g(schema::kTune);
  f.create_group(g);
  f.write_attr_string(g, "model", std::string(models::Controller::name));
  f.write_attr_string(g, "reference", r.reference_file);
  const size_t P = r.param_names.size(), Q = r.metric_names.size(), M = r.stable.size();
  f.write_strings(g + "/metric_names", r.metric_names);
  if (P > 0) {
    f.write_strings(g + "/param_names", r.param_names);
    f.write_doubles(g + "/grid", r.grid, {M, P});
    f.write_doubles(g + "/metrics", r.metrics, {M, Q});
    f.write_ints(g + "/stable", r.stable);
    f.write_ints(g + "/status", r.status);
    f.write_strings(g + "/message", r.message);
    f.write_doubles(g + "/max_pole_real_per_s", r.max_pole_real);
  }
  if (!r.optimum) return;
  const TuneTable::Optimum& o = *r.optimum;
  const std::string h = g + "/optimum";
  f.create_group(h);
  f.write_attr_double(h, "alpha", o.params.at(models::Controller::alpha));
  f.write_attr_string(h, "minimize", o.minimize);
  f.write_attr_double(h, "objective", o.objective);
  f.write_attr_string(h, "result", o.result);
  f.write_attr_int(h, "evaluations", o.evaluations);
  f.write_attr_int(h, "feasible", o.feasible ? 1 : 0);
  f.write_attr_int(h, "stable", o.stable ? 1 : 0);
  f.write_attr_double(h, "max_pole_real_per_s", o.max_pole_real);
  f.write_strings(h + "/param_names", o.param_names);
  f.write_doubles(h + "/param_values", o.param_values);
  std::vector<std::string> all;
  for (const auto& p : models::Controller::params()) all.push_back(p.name);
  f.write_strings(h + "/all_param_names", all);
  f.write_doubles(h + "/all_params", o.params);
  f.write_doubles(h + "/metrics", o.metrics);
  f.write_strings(h + "/constraint_names", o.constraint_names);
  f.write_strings(h + "/constraint_sense", o.constraint_sense);
  f.write_doubles(h + "/constraint_bounds", o.constraint_bounds);
  f.write_doubles(h + "/constraint_values", o.constraint_values);
  f.write_ints(h + "/active_constraints", o.active);
  f.write_doubles(h + "/time_s", o.time_s);
  f.write_doubles(h + "/p_ref", o.p_ref);
  f.write_doubles(h + "/p_sa", o.p_sa);
  f.write_doubles(h + "/u", o.u);
}

}  // namespace cvsid::results
