// `cvsid baroreflex --bp FILE.csv [--set NAME=VALUE ...] --out F.h5`: model B (docs/model.md "Model B")
// driven by recorded blood-pressure readings; writes MAP, B', B_b, S, Emax and ESP on a 1 s grid
// over the record as /simulation (docs/schema.md, model attribute "baroreflex").
#include <algorithm>
#include <cstdio>
#include <memory>
#include <sstream>

#include "cli/commands.hpp"
#include "cli/signals.hpp"
#include "core/batch/rosenbrock.hpp"
#include "base/error.hpp"
#include "base/limits.hpp"
#include "core/models/baroreflex.hpp"
#include "data/bp_csv.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/simulation_io.hpp"

namespace cvsid::cli {

namespace {

struct BaroreflexArgs {
  std::string bp, out;
  Integrator integrator = Integrator::cvodes;
  std::vector<std::string> sets;
  double sample_every = 1.0;
  Tolerances tol{1e-8, 1e-10};  // --rtol, --atol
  bool force = false;
  double max_output_gb = limits::kDefaultMaxOutputGB;
};

std::string resolved(const BaroreflexArgs& a, const std::vector<double>& p) {
  const auto table = models::Baroreflex::params();
  std::ostringstream os;
  os.precision(17);
  os << "model = \"" << models::Baroreflex::name << "\"\nbp = \"" << a.bp << "\"\nintegrator = \"" << to_string(a.integrator) << "\"\nrtol = " << a.tol.rtol << "\natol = " << a.tol.atol
     << "\nsample_every = " << a.sample_every << "\n[params]\n";
  for (size_t i = 0; i < table.size(); ++i) os << table[i].name << " = " << p[i] << "  # " << table[i].unit << "\n";
  return os.str();
}

void run(const BaroreflexArgs& a, const Common& common) {
  using models::Baroreflex;
  auto p = default_params(Baroreflex::params());
  apply_assignments(Baroreflex::params(), a.sets, p, std::string(Baroreflex::name));
  const CvodesOptions opt{a.tol};
  opt.validate();
  const batch::BatchOptions bopt{a.tol};
  if (a.integrator == Integrator::batch) bopt.validate();
  const data::BpReadings bp = data::read_bp_readings(a.bp);  // validates; InputError names file:line
  if (bp.time_s.size() < 2)
    throw InputError(a.bp + ": model B needs at least two readings spanning a positive time (got 1)");
  const double samples = (bp.time_s.back() - bp.time_s.front()) / a.sample_every + 2;
  limits::check_bytes(8.0 * samples * (1 + Baroreflex::NX + Baroreflex::observable_names().size()), a.max_output_gb * 1e9,
                      "--out " + a.out, limits::count_text(samples) + " samples",
                      "--max-output", "raise --sample-every");
  const PiecewiseLinear map = models::map_signal(bp.time_s, bp.sbp_mmHg, bp.dbp_mmHg);
  // Lock and check the output first: a refused --out fails before any work is done.
  results::Output output({a.out, std::string(results::schema::kSimulation), {a.bp}, a.force});
  const SignalGuard on_signal(discard_on_signal("cvsid baroreflex", output.temp(), output.target()));
  auto file = output.create({CVSID_VERSION, common.command_line, resolved(a, p), {}});
  const SimulationResult r = a.integrator == Integrator::batch ? models::simulate_baroreflex(p, map, bopt, a.sample_every)
                                                      : models::simulate_baroreflex(p, map, opt, a.sample_every);
  results::write_simulation(file, r, std::string(Baroreflex::name));
  file.write_attr_string("/simulation", "inputs", a.bp);
  output.commit(file);
  if (!r.outcome.ok()) throw InputError("simulation failed: " + r.outcome.message + " (partial result in " + a.out + ")");
  // Range of one observable column over the grid.
  auto range = [&](const char* name) {
    const size_t q = r.obs_names.size(), j = static_cast<size_t>(observable_index<Baroreflex>(name));
    double lo = r.obs[j], hi = r.obs[j];
    for (size_t i = j; i < r.obs.size(); i += q) lo = std::min(lo, r.obs[i]), hi = std::max(hi, r.obs[i]);
    return std::pair{lo, hi};
  };
  const auto [e_lo, e_hi] = range("emax");
  const auto [s_lo, s_hi] = range("esp");
  std::fprintf(stderr,
               "cvsid baroreflex: %s, %zu readings over %g-%g s: Emax %.3f-%.3f mmHg/ml, ESP %.2f-%.2f mmHg "
               "(%zu samples, %ld steps) -> %s\n",
               a.bp.c_str(), bp.time_s.size(), bp.time_s.front(), bp.time_s.back(), e_lo, e_hi, s_lo, s_hi,
               r.time.size(), r.outcome.steps, a.out.c_str());
}

}  // namespace

void add_baroreflex(CLI::App& app, Common& common) {
  auto a = std::make_shared<BaroreflexArgs>();
  auto* sub = app.add_subcommand("baroreflex",
                                 "model B: Emax(t) and ESP(t) from recorded blood pressure; writes /simulation");
  sub->add_option("--bp", a->bp, "blood-pressure readings CSV: time_s,sbp_mmHg,dbp_mmHg (# comment lines allowed)")
      ->required();
  sub->add_option("--set", a->sets,
                  "NAME=VALUE: set a docs/model.md parameter (repeatable): " + param_names(models::Baroreflex::params()));
  sub->add_option("--sample-every", a->sample_every, "output grid spacing in s (default 1)")
      ->check(number_rule(limits::interval_violation));
  sub->add_option("--rtol", a->tol.rtol, "relative tolerance (default 1e-8)");
  sub->add_option("--atol", a->tol.atol, "absolute tolerance of the dimensionless states (default 1e-10)");
  add_choice(sub, "--integrator", a->integrator, "cvodes (BDF, default) or batch (RODAS4 on one SIMD lane)",
             {Integrator::cvodes, Integrator::batch});
  sub->add_option("--out", a->out, "output HDF5 file (written beside it, renamed into place when complete)")->required();
  sub->add_flag("--force", a->force, "replace --out even if it is not a results file of this command");
  add_max_output(sub, a->max_output_gb, "run");
  sub->callback([a, &common] { run(*a, common); });
}

}  // namespace cvsid::cli
