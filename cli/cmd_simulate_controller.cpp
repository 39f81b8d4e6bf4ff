// `cvsid simulate --model controller`: model C (docs/model.md "Model C") driven by a reference
// pressure file, written as /simulation (docs/schema.md). Called from cli/cmd_simulate.cpp.
#include <algorithm>
#include <cstdio>
#include <sstream>

#include "cli/commands.hpp"
#include "cli/signals.hpp"
#include "core/batch/solo.hpp"
#include "base/error.hpp"
#include "base/limits.hpp"
#include "core/models/controller.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/simulation_io.hpp"
#include "studies/tuning.hpp"

namespace cvsid::cli {

void simulate_controller(const std::string& inputs, const std::vector<std::string>& sets, double duration_s,
                         double sample_every_s, const Tolerances& tol, Integrator integrator,
                         const std::string& out, bool force, double max_output_gb, const Common& common) {
  using models::Controller;
  if (inputs.empty())
    throw InputError("--model controller needs --inputs REF.csv (time_s,p_ref_mmHg, or time_s,sbp_mmHg,dbp_mmHg: P_ref = MAP)");
  auto p = default_params(Controller::params());
  apply_assignments(Controller::params(), sets, p, std::string(Controller::name));
  const data::PrefSeries ref = studies::read_reference(inputs);
  const double t0 = ref.time_s.front();
  const double t_end = studies::reference_end(ref, duration_s, "--duration");
  const double dt = sample_every_s > 0 ? sample_every_s : 1.0;  // the model's default sampling: 1 s
  const double samples = (t_end - t0) / dt + 2;
  limits::check_bytes(8.0 * samples * (1 + Controller::NX + Controller::observable_names().size()), max_output_gb * 1e9,
                      "--out " + out, limits::count_text(samples) + " samples",
                      "--max-output", "raise --sample-every or lower --duration");
  const CvodesOptions opt{tol};
  opt.validate();
  const batch::BatchOptions bopt{tol};
  if (integrator == Integrator::batch) bopt.validate();
  std::ostringstream cfg;
  cfg.precision(17);
  cfg << "model = \"" << Controller::name << "\"\ninputs = \"" << inputs << "\"\nt0_s = " << t0 << "\nt_end_s = " << t_end
      << "\nintegrator = \"" << to_string(integrator) << "\"\nrtol = " << tol.rtol << "\natol = " << tol.atol << "\nsample_every = " << dt << "\n[params]\n";
  for (size_t i = 0; i < p.size(); ++i)
    cfg << Controller::params()[i].name << " = " << p[i] << "  # " << Controller::params()[i].unit << "\n";
  // Lock and check the output first: a refused --out fails before any work is done.
  results::Output output({out, std::string(results::schema::kSimulation), {inputs}, force});
  const SignalGuard on_signal(discard_on_signal("cvsid simulate", output.temp(), output.target()));
  auto file = output.create({CVSID_VERSION, common.command_line, cfg.str(), {}});
  const PiecewiseLinear sig = studies::as_signal(ref);
  const SimulationResult r =
      integrator == Integrator::batch  // RODAS4 on one SIMD lane (core/batch/solo.hpp)
          ? models::simulate_controller<batch::Solo<Controller>>(p, sig, t0, t_end, dt, bopt)
          : models::simulate_controller(p, sig, t0, t_end, dt, opt);
  results::write_simulation(file, r, std::string(Controller::name));
  file.write_attr_double("/simulation", "alpha", p[Controller::alpha]);
  file.write_attr_string("/simulation", "inputs", inputs);
  output.commit(file);
  if (!r.outcome.ok()) throw InputError("simulation failed: " + r.outcome.message + " (partial result in " + out + ")");
  double emax = 0;
  for (size_t k = 0; k < r.time.size(); ++k)  // observables: p_sa, u, p_ref, ...
    emax = std::max(emax, std::abs(r.obs[k * r.obs_names.size()] - r.obs[k * r.obs_names.size() + 2]));
  std::fprintf(stderr, "cvsid simulate: controller, alpha=%g, %zu samples over %g s, %ld steps, max |p_sa - p_ref| = %.3f mmHg -> %s\n",
               p[Controller::alpha], r.time.size(), t_end - t0, r.outcome.steps, emax, out.c_str());
}

}  // namespace cvsid::cli
