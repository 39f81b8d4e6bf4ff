// `cvsid simulate`: one instance of a model (docs/model.md A–D), integrated with CVODES, written as
// /simulation (docs/schema.md).
#include <cmath>
#include <memory>
#include <optional>
#include <sstream>

#include "cli/cmd_simulate_batch.hpp"
#include "cli/commands.hpp"
#include "cli/signals.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
#include "base/limits.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/models/controller.hpp"
#include "core/models/open_loop.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"
#include "core/batch/group_solo.hpp"
#include "core/batch/solo.hpp"
#include "core/simulate.hpp"
#include "core/simulation_config.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/simulation_io.hpp"

namespace cvsid::cli {

namespace {

struct SimulateArgs {
  std::string model, out, inputs, protocol;
  models::ValveMode valves = models::ValveMode::Timed;
  Integrator integrator = Integrator::cvodes;
  double reading_every = 5.0;  // closed-loop: beat-wise readings every this many seconds
  int beats = 0;
  double duration = 0;
  std::vector<std::string> until_steady;  // 0 or 1 value
  int max_beats = 2000;
  int record_beats = 3;
  double sample_every = 1e-3;
  Tolerances tol;  // --rtol, --atol
  std::vector<std::string> sets;
  std::string parameter_set;  // --parameter-set NAME (core/models/parameter_sets.hpp): the defaults --set starts from
  std::string batch;  // --batch FILE.csv: many instances (cli/cmd_simulate_batch.cpp)
  bool force = false;  // --force: replace a file that is not a /simulation results file
  double max_output_gb = limits::kDefaultMaxOutputGB;  // --max-output GB
  CLI::Option* o_integrator = nullptr;
  CLI::Option* o_beats = nullptr;
  CLI::Option* o_duration = nullptr;
  CLI::Option* o_steady = nullptr;
  // Options that only some models use: given to another model they are an error, not ignored.
  CLI::Option* o_inputs = nullptr;
  CLI::Option* o_protocol = nullptr;
  CLI::Option* o_reading = nullptr;
  CLI::Option* o_valves = nullptr;
  CLI::Option* o_record = nullptr;
  CLI::Option* o_max_beats = nullptr;
};

// Throws InputError for the first of `opts` that was given: it has no meaning for `model`.
void reject_unused(std::initializer_list<CLI::Option*> opts, const std::string& model) {
  for (CLI::Option* o : opts)
    if (o->count() > 0) throw InputError(o->get_name() + ": does not apply to --model " + model);
}

// --duration must be a positive, finite time.
void check_duration(const SimulateArgs& a) {
  if (a.o_duration->count() > 0 && !limits::interval_violation(a.duration).empty())
    throw InputError("--duration=" + significant(a.duration) + ": " + limits::interval_violation(a.duration));
}

// The result's estimated size against --max-output, before any work.
void check_output_size(const SimulateArgs& a, double bytes, const std::string& detail) {
  limits::check_bytes(bytes, a.max_output_gb * 1e9, "--out " + a.out, detail, "--max-output",
                      "lower --duration/--beats/--record-beats or raise --sample-every");
}

constexpr double kDefaultSteadyTol = 1e-3;

// --until-steady [TOL]: the tolerance (default 1e-3), or 0 when the option is absent; checks
// --max-beats with it.
double steady_tol(const SimulateArgs& a) {
  if (a.o_steady->count() == 0) return 0.0;
  if (a.max_beats < 2) throw InputError("--max-beats=" + std::to_string(a.max_beats) + ": must be >= 2");
  const std::string v = a.until_steady.empty() ? "" : a.until_steady.front();
  if (v.empty()) return kDefaultSteadyTol;
  size_t used = 0;
  double tol = 0;
  try { tol = std::stod(v, &used); } catch (const std::exception&) { used = 0; }
  if (used != v.size() || !limits::plausible_steady_tol(tol))
    throw InputError("--until-steady=" + v + ": " + limits::kSteadyTolRule);
  return tol;
}

// The resolved configuration of the run (core/simulation_config.hpp, as cvsid.simulate records it).
template <class M>
std::string resolved(const SimulateArgs& a, const std::vector<double>& p, const SimulationSpec& spec) {
  return simulation_config(*from_string<ModelKind>(M::name), a.valves, a.integrator, a.tol, spec.sample_dt, p, M::params());
}

template <class M>
void run_fixed_period(const SimulateArgs& a, M model, const Common& common) {
  auto p = models::set_defaults(M::params(), M::name, a.parameter_set);
  apply_assignments(M::params(), a.sets, p, std::string(M::name));
  const double T = M::beat_period(0.0, p.data(), nullptr);
  SimulationSpec spec;
  if (a.o_steady->count() > 0) {
    spec.steady_tol = steady_tol(a);
    spec.t_end = a.max_beats * T;
  } else if (a.o_duration->count() > 0) {
    check_duration(a);
    spec.t_end = a.duration;
  } else {
    const int beats = a.o_beats->count() > 0 ? a.beats : 40;
    if (beats < 1) throw InputError("--beats=" + std::to_string(beats) + ": must be >= 1");
    spec.t_end = beats * T;
  }
  if (a.record_beats < 0) throw InputError("--record-beats=" + std::to_string(a.record_beats) + ": must be >= 0");
  spec.record_span = a.record_beats * T;
  spec.sample_dt = a.sample_every;
  const CvodesOptions opt{a.tol};
  opt.validate();
  spec.validate();  // bad input is rejected before the output file exists
  check_output_size(a, spec.estimated_bytes(M::NX, M::observable_names().size(), T),
                    limits::count_text(spec.t_end / T) + " beats, window of " +
                        significant(std::min(spec.record_span, spec.t_end)) + " s every " + significant(spec.sample_dt) + " s");
  // Lock and check the output first: a refused --out fails before any work is done.
  results::Output output({a.out, std::string(results::schema::kSimulation), {}, a.force});
  const SignalGuard on_signal(discard_on_signal("cvsid simulate", output.temp(), output.target()));
  auto file = output.create({CVSID_VERSION, common.command_line, resolved<M>(a, p, spec), {}});
  SimulationResult r = a.integrator == Integrator::batch  // --integrator batch: RODAS4 (core/batch/solo.hpp)
                           ? simulate<M, batch::Solo<M>>(model, p, nullptr, batch::BatchOptions{a.tol}, spec)
                           : simulate(model, p, nullptr, opt, spec);
  results::write_simulation(file, r, std::string(M::name));
  output.commit(file);
  if (!r.outcome.ok()) throw InputError("simulation failed: " + r.outcome.message + " (partial result in " + a.out + ")");
  std::fprintf(stderr, "cvsid simulate: %s, %d beats, %ld steps%s -> %s\n", std::string(M::name).c_str(), r.beats,
               r.outcome.steps,
               spec.steady_tol > 0 ? (r.steady ? ", periodic steady state reached" : ", NOT steady (raise --max-beats)") : "",
               a.out.c_str());
  if (spec.steady_tol > 0 && !r.steady)
    throw InputError("--until-steady " + std::to_string(spec.steady_tol) + ": not reached within --max-beats=" +
                     std::to_string(a.max_beats) + " (last change " + std::to_string(r.steady_change) + ")");
}

// Model D over an input protocol (--inputs file or --protocol name): the whole run is sampled at
// --sample-every (default 0.01 s here) and beat-wise SBP/DBP/MAP read every --reading-every s.
void run_closed_loop(SimulateArgs& a, const Common& common, bool sample_set) {
  using M = models::ClosedLoop;
  if (a.o_steady->count() > 0 || a.o_beats->count() > 0)
    throw InputError("--model closed-loop: the protocol sets the length (use --duration to cut it); "
                     "--beats and --until-steady apply to open-loop only");
  if (a.inputs.empty() == a.protocol.empty())
    throw InputError("--model closed-loop needs exactly one of --inputs FILE.csv (time_s,hr_bpm,workload) "
                     "or --protocol rest|walk|run|bruce");
  reject_unused({a.o_valves, a.o_record}, a.model);
  if (a.o_integrator->count() == 0) a.integrator = Integrator::lanes;  // the fit kernel, as fits run model D
  const data::InputSeries in = a.inputs.empty() ? data::protocol_by_name(a.protocol) : data::read_inputs(a.inputs);
  const std::string src = a.inputs.empty() ? "--protocol " + a.protocol : a.inputs;
  // The inputs must cover the simulated span: holding the first or last value is not a protocol.
  if (in.time_s.front() > 0)
    throw InputError(src + ": inputs start at " + std::to_string(in.time_s.front()) +
                     " s; they must start at 0 s (the simulation starts there)");
  auto p = models::set_defaults(M::params(), M::name, a.parameter_set);
  apply_assignments(M::params(), a.sets, p, std::string(M::name));
  InputSignals sig;
  sig.channels = {PiecewiseLinear{in.time_s, in.hr_bpm}, PiecewiseLinear{in.time_s, in.workload}};
  SimulationSpec spec;
  spec.t_end = in.time_s.back();
  if (a.o_duration->count() > 0) {
    check_duration(a);
    if (a.duration > in.time_s.back() * (1 + 1e-12))
      throw InputError("--duration=" + std::to_string(a.duration) + ": beyond the end of the inputs (" + src + " ends at " +
                       std::to_string(in.time_s.back()) + " s)");
    spec.t_end = a.duration;
  }
  spec.record_span = 0;  // the whole protocol
  spec.sample_dt = sample_set ? a.sample_every : 0.01;
  if (a.reading_every > spec.t_end)  // no reading time at all: not the per-beat readings of open-loop
    throw InputError("--reading-every=" + significant(a.reading_every) + ": must be at most the run's length (" +
                     significant(spec.t_end) + " s), or no reading is taken");
  {  // the estimate before the reading times are even listed
    const double n_readings = spec.t_end / a.reading_every;
    check_output_size(a, spec.estimated_bytes(M::NX, M::observable_names().size(), a.reading_every),
                      limits::count_text(spec.t_end / spec.sample_dt) + " samples, " +
                          limits::count_text(n_readings) + " readings");
  }
  for (double t = a.reading_every; t <= spec.t_end + 1e-9; t += a.reading_every) spec.reading_times.push_back(t);
  const CvodesOptions opt{a.tol};
  opt.validate();
  spec.validate();
  results::Output output({a.out, std::string(results::schema::kSimulation), {a.inputs}, a.force});
  const SignalGuard on_signal(discard_on_signal("cvsid simulate", output.temp(), output.target()));
  auto file = output.create({CVSID_VERSION, common.command_line, resolved<M>(a, p, spec), {}});
  const M model;
  // lanes: the fit kernel with held valve/phase modes (core/batch/group_solo.hpp); batch: RODAS4
  // with the state-decided right-hand side (core/batch/solo.hpp); cvodes: BDF.
  SimulationResult r =
      a.integrator == Integrator::lanes ? simulate<M, batch::GroupSolo<M>>(model, p, &sig, batch::BatchOptions{a.tol}, spec)
      : a.integrator == Integrator::batch ? simulate<M, batch::Solo<M>>(model, p, &sig, batch::BatchOptions{a.tol}, spec)
                                          : simulate(model, p, &sig, opt, spec);
  results::write_simulation(file, r, std::string(M::name));
  output.commit(file);
  if (!r.outcome.ok()) throw InputError("simulation failed: " + r.outcome.message + " (partial result in " + a.out + ")");
  std::fprintf(stderr, "cvsid simulate: closed-loop over %s, %.0f s, %ld steps -> %s\n", in.source.c_str(), spec.t_end,
               r.outcome.steps, a.out.c_str());
}

}  // namespace

void add_simulate(CLI::App& app, Common& common) {
  auto a = std::make_shared<SimulateArgs>();
  auto* sub = app.add_subcommand("simulate", "simulate one instance of a model and write /simulation");
  sub->add_option("--model", a->model, "open-loop (model A) | closed-loop (model D) | controller (model C)")->required();
  a->o_inputs = sub->add_option("--inputs", a->inputs, "closed-loop: input protocol CSV time_s,hr_bpm,workload; controller: reference CSV "
                  "time_s,p_ref_mmHg or BP readings time_s,sbp_mmHg,dbp_mmHg (P_ref = MAP)");
  a->o_protocol = sub->add_option("--protocol", a->protocol, "closed-loop: built-in protocol rest|walk|run|bruce (docs/model.md)");
  a->o_reading = sub->add_option("--reading-every", a->reading_every, "closed-loop: beat-wise readings every S seconds (default 5)")
                     ->check(number_rule(limits::interval_violation));
  a->o_valves = add_choice(sub, "--valves", a->valves, "valve mode of model A: timed (Table 3.2 timings) or pressure (diodes)");
  a->o_beats = sub->add_option("--beats", a->beats, "number of beats to simulate (default 40)");
  a->o_duration = sub->add_option("--duration", a->duration,
                                  "simulated time in s; closed-loop: at most the inputs' end; controller: at most the "
                                  "reference's span from its first sample (a one-sample reference is a constant set-point "
                                  "held for S)")
                      ->check(number_rule(limits::interval_violation));
  a->o_steady = sub->add_option("--until-steady", a->until_steady,
                                "run until one more beat changes no compartment pressure by more than TOL mmHg "
                                "and no flow by more than TOL ml/s (TOL default 1e-3), then record")
                    ->expected(0, 1);
  a->o_beats->excludes(a->o_duration)->excludes(a->o_steady);
  a->o_duration->excludes(a->o_steady);
  a->o_max_beats = sub->add_option("--max-beats", a->max_beats, "with --until-steady: give up after this many beats (default 2000)");
  a->o_record = sub->add_option("--record-beats", a->record_beats, "beats recorded at --sample-every at the end (default 3; 0 = all)");
  auto* o_sample = sub->add_option("--sample-every", a->sample_every,
                                   "sampling interval of the recorded states in s (default 0.001; closed-loop 0.01)")
                      ->check(number_rule(limits::interval_violation));
  sub->add_option("--rtol", a->tol.rtol, "relative tolerance (default 1e-6)");
  sub->add_option("--atol", a->tol.atol, "absolute tolerance in ml and ml/s (default 1e-6)");
  add_max_output(sub, a->max_output_gb, "run");
  sub->add_option("--set", a->sets, "NAME=VALUE: set a docs/model.md parameter (repeatable); units as in docs/model.md");
  sub->add_option("--parameter-set", a->parameter_set,
                  "named defaults the --set values start from (docs/model.md \"Parameter sets\"): default, or for "
                  "closed-loop legacy-exercise (the former exercise response)");
  sub->add_option("--out", a->out, "output HDF5 file (written beside it, renamed into place when complete)")->required();
  sub->add_flag("--force", a->force, "replace --out even if it is not a results file of this command");
  sub->add_option("--batch", a->batch, "CSV with one row per instance: optional first column instance_id, then docs/model.md "
                  "parameter names (absent ones keep their default/--set value); writes /batch with beat-wise "
                  "SBP/DBP/MAP at ao and sa every --sample-every s (default: every beat)");
  a->o_integrator = add_choice(sub, "--integrator", a->integrator,
                                "lanes (the fit kernel: RODAS4 with the valves and cardiac phase held between located "
                                "events; closed-loop only and its default), cvodes (BDF, default for one open-loop or "
                                "controller instance) or batch (RODAS4 on SIMD lanes, default with --batch for open-loop "
                                "and controller); with --batch each runs in parallel over --threads (lanes: consecutive closed-loop "
                                "instances share one pack of SIMD lanes and one step sequence)",
                                {Integrator::lanes, Integrator::cvodes, Integrator::batch});
  sub->callback([a, &common, o_sample] {
    const std::optional<ModelKind> kind =
        from_string<ModelKind>(a->model, {ModelKind::OpenLoop, ModelKind::Controller, ModelKind::ClosedLoop});
    if (!kind)
      throw InputError("--model " + a->model + ": unknown model (known: " +
                       names_list<ModelKind>({ModelKind::OpenLoop, ModelKind::Controller, ModelKind::ClosedLoop}) + ")");
    check_lanes_applies(a->integrator, *kind, "--integrator");
    if (!a->batch.empty()) {  // many instances: cli/cmd_simulate_batch.cpp
      if (a->o_steady->count() > 0 && *kind != ModelKind::OpenLoop)
        throw InputError("--until-steady: --model open-loop only (model D follows its input protocol)");
      check_duration(*a);
      if (a->o_beats->count() > 0 && a->beats < 1) throw InputError("--beats=" + std::to_string(a->beats) + ": must be >= 1");
      const Integrator integrator = a->o_integrator->count() > 0      ? a->integrator
                                    : *kind == ModelKind::ClosedLoop ? Integrator::lanes
                                                                     : Integrator::batch;
      simulate_batch({*kind, a->valves, a->batch, integrator, a->inputs,
                      a->protocol, a->o_beats->count() > 0 ? a->beats : 0, a->o_duration->count() > 0 ? a->duration : 0.0,
                      o_sample->count() > 0 ? a->sample_every : 0.0, a->tol, a->sets, a->parameter_set, a->out, a->force, a->max_output_gb,
                      steady_tol(*a), a->max_beats},
                     common);
      return;
    }
    switch (*kind) {
    case ModelKind::ClosedLoop:
      run_closed_loop(*a, common, o_sample->count() > 0);
      break;
    case ModelKind::OpenLoop: {
      reject_unused({a->o_inputs, a->o_protocol, a->o_reading}, a->model);
      if (a->o_max_beats->count() > 0 && a->o_steady->count() == 0)
        throw InputError("--max-beats: applies with --until-steady only");
      models::OpenLoop m;
      m.valves = a->valves;
      if (a->record_beats == 0) a->record_beats = 1 << 20;
      run_fixed_period(*a, m, common);
      break;
    }
    case ModelKind::Controller:  // model C: cli/cmd_simulate_controller.cpp
      for (auto* o : {a->o_beats, a->o_steady})
        if (o->count() > 0) throw InputError(o->get_name() + ": not used by --model controller (use --duration S)");
      reject_unused({a->o_protocol, a->o_reading, a->o_valves, a->o_record, a->o_max_beats}, a->model);
      models::set_defaults(models::Controller::params(), models::Controller::name, a->parameter_set);  // only "default"
      check_duration(*a);
      simulate_controller(a->inputs, a->sets, a->o_duration->count() ? a->duration : 0.0, o_sample->count() ? a->sample_every : 0.0,
                          a->tol, a->integrator, a->out, a->force, a->max_output_gb, common);
      break;
    case ModelKind::Baroreflex:  // not in the allowed set above: `cvsid baroreflex`
      break;
    }
  });
}

}  // namespace cvsid::cli
