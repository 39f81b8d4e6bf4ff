// `cvsid tune --config tune.toml --out tune.h5`: the controller-gain tuning study of model C
// (studies/tuning.hpp), written as /tune (docs/schema.md).
#include <cstdio>

#include "cli/commands.hpp"
#include "core/error.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/tune_io.hpp"
#include "studies/tuning.hpp"

namespace cvsid::cli {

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
    results::Output output({*out, std::string(results::schema::kTune), {*config}, *force});
    auto file = output.create({CVSID_VERSION, common.command_line, cfg.resolved, {}});
    const auto res = studies::run_tune(cfg, common.threads,
                                       [](const std::string& m) { std::fprintf(stderr, "cvsid tune: %s\n", m.c_str()); });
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
