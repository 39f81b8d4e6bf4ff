#include "results/batch_io.hpp"

#include <stdexcept>

#include "results/schema.hpp"

namespace cvsid::results {

void write_batch(File& f, const BatchTable& t) {
  const size_t N = t.instance_id.size(), P = t.param_names.size(), R = t.reading_time.size();
  auto need = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("write_batch: " + what);
  };
  need(t.params.size() == N * P, "params must be N x P");
  need(t.status.size() == N && t.message.size() == N && t.steps.size() == N, "status/message/steps must have N entries");
  for (const auto& [name, v] : t.observables) need(v.size() == N * R, "observable " + name + " must be N x R");
  const bool steady = !t.steady.empty();
  need(steady ? (t.steady.size() == N && t.beats.size() == N && t.steady_change.size() == N && t.steady_time.size() == N)
              : (t.beats.empty() && t.steady_change.empty() && t.steady_time.empty()),
       "steady/beats/steady_change/steady_time must all have N entries or all be empty");
  const std::string g(schema::kBatch);
  f.create_group(g);
  f.write_attr_string(g, "model", t.model);
  f.write_attr_string(g, "integrator", t.integrator);
  f.write_attr_double(g, "rtol", t.rtol);
  f.write_attr_double(g, "atol", t.atol);
  f.write_strings(g + "/instance_id", t.instance_id);
  f.write_strings(g + "/param_names", t.param_names);
  f.write_doubles(g + "/params", t.params, {N, P});
  f.write_ints(g + "/status", t.status);
  f.write_strings(g + "/message", t.message);
  f.write_ints(g + "/steps", t.steps);
  f.write_doubles(g + "/reading_time_s", t.reading_time);
  for (const auto& [name, v] : t.observables) f.write_doubles(g + "/observables/" + name, v, {N, R});
  if (steady) {
    f.write_ints(g + "/steady", t.steady);
    f.write_ints(g + "/beats", t.beats);
    f.write_doubles(g + "/steady_change", t.steady_change);
    f.write_doubles(g + "/steady_time_s", t.steady_time);
  }
}

}  // namespace cvsid::results
