#include "results/batch_io.hpp"

#include <algorithm>
#include <limits>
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

BatchTable batch_table(std::string model, Integrator integrator, const Tolerances& tol, std::vector<std::string> ids,
                       std::span<const ParamInfo> table, std::span<const std::vector<double>> params,
                       std::span<const SimOutcome> outcomes, std::vector<double> reading_time,
                       std::span<const std::string> sites,
                       const std::function<const std::vector<ReadingSeries>&(std::size_t)>& series) {
  BatchTable t;
  t.model = std::move(model);
  t.integrator = std::string(to_string(integrator));
  t.rtol = tol.rtol;
  t.atol = tol.atol;
  t.instance_id = std::move(ids);
  for (const auto& p : table) t.param_names.push_back(p.name);
  for (const auto& p : params) t.params.insert(t.params.end(), p.begin(), p.end());
  for (const SimOutcome& o : outcomes) {
    t.status.push_back(static_cast<std::int64_t>(o.status));
    t.message.push_back(o.message);
    t.steps.push_back(o.steps);
  }
  t.reading_time = std::move(reading_time);
  const std::size_t N = outcomes.size(), R = t.reading_time.size();
  for (std::size_t s = 0; s < sites.size(); ++s)
    for (const char* kind : {"sbp_", "dbp_", "map_"}) {
      std::vector<double> v(N * R, std::numeric_limits<double>::quiet_NaN());
      for (std::size_t i = 0; i < N; ++i) {
        const ReadingSeries& rs = series(i)[s];
        const std::vector<double>& src = kind[0] == 's' ? rs.sbp : kind[0] == 'd' ? rs.dbp : rs.map;
        std::copy_n(src.begin(), std::min(src.size(), R), v.begin() + static_cast<long>(i * R));
      }
      t.observables.emplace_back(kind + sites[s], std::move(v));
    }
  return t;
}

}  // namespace cvsid::results
