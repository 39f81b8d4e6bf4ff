// `cvsid tune --config tune.toml --out tune.h5`: the controller-gain tuning study of model C
// (studies/tuning.hpp), written as /tune (docs/schema.md).
#include <cstdio>
#include <utility>

#include "cli/commands.hpp"
#include "cli/signals.hpp"
#include "base/error.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/tune_io.hpp"
#include "studies/tuning.hpp"

namespace cvsid::cli {

namespace {

// The study as results/tune_io.hpp's plain table (results/ takes plain types only).
results::TuneTable tune_table(studies::TuneResult&& r) {
  results::TuneTable t;
  t.reference_file = std::move(r.reference_file);
  t.param_names = std::move(r.param_names), t.grid = std::move(r.grid);
  t.metric_names = std::move(r.metric_names), t.metrics = std::move(r.metrics);
  t.stable = std::move(r.stable), t.status = std::move(r.status);
  t.max_pole_real = std::move(r.max_pole_real), t.message = std::move(r.message);
  if (!r.optimum) return t;
  studies::TuneOptimum& o = *r.optimum;
  results::TuneTable::Optimum& w = t.optimum.emplace();
  w.param_names = std::move(o.param_names), w.param_values = std::move(o.param_values), w.params = std::move(o.params);
  w.minimize = std::move(o.minimize), w.result = std::move(o.result);
  w.objective = o.objective, w.max_pole_real = o.max_pole_real;
  w.metrics = std::move(o.metrics);
  w.constraint_names = std::move(o.constraint_names), w.constraint_sense = std::move(o.constraint_sense);
  w.constraint_bounds = std::move(o.constraint_bounds), w.constraint_values = std::move(o.constraint_values);
  w.active = std::move(o.active);
  w.feasible = o.feasible, w.stable = o.stable, w.evaluations = o.evaluations;
  w.time_s = std::move(o.time_s), w.p_ref = std::move(o.p_ref), w.p_sa = std::move(o.p_sa), w.u = std::move(o.u);
  return t;
}

}  // namespace

void add_tune(CLI::App& app, Common& common) {
  auto* sub = app.add_subcommand("tune",
                                 "controller-gain tuning of model C: metrics on a parameter grid and the NLopt "
                                 "constrained optimum (writes /tune)");
  auto config = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  sub->add_option("--config", *config, "study configuration (TOML; see studies/examples/tune.toml)")->required();
  auto force = std::make_shared<bool>(false);
  sub->add_option("--out", *out, "output HDF5 file (written beside it, renamed into place when complete)")->required();
  sub->add_flag("--force", *force, "replace --out even if it is not a results file of this command");
  sub->callback([config, out, force, &common] {
    const studies::TuneConfig cfg = studies::read_tune_config(*config);
    // Lock and check the output first: a refused --out fails before any work is done.
    results::Output output({*out, std::string(results::schema::kTune), {*config, cfg.reference_file}, *force});
    const SignalGuard on_signal(discard_on_signal("cvsid tune", output.temp(), output.target()));
    auto file = output.create({CVSID_VERSION, common.command_line, cfg.resolved, {}});
    const results::TuneTable res = tune_table(studies::run_tune(
        cfg, common.threads, [](const std::string& m) { std::fprintf(stderr, "cvsid tune: %s\n", m.c_str()); }));
    results::write_tune(file, res);
    output.commit(file);
    if (res.optimum) {
      const auto& o = *res.optimum;
      std::string active, violated;
      for (size_t i = 0; i < o.active.size(); ++i) {
        const bool ok = o.constraint_sense[i] == "<=" ? o.constraint_values[i] <= o.constraint_bounds[i]
                                                      : o.constraint_values[i] >= o.constraint_bounds[i];
        std::string& list = o.active[i] ? active : violated;
        if (o.active[i] || !ok)
          list += (list.empty() ? "" : ", ") + o.constraint_names[i] + " = " + std::to_string(o.constraint_values[i]);
      }
      std::fprintf(stderr, "cvsid tune: optimum %s = %.6g, %s; active constraints: %s%s%s\n", o.minimize.c_str(),
                   o.objective, o.feasible ? "all constraints met" : "constraints NOT met",
                   active.empty() ? "none" : active.c_str(), violated.empty() ? "" : "; violated: ", violated.c_str());
    }
    std::fprintf(stderr, "cvsid tune: %zu grid points%s -> %s\n", res.stable.size(), res.optimum ? " and the optimum" : "",
                 out->c_str());
  });
}

}  // namespace cvsid::cli
